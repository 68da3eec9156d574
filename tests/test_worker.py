"""Runs train in worker processes (app/runs/worker.py): stop and pause in every phase, a worker killed
with -9, no orphan worker after the server is killed with -9, two databases in one folder, and
event streams that end cleanly when the server shuts down."""
from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from app.api.application import create_app
from storage import runs as run_store
from storage.db import make_engine, make_session_factory
from tests.api_support import (SMOKE_RUN, ServerProcess, demo_cache_dir, live_server, operator_headers, settings_for,
                               wait_for)

pytestmark = pytest.mark.timeout(300)
START_S = 180  # a worker imports torch and MuJoCo and builds its run: slow on 2 loaded cores


def _run(client: TestClient, run_id: int) -> dict:
    return client.get(f"/api/runs/{run_id}").json()


def _children(pid: int) -> list[int]:
    """The processes whose parent is `pid` (Linux /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_stop_and_pause_while_demonstrations_are_generated(tmp_path, tmp_path_factory):
    """A quick run generates 1,500 scripted demonstrations (minutes): pause holds it there, stop ends
    it within seconds as `stopped` (never offered resume), and the queued run takes its slot."""
    settings = settings_for(tmp_path, tmp_path / "fresh-cache")  # nothing cached: demos must be generated
    with TestClient(create_app(settings), headers=operator_headers(settings)) as client:
        run_id = client.post("/api/runs", json={"elements": ["slider"], "preset": "quick", "seed": 3}).json()["id"]
        queued = client.post("/api/runs", json=SMOKE_RUN).json()["id"]
        demos = wait_for(lambda: (r := _run(client, run_id))["phase"] == "demos" and r, "demo generation", START_S)
        assert demos["phase_progress"]["total"] == 1500 and demos["elapsed_s"] > 0
        paused = client.post(f"/api/runs/{run_id}/pause").json()
        assert (paused["status"], paused["phase"], paused["phase_progress"]["phase"]) == ("paused", "paused", "demos")
        held, stood = _run(client, run_id)["phase_progress"]["done"], paused["elapsed_s"]
        time.sleep(3)
        assert _run(client, run_id)["phase_progress"]["done"] <= held + 1  # at most the toggle under way
        assert _run(client, run_id)["elapsed_s"] == pytest.approx(stood, abs=0.5)  # the clock stands while paused
        assert client.post(f"/api/runs/{run_id}/resume").json()["status"] == "running"
        wait_for(lambda: _run(client, run_id)["phase_progress"]["done"] > held + 1, "demo generation to go on", 120)
        assert _run(client, run_id)["eta_s"] is not None  # toggles done at a pace: an estimate

        asked = time.monotonic()
        stopping = client.post(f"/api/runs/{run_id}/stop").json()
        assert stopping["stop_requested"] is True and stopping["phase"] == "stopping"
        wait_for(lambda: _run(client, run_id)["status"] == "stopped", "the stop", 15)
        assert time.monotonic() - asked < 15
        assert client.post(f"/api/runs/{run_id}/resume").status_code == 409
        wait_for(lambda: _run(client, queued)["status"] in ("running", "waiting_for_reset", "finished"),
                 "the queued run to take the slot", 60)
        client.post(f"/api/runs/{queued}/stop")


def test_a_worker_killed_with_9_fails_its_run_and_the_server_goes_on(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    with TestClient(create_app(settings), headers=operator_headers(settings)) as client:
        run_id = client.post("/api/runs", json={**SMOKE_RUN, "episodes": 500, "auto_reset": True}).json()["id"]
        wait_for(lambda: _run(client, run_id)["episodes"] >= 1, "the run to practise", START_S)
        worker = client.app.state.runner.worker_pid(run_id)
        os.kill(worker, signal.SIGKILL)
        failed = wait_for(lambda: (r := _run(client, run_id))["status"] == "failed" and r, "the run to fail", 30)
        assert "worker process ended unexpectedly" in failed["error"] and "SIGKILL" in failed["error"]
        assert client.post(f"/api/runs/{run_id}/resume").status_code == 409  # failed is final
        next_id = client.post("/api/runs", json=SMOKE_RUN).json()["id"]  # the server still trains runs
        wait_for(lambda: _run(client, next_id)["status"] in ("waiting_for_reset", "finished"), "the next run", START_S)
        client.post(f"/api/runs/{next_id}/stop")


def test_a_server_killed_with_9_leaves_no_worker_behind(tmp_path, tmp_path_factory):
    server = ServerProcess(tmp_path / "server", demo_cache_dir(tmp_path_factory))
    try:
        headers = server.create_token("ops")
        url = server.start()
        with httpx.Client(base_url=url, headers=headers, timeout=30) as http:
            run_id = http.post("/api/runs", json={**SMOKE_RUN, "episodes": 500, "auto_reset": True}).json()["id"]
            wait_for(lambda: http.get(f"/api/runs/{run_id}").json()["episodes"] >= 1, "the run to practise", START_S)
        workers = [pid for pid in _children(server.proc.pid) if _alive(pid)]
        assert workers, "the run trains in a child process of the server"
        assert server.signal(signal.SIGKILL) == -signal.SIGKILL
        wait_for(lambda: not any(_alive(pid) for pid in workers), "the orphaned worker to exit", 15)
    finally:
        server.close()


def test_two_databases_in_one_folder_keep_their_runs_files_apart(tmp_path, tmp_path_factory):
    """Two servers on one data folder with different databases: each run 1 writes and resumes from its
    own checkpoints; neither prunes nor adopts the other's."""
    cache = demo_cache_dir(tmp_path_factory)
    run = {**SMOKE_RUN, "episodes": 4, "reset_every": 100, "checkpoint_every": 1}
    work_dirs = {}
    for name in ("a", "b"):
        settings = settings_for(tmp_path, cache).model_copy(update={"db_url": f"sqlite:///{tmp_path}/{name}.sqlite"})
        with TestClient(create_app(settings), headers=operator_headers(settings)) as client:
            run_id = client.post("/api/runs", json=run).json()["id"]
            assert run_id == 1
            wait_for(lambda: _run(client, run_id)["status"] == "finished", f"run 1 of database {name}", START_S)
        engine = make_engine(settings.db_url)
        with make_session_factory(engine)() as session:
            work_dirs[name] = Path(run_store.get_run(session, 1).work_dir)
            checkpoint = run_store.latest_checkpoint(session, 1)
        engine.dispose()
        assert Path(checkpoint.path).is_relative_to(work_dirs[name]) and Path(checkpoint.path).exists()
    assert work_dirs["a"] != work_dirs["b"] and work_dirs["a"].parent == work_dirs["b"].parent
    assert sorted(p.name for p in (work_dirs["a"] / "checkpoints").glob("ep_*")) == ["ep_000003", "ep_000004"]


def test_event_streams_end_cleanly_when_the_server_shuts_down(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    outcome: dict[str, object] = {}
    opened = threading.Event()

    def listen(url: str) -> None:
        try:
            with httpx.stream("GET", f"{url}/api/events", timeout=httpx.Timeout(5, read=None)) as stream:
                opened.set()
                outcome["lines"] = sum(1 for _ in stream.iter_lines())
        except httpx.HTTPError as e:  # a stream cut mid-body
            outcome["error"] = repr(e)

    with live_server(settings) as url:
        listener = threading.Thread(target=listen, args=(url,), daemon=True)
        listener.start()
        assert opened.wait(30)
    listener.join(30)
    assert "error" not in outcome and outcome["lines"] >= 1
