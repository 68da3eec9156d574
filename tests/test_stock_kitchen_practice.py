"""A robot no one here wrote: the stock gymnasium-robotics FrankaKitchen-v1 (`gymnasium.make`), wrapped by
the example of docs/robot.md (app/robot/gym_kitchen.py), served by `dbap robot serve --sim gym-kitchen`
in a process of its own and practised end to end by a real supervisor: pretraining on our scripted
play, practice episodes on the stock env, its evaluation start states set through the setup flow."""
from __future__ import annotations

import json

import httpx
import pytest

from tests.api_support import live_server, operator_headers, settings_for, wait_for
from tests.robot_support import RobotProcess

pytestmark = pytest.mark.timeout(300)
RUN = {"elements": ["slider", "cabinet"], "preset": "smoke", "episodes": 8, "reset_every": 4, "seed": 0,
       "robot": "franka", "auto_reset": True, "auto_setup": True}


def test_the_stock_franka_kitchen_practises_a_smoke_run_through_the_robot_server(tmp_path, tmp_path_factory):
    robot = RobotProcess(tmp_path, "--sim", "gym-kitchen", "--elements", "slider,cabinet")
    robot.start()
    settings = settings_for(tmp_path, tmp_path_factory.getbasetemp() / "demo-cache",
                            robots=json.loads(robot.declaration("franka")))
    try:
        with live_server(settings) as url, httpx.Client(base_url=url, headers=operator_headers(settings),
                                                        timeout=30) as http:
            run_id = http.post("/api/runs", json=RUN).json()["id"]
            done = wait_for(lambda: (r := http.get(f"/api/runs/{run_id}").json())["status"] in ("finished", "failed")
                            and r, "the run on the stock kitchen to end", 240)
            episodes = http.get(f"/api/runs/{run_id}/episodes").json()["items"]
            evaluations = http.get(f"/api/runs/{run_id}/evaluations").json()["items"]
            setups = [r for r in http.get(f"/api/runs/{run_id}/resets").json()["items"] if r["kind"] == "setup"]
    finally:
        robot.close()
    assert done["status"] == "finished", done["error"]
    assert done["robot"]["robot_id"] == "gym-franka-kitchen" and done["human_resets"] == 1
    assert [e["index"] for e in episodes] == list(range(1, RUN["episodes"] + 1))
    assert len(evaluations) == 1 and len(evaluations[0]["tasks"]) == 4
    assert setups and all(s["acknowledged_by"] == "auto" for s in setups)
