"""The job runner's three parts, each on its own: scheduling runs (app/runs/scheduler.py), talking to
one worker (app/runs/worker_link.py) and answering live queries (app/runs/live_queries.py).

Real parts throughout — a SQLite file migrated by Alembic, the recorder, the reset ledger and the event
bus — except the worker: `ScriptedWorker` keeps the `Worker` contract (app/runs/executor.py) and
trains nothing, so the test says what the worker reports and reads what the server sent it.
tests/test_worker.py and tests/test_ray_executor.py run the same contract with real workers."""
from __future__ import annotations

import threading
from pathlib import Path

import pytest

from app.api.bus import EventBus
from app.config import Settings
from app.runs.errors import RunConflict
from app.runs.executor import OnExit, OnMessage
from app.runs.live_queries import LiveQueries
from app.runs.messages import (Built, Control, Ended, LoopEvent, LoopState, Query, QueryAnswered, ResetAcknowledged,
                               ResetAsked, ResetOpened, RunSpec, ToServer, ToWorker)
from app.runs.observers import Observers
from app.runs.recorder import Recorder
from app.runs.reset_ledger import ResetLedger
from app.runs.scheduler import JobRunner
from app.runs.worker_link import WorkerLink
from core.config import RunConfig
from core.events import ResetDue
from storage import records
from storage import runs as run_store
from storage.db import make_engine, make_session_factory, upgrade
from storage.resets import AckResult, get_reset
from tests.api_support import wait_for
from tests.episode_rows import tiny_episode

CONFIG = {"elements": ["slider"], "episodes": 6}
BUILT = Built(["closed", "open"], ["slider"], LoopState(0, []))  # the loop exists: a live policy
WAIT_S = 10.0


class ScriptedWorker:
    """A worker that trains nothing: `report` and `exit` speak for it, `sent` is what it was told. It
    obeys a stop as a worker does: it reports Ended("stopped") and exits, on a thread of its own."""

    def __init__(self, spec: RunSpec, on_message: OnMessage, on_exit: OnExit) -> None:
        self.spec, self._on_message, self._on_exit = spec, on_message, on_exit
        self.sent: list[ToWorker] = []
        self.started = False
        self._exited = False
        self._lock = threading.Lock()
        self._gone = threading.Event()  # set once the exit has been reported, as `join` promises

    def start(self) -> None:
        self.started = True

    @property
    def pid(self) -> int | None:
        return 1000 + self.spec.run_id if self.started else None

    def send(self, message: ToWorker) -> None:
        self.sent.append(message)
        if message == Control("stop"):
            threading.Thread(target=lambda: (self.report(Ended("stopped")), self.exit())).start()

    def end(self) -> None:
        self.exit("the run's worker process ended unexpectedly (killed by SIGTERM)")

    def join(self, timeout_s: float) -> bool:
        return self._gone.wait(timeout_s)

    def report(self, message: ToServer) -> None:
        self._on_message(message)

    def exit(self, death: str = "the run's worker process ended unexpectedly (exit code 0)") -> None:
        """The worker is gone (once: a later exit or end does nothing)."""
        with self._lock:
            if self._exited:
                return
            self._exited = True
        self._on_exit(death)
        self._gone.set()


class Workers:
    """The factory a runner or a link starts its workers with; every worker it made, by run."""

    def __init__(self) -> None:
        self.of: dict[int, ScriptedWorker] = {}

    def __call__(self, spec: RunSpec, on_message: OnMessage, on_exit: OnExit) -> ScriptedWorker:
        self.of[spec.run_id] = ScriptedWorker(spec, on_message, on_exit)
        return self.of[spec.run_id]


@pytest.fixture
def db(tmp_path: Path):
    """A migrated SQLite file: its session factory, a recorder on a bus, and what the bus published."""
    engine = make_engine(f"sqlite:///{tmp_path}/dbap.sqlite")
    upgrade(engine)
    sessions = make_session_factory(engine)
    bus, published = EventBus(), []
    bus.listen(published.append)
    yield sessions, Recorder(sessions, bus, retry_s=1.0), published
    engine.dispose()


def _status(sessions, run_id: int) -> str:
    with sessions() as s:
        return run_store.get_run(s, run_id).status


