"""Crash safety with a real `dbap serve` process and a real SQLite file:

- kill -9 in the middle of a run: after a restart on the same database the run is `interrupted`,
  every episode the server reported as ended (SSE `episode_ended`) is stored, none twice, and resume
  continues from the newest checkpoint (episode counter, env steps and updates go on from there);
- SIGTERM stops a run at an episode boundary with a checkpoint of that very episode, keeps the reset
  it owed pending, and the resumed run asks for that same reset;
- a damaged checkpoint makes resume answer 409 with the reason and leaves the run's history and
  status as they were; with no checkpoint at all the run goes on from its pretrained policy after
  its stored episodes, saying what was lost."""
from __future__ import annotations

import json
import re
import shutil
import signal
import threading
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from app.api.application import create_app
from storage import runs as run_store
from storage.db import make_engine, make_session_factory
from tests.api_support import SMOKE_RUN, ServerProcess, demo_cache_dir, operator_headers, settings_for, wait_for

RUN_S = 180  # a worker's start, demos (cached after the first test), pretraining, smoke episodes: 2 loaded cores


class EpisodeListener:
    """Collects the `episode_ended` events of one run from the server's SSE stream, in a thread, until
    the stream breaks (the server died or stopped)."""

    def __init__(self, url: str, run_id: int) -> None:
        self.events: list[dict] = []
        self._url, self._run_id = url, run_id
        self._connected = threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()
        assert self._connected.wait(30), "the event stream did not open"

    def _listen(self) -> None:
        event = None
        try:
            with httpx.stream("GET", f"{self._url}/api/events", params={"run_id": self._run_id},
                              timeout=httpx.Timeout(5, read=None)) as stream:
                self._connected.set()
                for line in stream.iter_lines():
                    if line.startswith("event: "):
                        event = line.removeprefix("event: ")
                    elif line.startswith("data: ") and event == "episode_ended":
                        self.events.append(json.loads(line.removeprefix("data: ")))
        except httpx.HTTPError:
            pass  # the server went away: what was reported so far is what counts

    def join(self, timeout_s: float = 30) -> None:
        self._thread.join(timeout_s)


def _episodes(http: httpx.Client, run_id: int) -> list[dict]:
    return http.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json()["items"]


def _latest_checkpoint(server: ServerProcess, run_id: int) -> int:
    """The episode of the newest checkpoint the (stopped) server recorded for the run."""
    engine = make_engine(server.db_url)
    with make_session_factory(engine)() as session:
        checkpoint = run_store.latest_checkpoint(session, run_id)
    engine.dispose()
    return checkpoint.episode


def _acknowledging(http: httpx.Client, run_id: int) -> str:
    """The run's status, acknowledging the reset it waits for, if any (the operator at work)."""
    run = http.get(f"/api/runs/{run_id}").json()
    if run["pending_reset"] is not None:
        http.post(f"/api/runs/{run_id}/resets/{run['pending_reset']['id']}/ack")
    return run["status"]


def _terminate(server: ServerProcess) -> None:
    """SIGTERM, and the server shuts down cleanly (uvicorn re-raises the signal once it is done)."""
    assert server.signal(signal.SIGTERM) in (0, -signal.SIGTERM)
    log = server.log()
    assert log.rstrip().splitlines()[-2:][0].endswith("Application shutdown complete.") and "Traceback" not in log


@pytest.fixture
def server(tmp_path, tmp_path_factory):
    process = ServerProcess(tmp_path / "server", demo_cache_dir(tmp_path_factory))
    yield process
    process.close()


