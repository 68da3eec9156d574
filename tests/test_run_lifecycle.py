"""What a run's id and files stay over its life: ids are never reused after a delete (AUTOINCREMENT,
0006, also on a database upgraded from 0005), checkpoint rows go with their files, and a failed run
with a checkpoint resumes from it with why it failed kept in its error. Real SQLite file, FastAPI's
TestClient, a real smoke run whose worker is killed with -9."""
from __future__ import annotations

import os
import signal
from pathlib import Path

from fastapi.testclient import TestClient
from sqlalchemy import select, text

from app.api.application import create_app
from storage import records
from storage import runs as run_store
from storage.db import make_engine, make_session_factory, upgrade
from storage.models import Checkpoint
from tests.api_support import SMOKE_RUN, demo_cache_dir, operator_headers, settings_for, wait_for

START_S = 180  # a run's worker imports torch and MuJoCo and builds the run: slow on 2 loaded cores


def _finished_runs(db_url: str, n: int) -> list[int]:
    engine = make_engine(db_url)
    upgrade(engine)
    with make_session_factory(engine).begin() as s:
        ids = []
        for _ in range(n):
            ids.append(run_store.create_run(s, {"elements": ["slider"]}).id)
            run_store.transition(s, ids[-1], "running")
            run_store.transition(s, ids[-1], "finished")
    engine.dispose()
    return ids


def test_a_deleted_runs_id_is_never_given_again(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    assert _finished_runs(settings.db_url, 3) == [1, 2, 3]
    with TestClient(create_app(settings), headers=operator_headers(settings)) as client:
        assert [client.delete(f"/api/runs/{i}").status_code for i in (3, 2)] == [204, 204]
        assert client.get("/api/runs").json()["total"] == 1
    assert _finished_runs(settings.db_url, 1) == [4]


def test_a_0005_database_gets_ids_that_are_never_reused(tmp_path):
    url = f"sqlite:///{tmp_path}/old.sqlite"
    engine = make_engine(url)
    upgrade(engine, "0005_p_hat")
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO runs (id, status, config, created_at, episodes, human_resets, stop_requested) "
                          "VALUES (7, 'finished', '{}', '2026-12-01 10:00:00', 1, 0, 0)"))
        conn.execute(text('INSERT INTO episodes (run_id, "index", commanded_goal, start_state, end_state, reached, '
                          "ret, steps, entropy, density, human_resets, env_steps, updates, wall_s, created_at, flagged) "
                          "VALUES (7, 1, 1, 0, 1, 1, 1.0, 12, 0.5, '[1, 1]', 0, 12, 1, 0.1, '2026-12-01 10:00:01', 0)"))
    upgrade(engine)
    with engine.begin() as conn:
        assert "AUTOINCREMENT" in conn.execute(text("SELECT sql FROM sqlite_master WHERE name = 'runs'")).scalar()
        assert conn.execute(text("SELECT count(*) FROM episodes WHERE run_id = 7")).scalar() == 1  # nothing cascaded
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1  # on again after the upgrade
        conn.execute(text("DELETE FROM runs WHERE id = 7"))
    engine.dispose()
    assert _finished_runs(url, 1) == [8]


def test_checkpoint_rows_go_with_their_files(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path}/dbap.sqlite")
    upgrade(engine)
    sessions = make_session_factory(engine)
    with sessions.begin() as s:
        run_id = run_store.create_run(s, {"elements": ["slider"]}).id
    root = tmp_path / "checkpoints"
    for episode in range(1, 8):  # as core/checkpoint.py writes them: the last two kept on disk
        (root / f"ep_{episode:06d}").mkdir(parents=True)
        for old in sorted(root.iterdir())[:-2]:
            old.rmdir()
        with sessions.begin() as s:
            records.record_checkpoint(s, run_id, episode, str(root / f"ep_{episode:06d}"))
    with sessions() as s:
        kept = [(c.episode, Path(c.path).name) for c in s.scalars(select(Checkpoint).order_by(Checkpoint.episode))]
        assert kept == [(6, "ep_000006"), (7, "ep_000007")]
        assert run_store.latest_checkpoint(s, run_id).episode == 7
    engine.dispose()


def test_a_failed_run_with_a_checkpoint_resumes_from_it(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    with TestClient(create_app(settings), headers=operator_headers(settings)) as client:
        config = {**SMOKE_RUN, "episodes": 20, "reset_every": 1000, "checkpoint_every": 2}
        run_id = client.post("/api/runs", json=config).json()["id"]
        runner = client.app.state.runner
        wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["episodes"] >= 3, "a checkpoint", START_S)
        os.kill(runner.worker_pid(run_id), signal.SIGKILL)
        failed = wait_for(lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] == "failed" and r,
                          "the run to fail", 60)
        assert "killed by SIGKILL" in failed["error"]

        resumed = client.post(f"/api/runs/{run_id}/resume")
        assert resumed.status_code == 200 and resumed.json()["status"] in ("queued", "running"), resumed.text
        done = wait_for(lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] in
                        ("finished", "failed") and r, "the resumed run to end", START_S)
        assert done["status"] == "finished" and done["episodes"] == 20
        assert "after it failed: the run's worker process ended unexpectedly (killed by SIGKILL)" in done["error"]
        episodes = client.get(f"/api/runs/{run_id}/episodes", params={"limit": 100}).json()["items"]
        assert [e["index"] for e in episodes] == list(range(1, 21))

        with make_session_factory(make_engine(settings.db_url)).begin() as s:
            bare = run_store.create_run(s, {**SMOKE_RUN}).id
            run_store.transition(s, bare, "running")
            run_store.transition(s, bare, "failed", error="the run's worker process ended unexpectedly")
        refused = client.post(f"/api/runs/{bare}/resume")  # a failed run with no checkpoint cannot resume
        assert refused.status_code == 409 and "before its first checkpoint" in refused.json()["detail"], refused.text
        assert client.get(f"/api/runs/{bare}").json()["status"] == "failed"
