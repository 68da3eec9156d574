"""The server as a browser meets it: a real uvicorn server on a free loopback port streams a run's
events over SSE; and a restart on the same SQLite file keeps the history, shows runs a dead process
left active as interrupted, and resumes one from its last checkpoint without storing an episode twice."""
from __future__ import annotations

import json

import httpx
from fastapi.testclient import TestClient

from app.api.application import create_app
from storage import runs as run_store
from storage.db import make_engine, make_session_factory
from tests.api_support import SMOKE_RUN, demo_cache_dir, live_server, operator_headers, settings_for, wait_for


def _sse_events(lines, until: str, run_id: int, limit: int = 500) -> list[tuple[str, dict, int]]:
    """Parse an SSE line stream into (event, data, id) until an `until` event of `run_id` arrives."""
    seen, event, data = [], None, None
    for n, line in enumerate(lines):
        if line.startswith("event: "):
            event = line.removeprefix("event: ")
        elif line.startswith("data: "):
            data = json.loads(line.removeprefix("data: "))
        elif line.startswith("id: ") and event:
            seen.append((event, data, int(line.removeprefix("id: "))))
            if event == until and data.get("run_id") == run_id:
                return seen
        assert n < limit, f"no {until} event in {seen}"
    raise AssertionError(f"stream ended before {until}: {seen}")


def test_sse_stream_delivers_run_events(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    headers = operator_headers(settings)
    with live_server(settings) as base, httpx.Client(base_url=base, timeout=60, headers=headers) as http:
        with http.stream("GET", "/api/events") as stream:
            assert stream.headers["content-type"].startswith("text/event-stream")
            run_id = http.post("/api/runs", json={**SMOKE_RUN, "auto_reset": True}).json()["id"]
            seen = _sse_events(stream.iter_lines(), "episode_ended", run_id)
        assert "run_status" in [name for name, _, _ in seen]
        episode, last_id = seen[-1][1], seen[-1][2]
        assert episode["episode"] == 1 and {"commanded_goal", "end_state", "entropy", "reached"} <= episode.keys()
        # reconnecting with Last-Event-ID replays what happened meanwhile; ?run_id= keeps one run's events
        with http.stream("GET", "/api/events", params={"run_id": run_id},
                         headers={"Last-Event-ID": str(last_id)}) as stream:
            seen = _sse_events(stream.iter_lines(), "reset_acknowledged", run_id)
        assert {data["run_id"] for _, data, _ in seen} == {run_id} and seen[0][2] > last_id
        assert [d["episode"] for name, d, _ in seen if name == "episode_ended"][:1] == [2]
        acknowledged = seen[-1][1]
        assert acknowledged["acknowledged_by"] == "auto"
        assert acknowledged["reason"] == "scheduled: every 2 episodes" and acknowledged["waited_s"] >= 0
        pending = acknowledged | {"status": "pending", "acknowledged_at": None, "acknowledged_by": None}
        due = [data for name, data, _ in seen if name == "reset_due"]  # as it was, waiting: only its wait differs
        assert [d | {"waited_s": None} for d in due] == [pending | {"waited_s": None}]
        wait_for(lambda: http.get(f"/api/runs/{run_id}").json()["status"] == "finished", "the run to finish", 120)


def test_restart_keeps_history_and_resumes_interrupted_runs(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    long_run = {**SMOKE_RUN, "episodes": 6, "reset_every": 3, "auto_reset": True}
    headers = operator_headers(settings)
    with TestClient(create_app(settings), headers=headers) as client:
        run_id = client.post("/api/runs", json=long_run).json()["id"]
        wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["episodes"] >= 2, "a few episodes", 120)
    # the server stopped mid-run: it stopped at an episode boundary and wrote a checkpoint

    engine = make_engine(settings.db_url)  # and a dead process's leftovers: a run still marked running
    with make_session_factory(engine).begin() as s:
        dead_id = run_store.create_run(s, {**SMOKE_RUN}).id
        run_store.update_run(s, dead_id, status="running")
    engine.dispose()

    with TestClient(create_app(settings), headers=headers) as client:
        run = client.get(f"/api/runs/{run_id}").json()
        assert run["status"] == "interrupted" and run["episodes"] >= 2
        stored = client.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json()
        assert [e["index"] for e in stored["items"]] == list(range(1, run["episodes"] + 1))
        assert client.get(f"/api/runs/{dead_id}").json()["status"] == "interrupted"
        assert client.get("/api/runs", params={"status": "interrupted"}).json()["total"] == 2

        assert client.post(f"/api/runs/{run_id}/resume").json()["status"] in ("queued", "running")
        wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["status"] == "finished", "the resumed run", 120)
        episodes = client.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json()
        assert [e["index"] for e in episodes["items"]] == list(range(1, 7))  # each once, none lost
        assert client.get(f"/api/runs/{run_id}/density").json()["episodes"] == list(range(1, 7))
        assert client.delete(f"/api/runs/{dead_id}").status_code == 204  # interrupted runs may be deleted
