"""A robot run as the operator sees it, in a real browser: one real `dbap serve` subprocess that
practises on robots served in this test's own process (`app.robot.server.serve_robot` over the MuJoCo
kitchen), and Debian's headless Chromium under Playwright. No part is mocked.

- The setup flow: a kitchen robot that declares itself real (not simulated), so a human sets each
  evaluation task's scene. The setup banner says what to set and shows the robot's own reading, live;
  "Scene is set" on a scene left as it was is asked again with the reason; once this test's "hands" set
  the scene (`robot.env.reset_to`, in the process that owns the kitchen) the reading turns ✓ in place,
  and the run goes on to `finished`.
- The robot-unreachable banner: the robot server stops under a practising run; every page says the
  robot is unreachable since when; served again on the same port (a new session) the banner goes, the
  reset a restarted robot needs follows (auto reset), practice goes on, and Stop on the run page stops it.
"""
from __future__ import annotations

import dataclasses
import json
import re
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Browser, Page, expect

from app.robot.interface import RobotSpec
from app.robot.kitchen_robot import KitchenRobot
from app.robot.server import RobotServer, serve_robot
from app.robot.tokens import hash_token
from tests.test_browser import browser, free_port, running_server, signed_in_page  # noqa: F401 (browser: a fixture)

pytestmark = pytest.mark.timeout(300)
TOKEN = "robot-token-for-the-browser-tests-0123456789"
ELEMENTS = ("slider", "cabinet")
START_MS = 120_000  # the run's worker process, its smoke demos and pretraining, on 2 loaded cores
LINK_MS = 15_000  # a robot_link event comes about once a second; a lost robot is noticed within seconds


class RealKitchen(KitchenRobot):
    """The simulated kitchen declared as a real robot: it cannot arrange its own scene, so the run asks a
    human (this test) to set each evaluation task's start state."""

    def spec(self) -> RobotSpec:
        return dataclasses.replace(super().spec(), simulated=False)


class ServedRobot:
    """A robot behind its robot server on a fixed loopback port (a robot's address stays the same when
    its server restarts: a new session)."""

    def __init__(self, robot: KitchenRobot) -> None:
        self.robot = robot
        self.address = f"127.0.0.1:{free_port()}"
        self.server: RobotServer | None = None

    def start(self) -> None:
        deadline = time.monotonic() + 30
        while True:
            try:
                self.server = serve_robot(self.robot, self.address, token_hash=hash_token(TOKEN))
                return
            except OSError:  # the port of the server just stopped is not free again yet
                assert time.monotonic() < deadline, f"cannot serve the robot on {self.address} again"
                time.sleep(0.2)

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()

    @property
    def declaration(self) -> dict[str, str]:
        return {"address": self.address, "token": TOKEN}


@pytest.fixture(scope="module")
def robots() -> Iterator[dict[str, ServedRobot]]:
    """"kitchen": a real robot as far as the run can tell; "sim": a simulated one."""
    served = {"kitchen": ServedRobot(RealKitchen(ELEMENTS, seed=0)), "sim": ServedRobot(KitchenRobot(ELEMENTS, seed=0))}
    for robot in served.values():
        robot.start()
    yield served
    for robot in served.values():
        robot.stop()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory, robots: dict[str, ServedRobot]) -> Iterator[tuple[str, str]]:
    """One `dbap serve` that declares both robots (DBAP_ROBOTS, read from its environment)."""
    declared = json.dumps({name: robot.declaration for name, robot in robots.items()})
    with pytest.MonkeyPatch.context() as env:
        env.setenv("DBAP_ROBOTS", declared)
        with running_server(tmp_path_factory.mktemp("browser-robot") / "server") as running:
            yield running


@pytest.fixture
def page(browser: Browser, server: tuple[str, str]) -> Iterator[Page]:
    """A tab of its own, signed in with the URL the operator is given; fails the test on any page error."""
    tab = signed_in_page(browser, *server)
    errors: list[str] = []
    tab.on("pageerror", lambda error: errors.append(str(error)))
    yield tab
    tab.context.close()
    assert errors == []


def run_of(url: str, run_id: int) -> dict:
    return httpx.get(f"{url}/api/runs/{run_id}", timeout=10).json()


def set_scene(served: ServedRobot, goal_state: int) -> None:
    """The operator's hands: the kitchen's elements put in `goal_state`, the arm home."""
    served.robot.env.reset_to(goal_state)


