"""The console under a training run, in a real browser: one real `dbap serve` (one run at a time,
`DBAP_MAX_CONCURRENT_RUNS=1`) trains a long smoke run (auto reset) through the module while headless
Chromium presses its buttons and points at its plots as an operator does. Nothing is mocked: the
presses are mouse down, a short pause, mouse up, on wherever the button is at that moment.

- 50 presses on Pause / Resume while the run trains all land (the run pauses or resumes each time),
  while the page updates live between them, and Stop stays the node it was;
- a hover tip on the live entropy plot stays shown (the same node) through 10 live updates, and a
  drag-zoom keeps its episodes through 10 more while the data grows;
- the wheel zooms around the pointer, shift-drag and a middle-button drag pan, a double-click goes back;
- a second run started from the form is queued, and the form and its page say it waits behind the run
  that trains; the labels say what the smoke preset does (evaluates once, at the end; a failed task's
  budget of 3 in Compare);
- at 360, 390 and 414 px wide no page (runs list, run page, new run form, compare, settings) is wider
  than the screen, and the header says who is signed in in full."""
from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Browser, Page, expect

from tests.api_support import wait_for
from tests.test_browser import RUN_TIMEOUT_MS, chromium, plotted, running_server

pytestmark = pytest.mark.timeout(900)
PRESSES = 50
PRESS_MS = 120  # how long a finger rests on the button
LONG_RUN = {"elements": ["slider"], "preset": "smoke", "episodes": 100_000, "reset_every": 10_000, "auto_reset": True,
            "seed": 3}
PHONES = (360, 390, 414)


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[tuple[str, str]]:
    data_dir = tmp_path_factory.mktemp("live") / "server"
    with pytest.MonkeyPatch.context() as env:
        env.setitem(os.environ, "DBAP_MAX_CONCURRENT_RUNS", "1")
        with running_server(data_dir, operator="live-operator") as running:
            yield running


@pytest.fixture(scope="module")
def training(server) -> Iterator[int]:
    """The id of a smoke run that practises through the whole module (stopped after)."""
    url, token = server
    auth = {"Authorization": f"Bearer {token}"}
    run = httpx.post(f"{url}/api/runs", json=LONG_RUN, headers=auth, timeout=30)
    assert run.status_code == 201, run.text
    run_id = run.json()["id"]
    wait_for(lambda: httpx.get(f"{url}/api/runs/{run_id}").json()["episodes"] >= 3, "the run to practise",
             timeout_s=RUN_TIMEOUT_MS / 1000)
    yield run_id
    httpx.post(f"{url}/api/runs/{run_id}/stop", headers=auth, timeout=30)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with chromium() as b:
        yield b


def tab(browser: Browser, token: str, width: int = 1280, height: int = 900, errors: list[str] | None = None) -> Page:
    context = browser.new_context(viewport={"width": width, "height": height}, is_mobile=width < 600)
    context.add_init_script(f"localStorage.setItem('dbap.operatorToken', {token!r})")
    page = context.new_page()
    if errors is not None:
        page.on("pageerror", lambda error: errors.append(str(error)))
    return page


def status(url: str, run_id: int) -> str:
    return httpx.get(f"{url}/api/runs/{run_id}", timeout=30).json()["status"]


def press(page: Page, testid: str) -> None:
    """A person's click: the pointer moves onto the button, presses, rests, lets go."""
    button = page.get_by_test_id(testid)
    expect(button).to_be_enabled()
    box = button.bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.wait_for_timeout(PRESS_MS)
    page.mouse.up()


def test_fifty_presses_on_pause_and_resume_all_land(browser: Browser, server, training: int) -> None:
    url, token = server
    errors: list[str] = []
    page = tab(browser, token, errors=errors)
    page.goto(f"{url}/#/runs/{training}")
    expect(page.get_by_test_id("action-pause")).to_be_visible()
    page.get_by_test_id("action-stop").evaluate("(b) => { b.kept = true; }")
    # every live update that reaches the page: the counters' text changes
    page.get_by_test_id("stat-episodes").evaluate("""(el) => { window.updates = 0;
        new MutationObserver(() => { window.updates += 1; }).observe(el, {characterData: true, childList: true, subtree: true}); }""")
    landed = []
    for i in range(PRESSES):
        before = status(url, training)
        action, after = ("resume", "running") if before == "paused" else ("pause", "paused")
        if action == "pause":  # the page has had live updates since the last resume: presses land amid them
            seen = page.evaluate("window.updates")
            page.wait_for_function(f"window.updates > {seen}", timeout=60_000)
        press(page, f"action-{action}")
        try:
            wait_for(lambda: status(url, training) == after, f"press {i + 1} ({action}) to land", timeout_s=30)
            landed.append(action)
        except AssertionError:
            pass
        expect(page.get_by_test_id("action-resume" if after == "paused" else "action-pause")).to_be_visible(timeout=30_000)
    assert len(landed) == PRESSES, f"{len(landed)} of {PRESSES} presses landed"
    assert page.evaluate("window.updates") >= PRESSES // 2  # the page updated live between the presses
    assert page.get_by_test_id("action-stop").evaluate("(b) => b.kept === true")  # never rebuilt
    assert status(url, training) == "running"
    assert errors == []
    page.context.close()


