"""DBAP_EXECUTOR=ray (app/runs/ray_executor.py): runs train as Ray actors, on one local Ray for the module,
under the same contract as worker processes: episodes and resets stored, pause, resume, long-horizon
queries and stop reach the actor, and a killed actor fails its run with the reason."""
from __future__ import annotations

import os
import signal
import sys
import time

import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from app.api.application import create_app
from app.commands.cli import app
from tests.api_support import (SMOKE_RUN, answered_query, demo_cache_dir, local_ray, operator_headers,
                               settings_for, wait_for)

ray = pytest.importorskip("ray")  # the optional extra `ray`
pytestmark = pytest.mark.timeout(600)
START_S = 300  # an actor (a Ray worker process) imports torch and MuJoCo and builds its run: minutes on 2 loaded cores


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory):
    """One server on one local Ray with room for two actors, at the priority the server gives its own."""
    from app.runs.ray_executor import LOCAL_NICENESS  # imports Ray

    with pytest.MonkeyPatch.context() as env:
        env.setenv(*LOCAL_NICENESS)
        with local_ray():
            settings = settings_for(tmp_path_factory.mktemp("ray-server"), demo_cache_dir(tmp_path_factory),
                                    executor="ray", max_concurrent_runs=2)
            with TestClient(create_app(settings), headers=operator_headers(settings)) as client:
                yield client


def _run(client: TestClient, run_id: int) -> dict:
    return client.get(f"/api/runs/{run_id}").json()


def test_a_run_trains_as_an_actor_and_its_resets_cross_over(client):
    run_id = client.post("/api/runs", json=SMOKE_RUN).json()["id"]
    deadline = time.monotonic() + START_S
    while (run := _run(client, run_id))["status"] != "finished":
        assert run["status"] in ("queued", "running", "waiting_for_reset"), run
        assert time.monotonic() < deadline, f"the run did not finish: {run}"
        if run["pending_reset"]:  # the actor's reset gate waits for the operator
            assert client.post(f"/api/runs/{run_id}/resets/{run['pending_reset']['id']}/ack").status_code == 200
        time.sleep(0.1)
    episodes = client.get(f"/api/runs/{run_id}/episodes").json()
    assert [e["index"] for e in episodes["items"]] == [1, 2, 3, 4] and run["human_resets"] >= 1
    resets = client.get("/api/resets", params={"run_id": run_id}).json()["items"]
    assert resets and all(r["status"] == "acknowledged" and r["acknowledged_by"] == "tester" for r in resets)


def test_pause_query_and_stop_reach_the_actor_and_a_killed_actor_fails_its_run(client):
    long_run = {**SMOKE_RUN, "episodes": 500, "auto_reset": True}
    kept, killed = (client.post("/api/runs", json=long_run).json()["id"] for _ in range(2))
    for run_id in (kept, killed):
        wait_for(lambda run_id=run_id: _run(client, run_id)["episodes"] >= 1, "the actors to practise", START_S)

    os.kill(client.app.state.runner.worker_pid(killed), signal.SIGKILL)
    failed = wait_for(lambda: (r := _run(client, killed))["status"] == "failed" and r, "the killed run to fail", 60)
    assert "Ray actor died" in failed["error"], failed["error"]

    answered = answered_query(client, kept, 1, 0, "the actor to answer the long-horizon query")
    assert answered["status"] == "done", answered["error"]
    assert answered["path"][0] == 1

    assert client.post(f"/api/runs/{kept}/pause").json()["status"] == "paused"
    held = _run(client, kept)["episodes"]
    time.sleep(2)
    assert _run(client, kept)["episodes"] <= held + 1  # at most the episode under way
    # paused at a reset the auto-acknowledger has not answered yet, it resumes waiting for that reset
    assert client.post(f"/api/runs/{kept}/resume").json()["status"] in ("running", "waiting_for_reset")
    wait_for(lambda: _run(client, kept)["episodes"] > held + 1, "the resumed actor to practise", 60)

    asked = time.monotonic()
    assert client.post(f"/api/runs/{kept}/stop").json()["stop_requested"] is True
    wait_for(lambda: _run(client, kept)["status"] == "stopped", "the stop", 15)
    assert time.monotonic() - asked < 10


def test_ray_without_the_extra_is_a_start_up_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the extra were not installed
    result = CliRunner().invoke(app, ["serve"], env={"DBAP_EXECUTOR": "ray", "COLUMNS": "200"})
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "DBAP_EXECUTOR=ray needs Ray, the optional extra: pip install 'dbap[ray]'" in result.output, result.output
