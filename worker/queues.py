"""Queue names and task routing, without importing Celery (the CLI builds worker commands
from it).

One FIFO queue for everything let a backlog of uploads starve the analyses already started:
their per-cycle tasks waited behind every new session's prepare task. Each kind of work now has
its own queue, and every worker consumes them in :data:`QUEUE_ROLES` order, so work that
finishes something already started is taken first:

1. ``cycles``   -- per-cycle inverse solves and the session aggregate (started analyses);
2. ``simulate`` -- one forward-model job a clinician is waiting for in the browser;
3. ``whatif``   -- what-if sweeps (the fan-out, each stiffness, the aggregate);
4. ``prepare``  -- a new session's parse, cycle extraction and anchor search;
5. the bare prefix -- Celery's default queue (unrouted tasks, messages sent before the split).

On Redis the order is strict (kombu's ``queue_order_strategy="priority"``: every BRPOP lists
the queues in this order); kombu's ``filesystem://`` broker of the embedded default takes the
queues round-robin, so there a started analysis's cycles alternate with new prepares instead of
waiting behind all of them.
"""

from __future__ import annotations

QUEUE_ROLES = ("cycles", "simulate", "whatif", "prepare")
"""Consumption order, most urgent first."""

TASK_ROLES: dict[str, str] = {
    "afogait.analyze_cycle": "cycles",
    "afogait.aggregate_session": "cycles",
    # the chord callback poller of non-Redis result backends (db+sqlite in the embedded default)
    "celery.chord_unlock": "cycles",
    "afogait.simulate": "simulate",
    "afogait.run_whatif": "whatif",
    "afogait.whatif_point": "whatif",
    "afogait.aggregate_whatif": "whatif",
    "afogait.analyze_session": "prepare",
}


def queue_name(prefix: str, role: str) -> str:
    """The broker queue of one role, e.g. ``afogait.cycles`` for the prefix ``afogait``."""
    if role not in QUEUE_ROLES:
        raise ValueError(f"unknown queue role {role!r}")
    return f"{prefix}.{role}"


def consumed_queues(prefix: str) -> list[str]:
    """Every queue a worker must consume, most urgent first (the default queue last)."""
    return [queue_name(prefix, role) for role in QUEUE_ROLES] + [prefix]


def queue_for_task(prefix: str, task_name: str) -> str:
    """The queue a task is sent to (unrouted tasks: the default queue, the bare prefix)."""
    role = TASK_ROLES.get(task_name)
    return queue_name(prefix, role) if role else prefix


def task_routes(prefix: str) -> dict[str, dict[str, str]]:
    return {name: {"queue": queue_for_task(prefix, name)} for name in TASK_ROLES}
