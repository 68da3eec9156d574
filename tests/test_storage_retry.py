"""A database locked by another process past the busy timeout loses no event: the recorder retries in
order while the lock lasts, and a run whose events truly cannot be stored ends `failed` with the
reason, its stored episodes still 1..n. A real SQLite file, the lock held by a second process with
`BEGIN IMMEDIATE` (as `sqlite3 db.sqlite` would), real smoke runs through FastAPI's TestClient."""
from __future__ import annotations

import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.api.application import create_app
from app.api.bus import EventBus
from app.runs.messages import LoopEvent, LoopState
from app.runs.recorder import Recorder, StorageFailed
from storage import records
from storage import runs as run_store
from storage.db import make_engine, make_session_factory, upgrade
from tests.api_support import SMOKE_RUN, demo_cache_dir, operator_headers, settings_for, wait_for
from tests.episode_rows import tiny_episode

BUSY_S = 0.3  # the tests' busy timeout: a lock held longer makes a write fail, as 10 s does in a server
START_S = 180  # a run's worker imports torch and MuJoCo and builds the run: slow on 2 loaded cores

HOLD = """import sqlite3, sys, time
db = sqlite3.connect(sys.argv[1], isolation_level=None)
db.execute("BEGIN IMMEDIATE")
print("locked", flush=True)
time.sleep(float(sys.argv[2]))
db.execute("COMMIT")
"""


@contextmanager
def locked(db: Path, seconds: float):
    """Another process holds the database's write lock for `seconds` from when this enters."""
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(db), str(seconds)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    try:
        yield
    finally:
        holder.wait(timeout=seconds + 30)


def _recorder(tmp_path: Path, retry_s: float) -> tuple[Recorder, int, Path]:
    db = tmp_path / "dbap.sqlite"
    engine = make_engine(f"sqlite:///{db}", busy_timeout_s=BUSY_S)
    upgrade(engine)
    sessions = make_session_factory(engine)
    with sessions.begin() as s:
        run_id = run_store.create_run(s, {"elements": ["slider"], "episodes": 6}).id
        run_store.transition(s, run_id, "running")
    return Recorder(sessions, EventBus(), retry_s=retry_s), run_id, db


def _stored(recorder: Recorder, run_id: int) -> tuple[list[int], int]:
    return recorder.store("a read", lambda s: (
        [e.index for e in records.list_episodes(s, run_id, offset=0, limit=100)[0]], run_store.get_run(s, run_id).episodes))


def test_events_wait_in_order_while_another_process_holds_the_lock(tmp_path, caplog):
    recorder, run_id, db = _recorder(tmp_path, retry_s=30)
    events = [LoopEvent(tiny_episode(i), LoopState(1, [])) for i in range(1, 7)]
    recorder.event(run_id, events[0])
    with locked(db, 1.5):
        began = time.monotonic()
        writer = threading.Thread(target=lambda: [recorder.event(run_id, e) for e in events[1:]])
        writer.start()
        time.sleep(0.8)  # past the busy timeout: each write has failed at least once by now
        assert _stored(recorder, run_id) == ([1], 1)  # reads go on (WAL); nothing stored out of turn
    writer.join(timeout=30)
    assert time.monotonic() - began >= 1.4
    assert _stored(recorder, run_id) == ([1, 2, 3, 4, 5, 6], 6)
    assert "database is locked; trying again" in caplog.text


def test_a_store_that_keeps_failing_says_why(tmp_path):
    recorder, run_id, db = _recorder(tmp_path, retry_s=0.5)
    with locked(db, 3):
        with pytest.raises(StorageFailed, match=r"storing run \d+'s EpisodeEnded failed for 0 s: database is locked"):
            recorder.event(run_id, LoopEvent(tiny_episode(1), LoopState(1, [])))
    assert _stored(recorder, run_id) == ([], 0)


def _training_run(tmp_path: Path, tmp_path_factory, retry_s: float, lock_s: float, episodes: int) -> dict:
    """A smoke run whose database is locked by another process for `lock_s` right after its first
    episode is stored; the run as the API shows it at its end, with its stored episode indices."""
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory), db_busy_timeout_s=BUSY_S,
                            storage_retry_s=retry_s)
    with TestClient(create_app(settings), headers=operator_headers(settings)) as client:
        config = {**SMOKE_RUN, "episodes": episodes, "reset_every": 1000, "auto_reset": True}
        run_id = client.post("/api/runs", json=config).json()["id"]
        wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["episodes"] >= 1, "the first episode", START_S)
        with locked(tmp_path / "dbap.sqlite", lock_s):
            pass
        run = wait_for(lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] in
                       ("finished", "failed", "stopped") and r, "the run to end", START_S)
        items = client.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json()["items"]
        return {**run, "stored": [e["index"] for e in items]}


def test_a_lock_past_the_busy_timeout_loses_notiny_episode(tmp_path, tmp_path_factory, caplog):
    run = _training_run(tmp_path, tmp_path_factory, retry_s=60, lock_s=3, episodes=8)
    assert run["status"] == "finished", run["error"]
    assert run["stored"] == list(range(1, 9)) and run["episodes"] == 8  # stored = counted = asked, contiguous
    assert "database is locked; trying again" in caplog.text


def test_a_run_whose_events_cannot_be_stored_fails_with_the_reason(tmp_path, tmp_path_factory):
    run = _training_run(tmp_path, tmp_path_factory, retry_s=0.5, lock_s=6, episodes=40)
    assert run["status"] == "failed" and "database is locked" in run["error"], run
    assert run["stored"] == list(range(1, run["episodes"] + 1)) and run["episodes"] < 40
