"""Session pipeline and what-if sweeps: the functions the CLI, the Celery tasks and tests share."""