def _plot_box(page: Page, testid: str) -> dict:
    plot = page.get_by_test_id(testid)
    plot.scroll_into_view_if_needed()
    return plot.get_by_test_id("plot-hit").bounding_box()


def _updates(page: Page, testid: str, count: int, check) -> None:
    """Wait for `count` live updates of a plot (its episodes grow), calling check() after each."""
    seen = plotted(page.get_by_test_id(testid))["episodes"]
    for _ in range(count):
        seen = wait_for(lambda: (n := plotted(page.get_by_test_id(testid))["episodes"]) > seen and n,
                        "a live update of the plot", timeout_s=60, every_s=0.1)
        check()


def test_a_hover_tip_and_a_zoom_survive_live_updates(browser: Browser, server, training: int) -> None:
    url, token = server
    errors: list[str] = []
    page = tab(browser, token, errors=errors)
    page.goto(f"{url}/#/runs/{training}")
    plot = page.get_by_test_id("entropy-plot")
    expect(plot.locator("canvas")).to_have_count(1)
    box = _plot_box(page, "entropy-plot")
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    tip = plot.get_by_test_id("plot-tip")
    expect(tip).to_be_visible()
    expect(tip).to_contain_text("episode")
    tip.evaluate("(el) => { el.kept = true; }")
    plot.locator("canvas").evaluate("(el) => { el.kept = true; }")

    def tip_stays() -> None:
        assert tip.is_visible() and "episode" in tip.inner_text()
        assert tip.evaluate("(el) => el.kept === true") and plot.locator("canvas").evaluate("(el) => el.kept === true")

    _updates(page, "entropy-plot", 10, tip_stays)

    page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.5)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.6, box["y"] + box["height"] * 0.5, steps=6)
    page.mouse.up()
    expect(plot.get_by_test_id("plot-unzoom")).to_contain_text("Reset zoom (episodes")
    zoomed = plotted(plot)
    full = zoomed["episodes"]
    assert zoomed["x"][1] < full  # a part of the episodes

    def zoom_stays() -> None:
        now = plotted(plot)
        assert now["x"] == pytest.approx(zoomed["x"]), "a live update reset the zoom"
        assert plot.get_by_test_id("plot-unzoom").is_visible()

    _updates(page, "entropy-plot", 10, zoom_stays)
    assert plotted(plot)["episodes"] >= full + 10  # the data grew under the kept zoom
    plot.get_by_test_id("plot-unzoom").click()
    expect(plot.get_by_test_id("plot-unzoom")).to_have_count(0)
    whole = plotted(plot)  # one read: the run goes on growing between two
    assert whole["x"][1] >= whole["episodes"] - 1  # the whole run again
    assert errors == []
    page.context.close()


def _drag(page, start: tuple[float, float], dx: float, button: str) -> None:
    """A horizontal drag of `dx` pixels from `start` with one mouse button."""
    page.mouse.move(*start)
    page.mouse.down(button=button)
    page.mouse.move(start[0] + dx, start[1], steps=5)
    page.mouse.up(button=button)