@pytest.mark.timeout(480)
def test_kill_9_mid_run_loses_nothing_and_resumes_from_the_checkpoint(server):
    headers = server.create_token("night-shift")
    run = {**SMOKE_RUN, "episodes": 16, "reset_every": 3, "auto_reset": True, "checkpoint_every": 2}
    url = server.start()
    with httpx.Client(base_url=url, headers=headers, timeout=30) as http:
        run_id = http.post("/api/runs", json=run).json()["id"]
        listener = EpisodeListener(url, run_id)
        wait_for(lambda: len(listener.events) >= 5, "five episodes reported", RUN_S)
    assert server.signal(signal.SIGKILL) == -signal.SIGKILL
    listener.join()
    reported = [e["episode"] for e in listener.events]
    assert reported == list(range(1, len(reported) + 1)) and len(reported) < run["episodes"]
    checkpoint = _latest_checkpoint(server, run_id)
    assert checkpoint >= 2 and checkpoint % run["checkpoint_every"] == 0

    url = server.start()
    with httpx.Client(base_url=url, headers=headers, timeout=30) as http:
        after = http.get(f"/api/runs/{run_id}").json()
        assert after["status"] == "interrupted"
        stored = _episodes(http, run_id)
        indices = [e["index"] for e in stored]
        assert indices == list(range(1, len(indices) + 1))  # none twice, none missing
        assert set(reported) <= set(indices)  # every episode reported as ended is still there
        by_index = {e["index"]: e for e in stored}

        listener = EpisodeListener(url, run_id)
        assert http.post(f"/api/runs/{run_id}/resume").json()["status"] in ("queued", "running")
        wait_for(lambda: http.get(f"/api/runs/{run_id}").json()["status"] == "finished", "the resumed run", RUN_S)
        first = wait_for(lambda: listener.events and listener.events[0], "the first resumed episode", 10)
        # it continued from the newest checkpoint: its counters go on from that episode, no pretraining again
        assert first["episode"] == checkpoint + 1
        assert first["env_steps"] > by_index[checkpoint]["env_steps"]
        assert first["updates"] > by_index[checkpoint]["updates"]
        final = _episodes(http, run_id)
        assert [e["index"] for e in final] == list(range(1, run["episodes"] + 1))
        assert [e for e in final if e["index"] <= len(indices)] == stored  # the first record of each is kept
        resets = http.get("/api/resets", params={"run_id": run_id, "limit": 1000}).json()["items"]
        numbers = sorted(r["number"] for r in resets)
        assert numbers == list(range(1, len(numbers) + 1)) and all(r["status"] == "acknowledged" for r in resets)


@pytest.mark.timeout(480)
def test_sigterm_stops_at_an_episode_boundary_and_keeps_the_pending_reset(server):
    headers = server.create_token("day-shift")
    run = {**SMOKE_RUN, "episodes": 12, "reset_every": 3}
    url = server.start()
    with httpx.Client(base_url=url, headers=headers, timeout=30) as http:
        run_id = http.post("/api/runs", json=run).json()["id"]
        wait_for(lambda: http.get(f"/api/runs/{run_id}").json()["status"] == "waiting_for_reset", "the reset", RUN_S)
        reset = http.get("/api/resets", params={"run_id": run_id, "status": "pending"}).json()["items"][0]
    _terminate(server)

    url = server.start()
    with httpx.Client(base_url=url, headers=headers, timeout=30) as http:
        after = http.get(f"/api/runs/{run_id}").json()
        assert after["status"] == "interrupted" and after["episodes"] == 3
        assert after["pending_reset"]["id"] == reset["id"]  # still owed
        assert [e["index"] for e in _episodes(http, run_id)] == [1, 2, 3]
        assert http.post(f"/api/runs/{run_id}/resume").status_code == 200
        waiting = wait_for(lambda: (r := http.get(f"/api/runs/{run_id}").json())["status"] == "waiting_for_reset"
                           and r, "the resumed run to ask for its reset", RUN_S)
        assert waiting["pending_reset"]["id"] == reset["id"]  # the same reset, not a second one
        # SIGTERM while practicing: the run stops after the episode under way, checkpointed there
        assert http.post(f"/api/runs/{run_id}/resets/{reset['id']}/ack").json()["acknowledged_by"] == "day-shift"
        wait_for(lambda: http.get(f"/api/runs/{run_id}").json()["episodes"] >= 4, "episode 4", RUN_S)
    _terminate(server)

    checkpoint = _latest_checkpoint(server, run_id)
    url = server.start()
    with httpx.Client(base_url=url, headers=headers, timeout=30) as http:
        after = http.get(f"/api/runs/{run_id}").json()
        assert after["status"] == "interrupted" and 4 <= after["episodes"] < run["episodes"]
        assert checkpoint == after["episodes"]  # written at the boundary where it stopped
        assert [e["index"] for e in _episodes(http, run_id)] == list(range(1, after["episodes"] + 1))
        http.post(f"/api/runs/{run_id}/resume")
        wait_for(lambda: _acknowledging(http, run_id) == "finished", "the run, its resets acknowledged", RUN_S)
        assert [e["index"] for e in _episodes(http, run_id)] == list(range(1, run["episodes"] + 1))
        assert http.get(f"/api/runs/{run_id}").json()["human_resets"] == 3  # after episodes 3, 6 and 9


