"""A robot run in the 3D view, end to end: a real supervisor (uvicorn, the run's worker process, SQLite,
viser) practising on a kitchen robot served in this process and declared real (not simulated), and a
viser client opened on the run. The run's link reaches the tab's robot line, and while an evaluation
task waits for a human to set the scene, the tab says what to set and marks that goal state on the task
graph; acknowledged, the mark goes."""
from __future__ import annotations

import dataclasses
import threading

import httpx
import pytest
import uvicorn

from app.api.application import create_app
from app.api.server import Server
from app.robot.interface import RobotSpec
from app.robot.kitchen_robot import KitchenRobot
from app.robot.server import serve_robot
from app.robot.tokens import hash_token
from app.viz.headless import viser_client
from tests.api_support import demo_cache_dir, free_port, operator_headers, settings_for, wait_for

pytestmark = pytest.mark.timeout(240)
TOKEN = "robot-token-for-the-viz-test-0123456789abcdef"
RUN = {"elements": ["slider", "cabinet"], "preset": "smoke", "episodes": 3, "robot": "kitchen", "auto_reset": True}


class RealKitchen(KitchenRobot):
    """The simulated kitchen declared as a real robot: a human is asked to set each evaluation scene."""

    def spec(self) -> RobotSpec:
        return dataclasses.replace(super().spec(), simulated=False)


def test_the_3d_view_names_the_robot_and_marks_the_scene_a_setup_asks_for(tmp_path, tmp_path_factory):
    robot = RealKitchen(("slider", "cabinet"), seed=0)
    robot_server = serve_robot(robot, f"127.0.0.1:{free_port()}", token_hash=hash_token(TOKEN))
    robots = {"kitchen": {"address": robot_server.address, "token": TOKEN}}
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory), robots=robots)
    settings = settings.model_copy(update={"viser": True, "viser_port": free_port()})
    headers = operator_headers(settings)
    app = create_app(settings)
    port = free_port()
    server = Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", timeout_graceful_shutdown=2))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started, "uvicorn to start", 30)
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", headers=headers, timeout=30) as http:
            run_id = http.post("/api/runs", json=RUN).json()["id"]
            viewer = app.state.viewer
            with viser_client(viewer.port, viewer.run_path(str(run_id))):
                view = wait_for(lambda: next((v for v in viewer.views if v.graph is not None), None),
                                "the tab to show the run's kitchen", 180)
                wait_for(lambda: "**Robot kitchen** (kitchen-sim)" in view.robot_line.content, "the robot line", 30)
                assert view.robot_line.visible and "link connected since" in view.robot_line.content
                setup = wait_for(lambda: next(iter(http.get("/api/resets", params={"status": "pending"})
                                                   .json()["items"]), None), "a setup", 180)
                assert setup["kind"] == "setup"
                wait_for(lambda: view.graph.target == setup["target_state"], "the goal state to set marked", 10)
                assert f"**Set the scene to: {setup['target_label']}**" in view.robot_line.content
                robot.env.reset_to(setup["target_state"])  # the operator sets it, then says so
                http.post(f"/api/runs/{run_id}/resets/{setup['id']}/ack").raise_for_status()
                wait_for(lambda: view.graph.target != setup["target_state"] or "Set the scene" not in
                         view.robot_line.content, "the mark to go once the setup is acknowledged", 10)
            http.post(f"/api/runs/{run_id}/stop").raise_for_status()
    finally:
        server.should_exit = True
        thread.join(timeout=90)
        robot_server.stop()