# -- scheduling runs ---------------------------------------------------------------------------------
def _runner(tmp_path: Path, db, **settings) -> tuple[JobRunner, Workers]:
    sessions, recorder, _ = db
    workers = Workers()
    runner = JobRunner(Settings(data_dir=tmp_path / "var", cache_dir=tmp_path / "cache", **settings), sessions,
                       recorder, workers)
    return runner, workers


def test_runs_train_in_turn_first_come_first_served(tmp_path, db):
    sessions = db[0]
    runner, workers = _runner(tmp_path, db, max_concurrent_runs=1)
    assert runner.start() == []
    first, second = (runner.submit(RunConfig.model_validate(CONFIG)) for _ in range(2))
    assert (_status(sessions, first), _status(sessions, second)) == ("running", "queued")
    assert list(workers.of) == [first] and workers.of[first].started
    assert workers.of[first].spec.resume_from is None and runner.worker_pid(first) == 1000 + first

    workers.of[first].report(Ended("finished"))
    workers.of[first].exit()
    assert (_status(sessions, first), _status(sessions, second)) == ("finished", "running")
    assert list(workers.of) == [first, second] and runner.worker_pid(first) is None


def test_pause_resume_and_stop_reach_the_worker_and_its_status(tmp_path, db):
    sessions = db[0]
    runner, workers = _runner(tmp_path, db, max_concurrent_runs=1)
    assert runner.start() == []
    run, waiting = (runner.submit(RunConfig.model_validate(CONFIG)) for _ in range(2))
    with pytest.raises(RunConflict, match="is queued: only a running run can be paused"):
        runner.pause(waiting)
    runner.pause(run)
    assert _status(sessions, run) == "paused"
    runner.resume(run)
    assert _status(sessions, run) == "running"
    runner.stop(waiting)  # a queued run stops at once
    assert _status(sessions, waiting) == "stopped"
    runner.stop(run)
    wait_for(lambda: _status(sessions, run) == "stopped", "the stopped run's end", WAIT_S)
    assert workers.of[run].sent == [Control("pause"), Control("resume"), Control("stop")]
    assert list(workers.of) == [run]  # the stopped queued run never got a worker


def test_shutdown_interrupts_training_runs_and_a_start_recovers_those_a_dead_server_left(tmp_path, db):
    sessions = db[0]
    runner, workers = _runner(tmp_path, db, max_concurrent_runs=2)
    runner.start()
    runs = [runner.submit(RunConfig.model_validate(CONFIG)) for _ in range(3)]
    runner.shutdown(timeout_s=WAIT_S)
    assert [_status(sessions, r) for r in runs] == ["interrupted", "interrupted", "queued"]
    assert all(w.sent == [Control("stop")] for w in workers.of.values())

    with sessions.begin() as s:  # a run a dead server left training
        run_store.transition(s, runs[2], "running")
    restarted, workers = _runner(tmp_path, db)
    assert restarted.start() == [runs[2]]
    assert _status(sessions, runs[2]) == "interrupted" and workers.of == {}


# -- talking to one worker ---------------------------------------------------------------------------
def _link(tmp_path: Path, db, config: dict = CONFIG) -> tuple[WorkerLink, ScriptedWorker, list[WorkerLink]]:
    sessions, recorder, _ = db
    with sessions.begin() as s:
        run_id = run_store.create_run(s, config, tmp_path / "runs").id
        run_store.transition(s, run_id, "running")
    gone: list[WorkerLink] = []
    spec = RunSpec(run_id, config, tmp_path / "runs" / str(run_id), tmp_path / "cache", None, 1, None)
    link = WorkerLink(spec, recorder, ResetLedger(recorder), sessions, Observers(), threading.RLock(), gone.append)
    workers = Workers()
    link.start(workers)
    return link, workers.of[run_id], gone


def test_a_link_stores_what_its_worker_reports_and_then_how_the_run_ended(tmp_path, db):
    sessions, _, published = db
    link, worker, gone = _link(tmp_path, db)
    for index in (1, 2):
        worker.report(LoopEvent(tiny_episode(index), LoopState(1, [])))
    worker.report(Ended("finished"))
    assert gone == []
    worker.exit()
    with sessions() as s:
        assert [e.index for e in records.list_episodes(s, link.run_id, offset=0, limit=10)[0]] == [1, 2]
        assert run_store.get_run(s, link.run_id).status == "finished"
    assert [m.event for m in published] == ["episode_ended", "episode_ended"]
    assert gone == [link]