def test_the_operator_sets_each_evaluation_scene_beside_the_robots_live_reading(
        page: Page, server: tuple[str, str], robots: dict[str, ServedRobot]) -> None:
    url, _ = server
    runs_before = httpx.get(f"{url}/api/runs").json()["total"]
    page.goto(f"{url}/#/new")
    # The form offers the declared robots after the simulated kitchen; auto setup only once one is picked.
    robot_select = page.get_by_test_id("input-robot")
    expect(robot_select.locator("option")).to_have_text(
        ["simulated kitchen (this server)", f"kitchen — {robots['kitchen'].address}", f"sim — {robots['sim'].address}"])
    expect(page.get_by_test_id("input-auto_setup")).to_be_hidden()
    # A robot the server does not declare (a stale form) is refused under the field, starting nothing.
    robot_select.evaluate("select => select.append(new Option('ghost', 'ghost'))")
    robot_select.select_option("ghost")
    page.get_by_test_id("start-run").click()
    expect(page.get_by_test_id("error-robot")).to_contain_text("robot 'ghost' is not declared")
    assert httpx.get(f"{url}/api/runs").json()["total"] == runs_before
    robot_select.select_option("kitchen")
    expect(page.get_by_test_id("error-robot")).to_be_hidden()
    expect(page.get_by_test_id("input-auto_setup")).to_be_visible()
    page.get_by_test_id("input-preset").select_option("smoke")
    page.get_by_test_id("input-episodes").fill("3")
    page.get_by_test_id("input-auto_reset").check()
    page.get_by_test_id("start-run").click()
    expect(page).to_have_url(re.compile(r"#/runs/\d+$"))
    run_id = int(page.url.rsplit("/", 1)[1])
    config = run_of(url, run_id)["config"]
    assert (config["robot"], config["auto_setup"], config["auto_reset"], config["episodes"]) == ("kitchen", False, True, 3)
    page.get_by_test_id("notify-dismiss").click()  # the run will ask for scene setups: offered once

    # The run page's Robot panel: the robot, its link and its own reading, once the worker reports.
    panel = page.get_by_test_id("robot-panel")
    expect(panel.get_by_test_id("robot-name")).to_have_text("kitchen")
    expect(panel.get_by_test_id("robot-state")).to_have_text("connected", timeout=START_MS)
    expect(panel.get_by_test_id("robot-robot_id")).to_have_text("kitchen-sim")
    expect(panel.get_by_test_id("reading-slider")).to_contain_text("slider")
    expect(page.get_by_test_id("faults-empty")).to_be_visible()

    # Evaluation: a task whose start state the robot does not read asks the operator to set it.
    banner = page.get_by_test_id("setup-banner")
    expect(banner).to_have_count(1, timeout=START_MS)
    first = banner.get_attribute("data-reset-id")
    target = int(banner.get_attribute("data-target-state"))
    pending = httpx.get(f"{url}/api/resets", params={"status": "pending"}).json()["items"][0]
    assert (pending["kind"], pending["target_state"]) == ("setup", target)
    expect(banner.get_by_test_id("setup-target")).to_have_text(pending["target_label"])
    expect(banner).to_contain_text(f"Set the scene to: {pending['target_label']} — run #{run_id} is waiting for you (evaluation)")
    expect(banner.get_by_test_id("setup-reading")).to_contain_text("✗ (wants")
    expect(banner.get_by_test_id("setup-done")).to_have_text("Scene is set")
    expect(page.get_by_test_id("run-status")).to_have_text("waiting for reset")
    assert page.title().startswith("(1) Setup needed")

    # "Scene is set" on a scene left as it was: the run reads the robot and asks again, saying why.
    banner.get_by_test_id("setup-done").click()
    again = page.locator(f'[data-testid="setup-banner"]:not([data-reset-id="{first}"])')
    expect(again).to_have_count(1, timeout=LINK_MS)
    expect(again.get_by_test_id("setup-reason")).to_contain_text("the robot reads")
    expect(again.get_by_test_id("setup-reason")).to_contain_text(f"not {pending['target_label']}: set it again")
    assert int(again.get_attribute("data-target-state")) == target

    # The operator sets the scene: the reading turns ✓ in place (robot_link), the button and the page's
    # Stop are the very nodes they were (a pointer over them keeps its click).
    again.get_by_test_id("setup-done").evaluate("button => { button.dataset.kept = 'yes'; }")
    page.get_by_test_id("action-stop").evaluate("button => { button.dataset.kept = 'yes'; }")
    setups = 1
    while True:
        set_scene(robots["kitchen"], target)
        for element in ELEMENTS:
            expect(again.get_by_test_id(f"reading-{element}")).to_contain_text("✓", timeout=LINK_MS)
        if setups == 1:
            assert again.get_by_test_id("setup-done").get_attribute("data-kept") == "yes"
            assert page.get_by_test_id("action-stop").get_attribute("data-kept") == "yes"
        done = again.get_attribute("data-reset-id")
        again.get_by_test_id("setup-done").click()
        expect(page.locator(f'[data-reset-id="{done}"]')).to_have_count(0, timeout=LINK_MS)
        # The next task's setup, unless the robot already reads its start state, or the run's end.
        deadline = time.monotonic() + 60
        while (status := run_of(url, run_id)["status"]) != "finished" and not page.get_by_test_id("setup-banner").count():
            assert status in ("running", "waiting_for_reset"), status
            assert time.monotonic() < deadline, "neither the next setup nor the run's end came"
            time.sleep(0.2)
        if status == "finished":
            break
        again = page.get_by_test_id("setup-banner")
        target = int(again.get_attribute("data-target-state"))
        setups += 1
        assert setups <= 4, "a smoke run evaluates 4 tasks: at most 4 setups"
    expect(page.get_by_test_id("run-status")).to_have_text("finished", timeout=LINK_MS)
    expect(page.get_by_test_id("setup-banner")).to_have_count(0)
    # The run's reset history lists the setups it asked for, the one asked again among them, each
    # acknowledged by the operator.
    expect(page.get_by_test_id("reset-row").filter(has_text="set it again")).to_have_count(1)
    asked = [r for r in httpx.get(f"{url}/api/runs/{run_id}/resets").json()["items"] if r["kind"] == "setup"]
    assert len(asked) == setups + 1 and {r["acknowledged_by"] for r in asked} == {"browser-operator"}
    page.goto(f"{url}/#/runs")
    expect(page.locator(f'tr[data-run-id="{run_id}"]').get_by_test_id("run-robot")).to_have_text("on robot kitchen")