def test_damaged_checkpoint_refuses_resume_and_no_checkpoint_resumes_from_pretraining(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    headers = operator_headers(settings)
    with TestClient(create_app(settings), headers=headers) as client:
        run_id = client.post("/api/runs", json={**SMOKE_RUN, "episodes": 50, "reset_every": 100,
                                                "checkpoint_every": 1}).json()["id"]
        wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["episodes"] >= 2, "two episodes", RUN_S)
    # the server stopped (its lifespan ended): the run is interrupted with a checkpoint
    engine = make_engine(settings.db_url)
    with make_session_factory(engine)() as session:
        checkpoints = Path(run_store.get_run(session, run_id).work_dir) / "checkpoints"
    engine.dispose()
    newest = checkpoints / (checkpoints / "latest").read_text().strip()
    agent = newest / "agent.pt"
    agent.write_bytes(agent.read_bytes()[: agent.stat().st_size // 2])  # a torn write

    with TestClient(create_app(settings), headers=headers) as client:
        before = client.get(f"/api/runs/{run_id}").json()
        history = client.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json()
        refused = client.post(f"/api/runs/{run_id}/resume")
        assert refused.status_code == 409
        assert "agent.pt" in refused.json()["detail"] and "damaged" in refused.json()["detail"]
        assert client.get(f"/api/runs/{run_id}").json() == before  # still interrupted, nothing changed
        assert client.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json() == history

        shutil.rmtree(checkpoints)  # every checkpoint gone: on from the pretrained policy, the episodes kept
        resumed = client.post(f"/api/runs/{run_id}/resume")
        assert resumed.status_code == 200, resumed.text
        note = resumed.json()["error"]
        assert "without a checkpoint" in note and f"episodes 1..{before['episodes']} are kept" in note
        lost = int(re.search(r"the (\d+) updates of practice since pretraining", note).group(1))
        kept = before["episodes"]
        wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["episodes"] > kept, "the run to go on", RUN_S)
        client.post(f"/api/runs/{run_id}/stop")
        stopped = wait_for(lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] == "stopped" and r,
                           "the resumed run to stop", 60)
        assert stopped["error"] == note  # the run still says what the resume lost
        episodes = client.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json()["items"]
        assert episodes[:kept] == history["items"]
        assert [e["index"] for e in episodes] == list(range(1, len(episodes) + 1))  # numbering goes on
        last_kept, first_new = episodes[kept - 1], episodes[kept]
        density = client.get(f"/api/runs/{run_id}/density").json()["density"]
        assert sum(density) == len(episodes)  # rebuilt from the stored episodes, then counted on
        assert first_new["env_steps"] == last_kept["env_steps"] + first_new["steps"]
        assert lost == 0 or first_new["updates"] < last_kept["updates"]  # back to the pretrained policy's count
        assert client.delete(f"/api/runs/{run_id}").status_code == 204