def test_a_reset_the_worker_asks_for_waits_for_the_operator(tmp_path, db):
    sessions, _, published = db
    link, worker, _ = _link(tmp_path, db)
    worker.report(ResetAsked(ResetDue(episode=2, episodes_since_last=2), number=1))
    reset_id = worker.sent[0].reset_id
    assert worker.sent == [ResetOpened(reset_id, "pending")] and link.waiting_reset == reset_id
    assert _status(sessions, link.run_id) == "waiting_for_reset"
    assert link.acknowledge(reset_id, by="tester") is AckResult.ACKNOWLEDGED
    assert link.acknowledge(reset_id, by="tester") is AckResult.NOT_PENDING
    assert worker.sent[1:] == [ResetAcknowledged(reset_id)] and link.waiting_reset is None
    assert _status(sessions, link.run_id) == "running"
    assert [m.event for m in published if m.event != "run_status"] == ["reset_due", "reset_acknowledged"]


def test_an_auto_reset_run_acknowledges_its_reset_itself(tmp_path, db):
    sessions = db[0]
    link, worker, _ = _link(tmp_path, db, {**CONFIG, "auto_reset": True})
    worker.report(ResetAsked(ResetDue(episode=2, episodes_since_last=2), number=1))
    reset_id = worker.sent[0].reset_id
    assert worker.sent == [ResetOpened(reset_id, "pending"), ResetAcknowledged(reset_id)]
    with sessions() as s:
        assert get_reset(s, reset_id).acknowledged_by == "auto"


def test_a_worker_that_dies_fails_its_run_and_the_queries_it_owed(tmp_path, db):
    sessions = db[0]
    link, worker, gone = _link(tmp_path, db)
    assert link.ask(0, 1) is None  # no policy before the loop is built
    worker.report(BUILT)
    asked = link.ask(0, 1)
    assert worker.sent == [Query(1, 0, 1)]
    worker.exit("the run's worker process ended unexpectedly (killed by SIGKILL)")
    with sessions() as s:
        run = run_store.get_run(s, link.run_id)
        assert (run.status, run.error) == ("failed", "the run's worker process ended unexpectedly (killed by SIGKILL)")
    with pytest.raises(RunConflict, match="ended before the query was answered"):
        asked.result(0)
    assert gone == [link] and link.ask(0, 1) is None


def test_a_stopped_link_ends_its_worker_once(tmp_path, db):
    link, worker, _ = _link(tmp_path, db)
    link.stop()
    link.stop()
    assert worker.join(WAIT_S)
    assert worker.sent == [Control("stop")]
    assert link.outcome("unused") == ("stopped", None) and _status(db[0], link.run_id) == "stopped"


# -- answering live queries --------------------------------------------------------------------------
def test_live_queries_get_their_own_answers_and_fail_once_the_worker_is_gone():
    sent: list[Query] = []
    queries = LiveQueries(sent.append)
    first, second, third = (queries.ask(0, goal) for goal in (1, 2, 3))
    assert sent == [Query(1, 0, 1), Query(2, 0, 2), Query(3, 0, 3)]
    queries.answer(QueryAnswered(2, {"reached": True}))
    queries.answer(QueryAnswered(1, None, error="ValueError: goal 1 is the start"))
    queries.answer(QueryAnswered(9, {"reached": False}))  # an answer nobody waits for is dropped
    assert second.result(0) == {"reached": True}
    with pytest.raises(RuntimeError, match="goal 1 is the start"):
        first.result(0)
    queries.close("run 4 ended before the query was answered")
    with pytest.raises(RunConflict, match="run 4 ended"):
        third.result(0)
    assert queries.ask(0, 1) is None and len(sent) == 3


def test_a_runner_query_goes_to_the_runs_live_worker(tmp_path, db):
    runner, workers = _runner(tmp_path, db)
    runner.start()
    run = runner.submit(RunConfig.model_validate(CONFIG))
    assert runner.query(run, 0, 1) is None and not runner.has_policy(run)
    workers.of[run].report(BUILT)
    asked = runner.query(run, 0, 1)
    assert runner.has_policy(run) and workers.of[run].sent == [Query(1, 0, 1)]
    workers.of[run].report(QueryAnswered(1, {"path": [0, 1]}))
    assert asked.result(0) == {"path": [0, 1]}
