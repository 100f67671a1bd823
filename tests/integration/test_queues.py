"""Queue separation on the real Redis broker with a real Celery worker process.

Each kind of task goes to its own queue (worker/queues.py) and the worker consumes the queues
in priority order, so under a backlog of new sessions' prepare tasks the per-cycle tasks of an
analysis already started are taken first. The control run sends the same messages to one FIFO
queue (the old layout) and shows the cycles waiting behind the whole backlog.
"""

from __future__ import annotations

import json
import re
import time
import uuid
from pathlib import Path

import pytest
import redis

from app.api.jobs import TASK_FOR_KIND, Dispatcher
from app.commands.service import worker_command
from app.db.engine import sessionmaker_for
from app.settings import Settings
from tests.integration.conftest import REDIS_URL, WorkerProcess, delete_queues
from worker.celery_app import make_celery
from worker.queues import QUEUE_ROLES, TASK_ROLES, consumed_queues, queue_name

N_BACKLOG = 12
N_CYCLES = 4
CYCLE_TASKS = ["afogait.analyze_cycle"] * N_CYCLES + ["afogait.aggregate_session"]


def _settings(it_settings: Settings, tag: str) -> Settings:
    return it_settings.model_copy(update={"queue": f"{it_settings.queue}-{tag}"})


def _queued_tasks(r: redis.Redis, queue: str) -> list[str]:
    """Task names of the messages waiting in one Redis list (kombu's JSON envelope)."""
    return [json.loads(raw)["headers"]["task"] for raw in r.lrange(queue, 0, -1)]


def test_every_task_is_routed_to_its_queue_and_workers_consume_all(
    it_settings: Settings,
) -> None:
    settings = _settings(it_settings, "routing")
    celery = make_celery(settings)
    r = redis.Redis.from_url(REDIS_URL)
    try:
        # by name, the way the chords inside the worker and the dispatcher send them
        for name in TASK_ROLES:
            if name.startswith("afogait."):
                celery.send_task(name, args=[str(uuid.uuid4())], ignore_result=True)
        # the API's dispatcher (kind -> task -> queue)
        dispatcher = Dispatcher(
            celery=celery,
            sessions=sessionmaker_for(settings.effective_database_url),
            settings=settings,
        )
        for kind in TASK_FOR_KIND:
            dispatcher.send(analysis_id=uuid.uuid4(), kind=kind)
        found = {role: sorted(_queued_tasks(r, queue_name(settings.queue, role))) for role in
                 QUEUE_ROLES}  # fmt: skip
        assert found == {
            "cycles": ["afogait.aggregate_session", "afogait.analyze_cycle"],
            "simulate": ["afogait.simulate", "afogait.simulate"],
            "whatif": [
                "afogait.aggregate_whatif",
                "afogait.run_whatif",
                "afogait.run_whatif",
                "afogait.whatif_point",
            ],
            "prepare": ["afogait.analyze_session", "afogait.analyze_session"],
        }
        assert r.llen(settings.queue) == 0  # nothing fell through to the default queue
    finally:
        celery.close()
        delete_queues(settings.queue)
    # the embedded `afogait serve` worker and `afogait worker` (docker-compose) consume them all
    cmd = worker_command(concurrency=1, queue=settings.queue)
    assert cmd[cmd.index("-Q") + 1].split(",") == consumed_queues(settings.queue)
    assert consumed_queues(settings.queue)[:2] == [
        f"{settings.queue}.cycles",
        f"{settings.queue}.simulate",
    ]


RECEIVED = re.compile(r"Task (afogait\.\w+)\[([0-9a-f-]+)\] received")


def _run_backlog(settings: Settings, log_path: Path, *, one_queue: bool) -> list[str]:
    """Fill the broker with a backlog of prepares, then the cycle tasks of a started analysis,
    start a worker (one process) and return the task names in the order it took them."""
    celery = make_celery(settings)
    ids = []
    try:
        for name in ["afogait.analyze_session"] * N_BACKLOG + CYCLE_TASKS:
            task_id = str(uuid.uuid4())
            ids.append(task_id)
            # unknown analysis ids: each task finds nothing to do and returns at once, so the
            # run measures the order of delivery, not the model's speed
            extra = {"queue": settings.queue} if one_queue else {}
            args = [str(uuid.uuid4())]
            if name == "afogait.analyze_cycle":
                args += [{"index": 0}, {}]
            celery.send_task(name, args=args, task_id=task_id, ignore_result=True, **extra)
    finally:
        celery.close()
    worker = WorkerProcess(settings, log_path, concurrency=1)
    try:
        deadline = time.monotonic() + 120
        while True:
            order = RECEIVED.findall(log_path.read_text(errors="replace"))
            if len(order) >= len(ids) or time.monotonic() > deadline:
                break
            time.sleep(0.3)
    finally:
        worker.stop()
    assert sorted(task_id for _, task_id in order) == sorted(ids), worker.output()
    return [name for name, _ in order]


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_started_analysis_cycles_are_not_blocked_behind_new_prepares(
    it_settings: Settings, tmp_path: Path
) -> None:
    settings = _settings(it_settings, "backlog")
    try:
        order = _run_backlog(settings, tmp_path / "split.log", one_queue=False)
    finally:
        delete_queues(settings.queue)
    # every cycle task (and the aggregate) ran before any of the backlog's prepares
    assert order[: len(CYCLE_TASKS)] == CYCLE_TASKS, order
    assert order[len(CYCLE_TASKS) :] == ["afogait.analyze_session"] * N_BACKLOG

    control = _settings(it_settings, "fifo")
    try:
        fifo = _run_backlog(control, tmp_path / "fifo.log", one_queue=True)
    finally:
        delete_queues(control.queue)
    # the old layout: one FIFO queue, the started analysis waits behind the whole backlog
    assert fifo == ["afogait.analyze_session"] * N_BACKLOG + CYCLE_TASKS, fifo


def test_the_reaper_reads_how_many_messages_wait_in_each_queue_on_redis(
    it_settings: Settings,
) -> None:
    """``Dispatcher.queue_depths`` on the real broker (no worker consumes this prefix): the
    messages sent to each role's queue are counted, an emptied queue (Redis deletes the list)
    reads 0, and a broker that cannot be reached gives None (the reaper then behaves as it did
    before it looked)."""
    settings = _settings(it_settings, "depths")
    celery = make_celery(settings)
    dispatcher = Dispatcher(celery=celery,
                            sessions=sessionmaker_for(settings.effective_database_url),
                            settings=settings)
    try:
        assert dispatcher.queue_depths() == dict.fromkeys(QUEUE_ROLES, 0)
        for name, n in (("afogait.analyze_cycle", 3), ("afogait.analyze_session", 2)):
            for _ in range(n):
                celery.send_task(name, args=[str(uuid.uuid4())], ignore_result=True)
        assert dispatcher.queue_depths() == {"cycles": 3, "simulate": 0, "whatif": 0,
                                             "prepare": 2}
        delete_queues(settings.queue)
        assert dispatcher.queue_depths() == dict.fromkeys(QUEUE_ROLES, 0)
    finally:
        delete_queues(settings.queue)
    down = settings.model_copy(update={"broker_url": "redis://127.0.0.1:1/0"})
    unreachable = Dispatcher(celery=make_celery(down),
                             sessions=sessionmaker_for(down.effective_database_url),
                             settings=down)
    assert unreachable.queue_depths() is None