def test_a_robot_that_stops_answering_is_shown_on_every_page_until_it_is_back(
        page: Page, server: tuple[str, str], robots: dict[str, ServedRobot]) -> None:
    url, token = server
    served = robots["sim"]
    body = {"elements": list(ELEMENTS), "preset": "smoke", "episodes": 2000, "robot": "sim", "auto_reset": True,
            "auto_setup": True}
    run_id = httpx.post(f"{url}/api/runs", json=body, headers={"Authorization": f"Bearer {token}"}, timeout=30).json()["id"]
    page.goto(f"{url}/#/runs")
    row = page.locator(f'tr[data-run-id="{run_id}"]')
    expect(row.get_by_test_id("run-robot")).to_have_text("on robot sim")
    expect(row.get_by_test_id("run-episodes")).not_to_have_text("0", timeout=START_MS)  # it practises
    resets_before = run_of(url, run_id)["human_resets"]

    served.stop()  # the robot's computer goes away
    banner = page.get_by_test_id("robot-banner")
    expect(banner).to_have_count(1, timeout=LINK_MS)
    expect(banner.get_by_test_id("robot-banner-name")).to_have_text("sim")
    expect(banner).to_contain_text(f"unreachable since {banner.get_by_test_id('robot-banner-since').inner_text()}")
    expect(banner).to_contain_text(f"run #{run_id} waits and reconnects by itself")
    expect(banner.get_by_test_id("robot-banner-reason")).to_contain_text("unreachable")
    assert banner.get_by_role("button").count() == 0  # nothing to click but the run
    expect(page).to_have_title(re.compile(r"^\(1\) Robot unreachable"))
    expect(row.get_by_test_id("run-status")).to_have_text("waiting for robot")
    banner.get_by_test_id("robot-banner-run").click()  # the run's page says it too
    expect(page).to_have_url(re.compile(rf"#/runs/{run_id}$"))
    expect(page.get_by_test_id("robot-banner")).to_have_count(1)
    expect(page.locator(".page-head").get_by_test_id("run-status")).to_have_text("waiting for robot")
    expect(page.get_by_test_id("robot-state")).to_have_text("unreachable", timeout=LINK_MS)
    expect(page.get_by_test_id("fault-row")).to_have_count(1, timeout=LINK_MS)

    served.start()  # back on the same port: a new session, the scene unknown
    expect(page.get_by_test_id("robot-banner")).to_have_count(0, timeout=60_000)
    expect(page.get_by_test_id("robot-state")).to_have_text("connected", timeout=LINK_MS)
    expect(page.get_by_test_id("fault-row").first).to_contain_text("yes: a reset followed", timeout=LINK_MS)
    episodes = run_of(url, run_id)["episodes"]
    deadline = time.monotonic() + 60
    while not ((run := run_of(url, run_id))["human_resets"] > resets_before and run["episodes"] > episodes):
        assert time.monotonic() < deadline, f"no reset and no practice after the robot came back: {run}"
        time.sleep(0.3)
    assert run["status"] in ("running", "waiting_for_reset")
    page.once("dialog", lambda dialog: dialog.accept())  # Stop asks first
    page.get_by_test_id("action-stop").click()
    expect(page.locator(".page-head").get_by_test_id("run-status")).to_have_text("stopped", timeout=30_000)
    expect(page.get_by_test_id("robot-banner")).to_have_count(0)