def test_the_wheel_zooms_and_a_drag_pans(browser: Browser, server, training: int) -> None:
    url, token = server
    page = tab(browser, token)
    page.goto(f"{url}/#/runs/{training}")
    plot = page.get_by_test_id("entropy-plot")
    expect(plot.locator("canvas")).to_have_count(1)
    box = _plot_box(page, "entropy-plot")
    centre = (box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    page.mouse.move(*centre)
    before = plotted(plot)["x"]
    for _ in range(3):
        page.mouse.wheel(0, -120)  # away from the operator: in
        page.wait_for_timeout(100)
    expect(plot.get_by_test_id("plot-unzoom")).to_be_visible()
    zoomed = plotted(plot)["x"]
    span = zoomed[1] - zoomed[0]
    assert span < 0.7 * (before[1] - before[0])
    assert zoomed[0] > before[0]  # around the pointer, not from the start

    page.keyboard.down("Shift")  # shift-drag to the right: earlier episodes come into view
    _drag(page, centre, box["width"] * 0.15, "left")
    page.keyboard.up("Shift")
    panned = plotted(plot)["x"]
    assert panned[0] < zoomed[0] and panned[1] - panned[0] == pytest.approx(span)
    expect(plot.locator(".u-select")).to_have_css("width", "0px")  # no zoom band was drawn by the pan

    _drag(page, centre, -box["width"] * 0.1, "middle")  # the middle button to the left: later episodes
    again = plotted(plot)["x"]
    assert again[0] > panned[0] and again[1] - again[0] == pytest.approx(span)

    page.mouse.dblclick(*centre)
    expect(plot.get_by_test_id("plot-unzoom")).to_have_count(0)
    page.context.close()


def test_a_second_run_waits_and_says_behind_what(browser: Browser, server, training: int) -> None:
    url, token = server
    page = tab(browser, token)
    page.goto(f"{url}/#/new")
    note = page.get_by_test_id("form-queue-note")
    expect(note).to_contain_text(f"This server trains 1 run at a time (set by DBAP_MAX_CONCURRENT_RUNS), "
                                 f"so a new run waits behind run #{training} running")
    for element in ("slider", "cabinet"):
        page.get_by_test_id(f"element-{element}").set_checked(element == "slider")
    page.get_by_test_id("input-preset").select_option("smoke")
    page.get_by_test_id("input-episodes").fill("3")
    page.get_by_test_id("input-auto_reset").check()
    page.get_by_test_id("start-run").click()
    expect(page.get_by_test_id("run-status")).to_have_text("queued")
    queued = int(page.url.rsplit("/", 1)[1])
    expect(page.get_by_test_id("queue-note")).to_have_text(
        f"Queued: This server trains 1 run at a time (set by DBAP_MAX_CONCURRENT_RUNS), so this run waits behind "
        f"run #{training} running; it starts by itself when a slot frees.")
    assert status(url, queued) == "queued"
    third = httpx.post(f"{url}/api/runs", json={**LONG_RUN, "episodes": 3}, headers={"Authorization": f"Bearer {token}"},
                       timeout=30).json()["id"]
    page.goto(f"{url}/#/runs/{third}")
    expect(page.get_by_test_id("queue-note")).to_contain_text(
        f"waits behind run #{training} running, and after #{queued}, queued before it;")

    # Labels as the smoke preset runs: it evaluates once, after the last episode.
    page.goto(f"{url}/#/runs/{training}")
    expect(page.get_by_test_id("success-plot")).to_have_text(
        "No evaluation yet: the smoke preset evaluates once, after the last episode.")
    expect(page.get_by_test_id("stat-success").locator("xpath=..")).to_contain_text("this preset evaluates once, at the end")
    page.goto(f"{url}/#/compare?runs={training},{queued}")
    expect(page.get_by_test_id("path-budget")).to_have_text("a failed task counts the budget, 3")

    for waiting in (queued, third):  # the queued runs go: stopped, so the module's run keeps the machine
        stopped = httpx.post(f"{url}/api/runs/{waiting}/stop", headers={"Authorization": f"Bearer {token}"}, timeout=30)
        assert stopped.status_code == 200, stopped.text
    page.context.close()


@pytest.mark.parametrize("width", PHONES)
def test_no_page_is_wider_than_a_phone(browser: Browser, server, training: int, width: int) -> None:
    url, token = server
    errors: list[str] = []
    page = tab(browser, token, width=width, height=844, errors=errors)
    other = httpx.post(f"{url}/api/runs", json={**LONG_RUN, "episodes": 2},
                       headers={"Authorization": f"Bearer {token}"}, timeout=30).json()["id"]
    httpx.post(f"{url}/api/runs/{other}/stop", headers={"Authorization": f"Bearer {token}"}, timeout=30)
    pages = {"runs list": ("#/runs", "runs-table"), "run page": (f"#/runs/{training}", "entropy-plot"),
             "new run form": ("#/new", "new-run-form"), "compare": (f"#/compare?runs={training},{other}", "compare-entropy"),
             "settings": ("#/settings", None)}
    for name, (address, testid) in pages.items():
        page.goto(f"{url}/{address}")
        if testid:
            expect(page.get_by_test_id(testid)).to_be_visible()
        else:
            page.wait_for_function("document.getElementById('main').children.length > 0")
        page.wait_for_timeout(500)  # a live update or two
        assert page.evaluate("document.documentElement.scrollWidth") == width, f"{name} at {width} px"
        signed = page.get_by_test_id("token-button")
        expect(signed).to_have_text("signed in as live-operator")
        right = signed.bounding_box()
        assert right["x"] >= 0 and right["x"] + right["width"] <= width, f"the header's sign-in is cut off on the {name}"
    assert errors == []
    page.context.close()
