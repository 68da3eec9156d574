"""A run on a robot that dies under it: the simulated kitchen behind `dbap robot serve` in a process of
its own, a real supervisor (uvicorn, the run's worker process, SQLite), and a kill -9 of the robot in the
middle of practice, then a restart on the same port (a new session).

The run waits with the reason (`waiting_for_robot`, the open fault in the run, the `robot_lost` event
and its webhook), reconnects, asks the human reset a restarted robot needs, and goes on. Its
episodes stay 1..n without a gap, the episode the robot died in is recorded as aborted, and the
replay buffer and the density hold exactly the recorded episodes."""
from __future__ import annotations

import json
import threading
from pathlib import Path

import httpx
import numpy as np
import pytest

from storage import runs as run_store
from storage.db import make_engine, make_session_factory
from tests.api_support import WebhookReceiver, live_server, operator_headers, settings_for, wait_for
from tests.robot_support import RobotProcess

pytestmark = pytest.mark.timeout(420)
RUN = {"elements": ["slider", "cabinet"], "preset": "smoke", "episodes": 60, "reset_every": 1000, "seed": 0,
       "robot": "kitchen", "auto_reset": True, "auto_setup": True}


class Events:
    """The names of the server's SSE events for one run, in order, collected in a thread."""

    def __init__(self, url: str, run_id: int) -> None:
        self.names: list[str] = []
        self.data: list[dict] = []
        self._open = threading.Event()
        threading.Thread(target=self._listen, args=(url, run_id), daemon=True).start()
        assert self._open.wait(30), "the event stream did not open"

    def _listen(self, url: str, run_id: int) -> None:
        name = None
        try:
            with httpx.stream("GET", f"{url}/api/events", params={"run_id": run_id},
                              timeout=httpx.Timeout(5, read=None)) as stream:
                self._open.set()
                for line in stream.iter_lines():
                    if line.startswith("event: "):
                        name = line.removeprefix("event: ")
                    elif line.startswith("data: "):
                        self.names.append(name)
                        self.data.append(json.loads(line.removeprefix("data: ")))
        except httpx.HTTPError:
            pass


@pytest.fixture()
def robot(tmp_path: Path):
    process = RobotProcess(tmp_path, "--sim", "kitchen", "--elements", "slider,cabinet")
    process.start()
    yield process
    process.close()


def test_a_killed_robot_pauses_the_run_which_resumes_once_it_is_back(tmp_path, robot, tmp_path_factory):
    receiver = WebhookReceiver()  # the operator's phone, through a webhook
    settings = settings_for(tmp_path, tmp_path_factory.getbasetemp() / "demo-cache",
                            robots=json.loads(robot.declaration()),
                            notify_url=f"http://127.0.0.1:{receiver.server_port}/hook",
                            notify_events="robot_lost,robot_back")  # robot_back: asked for (no human needed)
    headers = operator_headers(settings)
    with live_server(settings) as url, httpx.Client(base_url=url, headers=headers, timeout=30) as http:
        run_id = http.post("/api/runs", json=RUN).json()["id"]
        events = Events(url, run_id)
        wait_for(lambda: http.get(f"/api/runs/{run_id}").json()["episodes"] >= 5, "five episodes on the robot", 240)
        robot.kill()
        waiting = wait_for(lambda: (r := http.get(f"/api/runs/{run_id}").json())["status"] == "waiting_for_robot"
                           and r, "the run to wait for its robot", 60)
        assert "unreachable" in waiting["robot_fault"]["reason"], waiting["robot_fault"]
        assert "robot_lost" in events.names
        robot.start()  # the robot's computer comes back: a new session, the scene unknown
        done = wait_for(lambda: (r := http.get(f"/api/runs/{run_id}").json())["status"] in ("finished", "failed")
                        and r, "the run to finish after the robot came back", 300)
        assert done["status"] == "finished", done["error"]
        episodes = http.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json()["items"]
        faults = http.get(f"/api/runs/{run_id}/faults").json()["items"]
        resets = http.get(f"/api/runs/{run_id}/resets").json()["items"]
        density = http.get(f"/api/runs/{run_id}/density").json()["density"]

    assert [e["index"] for e in episodes] == list(range(1, RUN["episodes"] + 1))  # contiguous, none twice
    assert len(faults) == 1 and faults[0]["resolved_at"] is not None and faults[0]["restarted"]
    aborted = faults[0]["aborted_episode"]
    assert aborted is not None and 5 < aborted <= RUN["episodes"], faults[0]  # killed mid-episode
    # The restarted robot's scene was put back by a (here automatic) human reset, saying why.
    assert any(r["kind"] == "reset" and "restarted" in (r["reason"] or "") for r in resets), resets
    assert events.names.index("robot_lost") < events.names.index("robot_back")
    told = {body["event"]: body["text"] for body in receiver.bodies}
    assert told["robot_lost"].startswith("Robot kitchen unreachable since ") and f"run #{run_id} waits" in told["robot_lost"]
    assert told["robot_back"].startswith("Robot kitchen is back (restarted")
    receiver.shutdown()

    # The final checkpoint's replay holds the demonstrations and exactly the recorded episodes' steps,
    # and the density counts exactly the recorded episodes: the aborted one is in neither.
    engine = make_engine(settings.db_url)
    with make_session_factory(engine)() as session:
        checkpoint = Path(run_store.latest_checkpoint(session, run_id).path)
    engine.dispose()
    with np.load(checkpoint / "replay.npz") as replay:
        practice_rows = int((~replay["offline"]).sum())
    assert practice_rows == sum(e["steps"] for e in episodes)
    assert sum(density) == len(episodes)


def test_a_run_waiting_for_its_robot_can_be_paused_resumed_and_stopped(tmp_path, robot, tmp_path_factory):
    settings = settings_for(tmp_path, tmp_path_factory.getbasetemp() / "demo-cache",
                            robots=json.loads(robot.declaration()))
    with live_server(settings) as url, httpx.Client(base_url=url, headers=operator_headers(settings),
                                                    timeout=30) as http:
        run_id = http.post("/api/runs", json={**RUN, "episodes": 5000}).json()["id"]
        wait_for(lambda: http.get(f"/api/runs/{run_id}").json()["episodes"] >= 2, "practice on the robot", 240)
        robot.kill()
        status = lambda: http.get(f"/api/runs/{run_id}").json()["status"]  # noqa: E731
        wait_for(lambda: status() == "waiting_for_robot", "the run to wait for its robot", 60)
        assert http.post(f"/api/runs/{run_id}/pause").json()["status"] == "paused"
        assert http.post(f"/api/runs/{run_id}/resume").json()["status"] == "waiting_for_robot"  # what it was doing
        http.post(f"/api/runs/{run_id}/stop").raise_for_status()
        wait_for(lambda: status() == "stopped", "the waiting run to stop", 30)
        run = http.get(f"/api/runs/{run_id}").json()
        episodes = http.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json()["items"]
    assert [e["index"] for e in episodes] == list(range(1, run["episodes"] + 1))
    assert run["robot_fault"] is None or run["robot_fault"]["resolved_at"] is None  # it never came back
