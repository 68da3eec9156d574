"""The operator's round trip in a real browser: one real `dbap serve` process per module on a free
port with its own SQLite file, one headless Debian Chromium driven by Playwright. The operator signs
in with the URL the server printed, starts a run from the form, the reset banner appears when the
run waits, "Reset done" lets the run go on past the reset (a second tab that clicks too is told who
won), the page ends showing the finished run with its reset history, the operator names the run and
deletes it; /docs loads from the server alone. No part is mocked.

Chromium comes from Debian's package (`.ci/run` installs it); `playwright install` is never used, and
a missing browser fails this test instead of skipping it."""
from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest
from PIL import Image
from playwright.sync_api import Browser, Locator, Page, expect, sync_playwright

CHROMIUM = Path("/usr/bin/chromium")
# Without the background-networking flags Chromium keeps dialling Google's hosts, which this
# offline machine refuses; the sandbox cannot start as root.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
SERVER_START_S = 60
RUN_TIMEOUT_MS = 180_000  # a worker process's start, demos, pretraining, smoke episodes: 2 loaded cores


def create_token(db_url: str, name: str) -> str:
    """An operator token made as an operator makes one: `dbap token create NAME` (last line printed)."""
    dbap = Path(sys.executable).with_name("dbap")
    done = subprocess.run([str(dbap), "token", "create", name, "--db", db_url], capture_output=True, text=True,
                          check=True, timeout=60)
    return done.stdout.strip().splitlines()[-1]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextmanager
def running_server(data_dir: Path, *extra: str, operator: str | None = "browser-operator",
                   viser: bool = False) -> Iterator[tuple[str, str]]:
    """`dbap serve` as a subprocess on a free loopback port, its database and run data under
    `data_dir`; yields the base URL and an operator token once the API answers, and stops the
    server (SIGTERM) after. With `operator`, the token is made by `dbap token create`; without, the
    server starts with no token and the one it makes for the local operator comes from the sign-in
    URL it prints. With `viser`, its 3D view runs too (on another free port)."""
    data_dir.mkdir(parents=True, exist_ok=True)
    db_url = f"sqlite:///{data_dir / 'db.sqlite'}"
    token = create_token(db_url, operator) if operator else None
    port = free_port()
    dbap = Path(sys.executable).with_name("dbap")
    log_path = data_dir / "server.log"
    env = {**os.environ, "DBAP_DATA_DIR": str(data_dir)}
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([str(dbap), "serve", "--port", str(port), "--db", db_url,
                                 *(("--viser-port", str(free_port())) if viser else ("--no-viser",)), *extra], env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVER_START_S
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"dbap serve exited with {proc.returncode}:\n{log_path.read_text()}")
            try:
                if httpx.get(f"{url}/api/info", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"dbap serve did not answer within {SERVER_START_S} s:\n{log_path.read_text()}")
            time.sleep(0.25)
        if token is None:
            signin = re.search(rf"http://127.0.0.1:{port}/#token=([A-Za-z0-9_-]+)", log_path.read_text())
            assert signin, f"no sign-in URL printed:\n{log_path.read_text()}"
            token = signin.group(1)
        yield url, token
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextmanager
def chromium() -> Iterator[Browser]:
    """Debian's headless Chromium under Playwright."""
    assert CHROMIUM.exists(), f"{CHROMIUM} is missing: apt-get install -y chromium (never `playwright install`)"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


PLOTTED_JS = """(figure) => { const u = figure.querySelector('.plot-host').uplot;
  return { series: u.series.slice(1).map((s, i) => ({ label: s.label, dash: s.dash ?? null, markers: Boolean(s.points?.show),
             points: u.data[i + 1].filter((y) => y !== null && y !== undefined).length })),
           x: [u.scales.x.min, u.scales.x.max], episodes: u.data[0].length }; }"""


def plotted(figure: Locator) -> dict:
    """What a uPlot chart (web/js/plots.js) draws on its canvas, read from the chart itself: each
    series' label, dash, whether its points are marked and how many it has, and the x range shown."""
    return figure.evaluate(PLOTTED_JS)


def distinct_colours(png: Path) -> int:
    """How many distinct RGB colours a screenshot holds: a blank or unstyled page has a handful."""
    with Image.open(png) as image:
        return len(image.convert("RGB").getcolors(maxcolors=1 << 24))


def stat(page: Page, name: str) -> int:
    return int(page.get_by_test_id(f"stat-{name}").inner_text())



@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    """One `dbap serve` for the module, started with no operator token: the token comes from the
    sign-in URL it prints. Its datasets folder holds one file, for the form's suggestions."""
    data_dir = tmp_path_factory.mktemp("browser") / "server"
    (data_dir / "datasets").mkdir(parents=True)  # the server's datasets folder (DBAP_DATA_DIR/datasets)
    (data_dir / "datasets" / "play.npz").write_bytes(b"PK\x03\x04")
    with running_server(data_dir, operator=None) as running:
        yield running


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with chromium() as b:
        yield b


# Whether a select shows its chosen option's whole text: the text's width in the select's font, plus
# room for the arrow, within the select's box.
SELECTED_TEXT_FITS = """(el) => { const pen = document.createElement("canvas").getContext("2d");
  pen.font = getComputedStyle(el).font; return pen.measureText(el.selectedOptions[0].text).width + 36 <= el.clientWidth; }"""
CHIME_COUNTER = """window.chimes = 0;
const start = OscillatorNode.prototype.start;
OscillatorNode.prototype.start = function (...args) { window.chimes += 1; return start.apply(this, args); };"""


def signed_in_page(browser: Browser, url: str, token: str) -> Page:
    """A new tab opened on the sign-in URL, as the operator opens the one `dbap serve` printed (its
    WebAudio tones counted in `window.chimes`)."""
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    context.add_init_script(CHIME_COUNTER)
    page = context.new_page()
    page.goto(f"{url}/#token={token}")
    return page


@pytest.mark.timeout(420)
def test_operator_starts_a_run_and_acknowledges_its_reset(server: tuple[str, str], browser: Browser,
                                                          tmp_path: Path) -> None:
    url, token = server
    operator = httpx.get(f"{url}/api/me", headers={"Authorization": f"Bearer {token}"}).json()["name"]
    page = signed_in_page(browser, url, token)
    page_errors: list[str] = []
    page.on("pageerror", lambda error: page_errors.append(str(error)))
    changes: list[dict[str, str]] = []  # headers of every state-changing API request the page sends
    page.on("request", lambda r: r.method != "GET" and "/api/" in r.url and changes.append(r.headers))

    # The sign-in URL's token is kept for the browser and leaves the address bar; the header names the operator.
    expect(page.get_by_test_id("runs-empty")).to_be_visible()
    expect(page.get_by_test_id("token-button")).to_have_text(f"signed in as {operator}")
    assert "token" not in page.url
    # The sign-in holds in a new tab of the browser, and a change in one tab reaches the other.
    second_tab = page.context.new_page()
    second_tab.goto(f"{url}/#/runs")
    expect(second_tab.get_by_test_id("token-button")).to_have_text(f"signed in as {operator}")
    page.get_by_test_id("token-button").click()
    page.get_by_test_id("token-input").fill("mistyped")
    page.get_by_test_id("token-save").click()
    expect(page.get_by_test_id("token-button")).to_have_text("token not valid")
    expect(second_tab.get_by_test_id("token-button")).to_have_text("token not valid")
    page.get_by_test_id("token-button").click()
    page.get_by_test_id("token-input").fill(token)
    page.get_by_test_id("token-save").click()
    expect(page.get_by_test_id("token-button")).to_have_text(f"signed in as {operator}")
    expect(second_tab.get_by_test_id("token-button")).to_have_text(f"signed in as {operator}")
    second_tab.close()

    # The form says what a preset costs, counts resets as the loop asks for them, and shows the
    # server's 422 next to the field, starting nothing.
    page.goto(f"{url}/#/new")
    options = page.get_by_test_id("dataset-options").locator("option")
    expect(options).to_have_count(1)  # the dataset field suggests the server's datasets
    assert options.get_attribute("value") == "play.npz"
    expect(page.get_by_test_id("preset-cost")).to_contain_text("9-10 minutes on 2 idle cores")  # quick, the default
    page.get_by_test_id("input-episodes").fill("15")
    page.get_by_test_id("input-reset_every").fill("5")
    expect(page.get_by_test_id("resets-estimate")).to_contain_text("2 human resets for you to do over 15 episodes")
    page.get_by_test_id("input-episodes").fill("")
    expect(page.get_by_test_id("resets-estimate")).to_have_text("")
    # Resets on demand come with the arm driven home after a failure, until the operator picks otherwise.
    page.get_by_test_id("input-reset_policy").select_option("on_demand")
    expect(page.get_by_test_id("input-reset_every")).to_be_disabled()  # on demand has no schedule
    assert page.get_by_test_id("input-reset_policy").evaluate(SELECTED_TEXT_FITS)  # not cut to "only when pra"
    expect(page.get_by_test_id("input-arm_home")).to_have_value("after_failure")
    expect(page.get_by_test_id("arm-home-paired")).to_be_visible()
    expect(page.get_by_test_id("resets-estimate")).to_contain_text("only when practice is stuck")
    page.get_by_test_id("input-reset_policy").select_option("every")
    expect(page.get_by_test_id("input-reset_every")).to_be_enabled()
    expect(page.get_by_test_id("input-arm_home")).to_have_value("never")
    expect(page.get_by_test_id("arm-home-paired")).to_be_hidden()
    page.get_by_test_id("element-cabinet").uncheck()
    page.get_by_test_id("input-episodes").fill("3")
    page.get_by_test_id("input-reset_every").fill("0")
    page.get_by_test_id("start-run").click()
    expect(page.get_by_test_id("error-reset_every")).to_contain_text("greater than or equal to 1")
    assert httpx.get(f"{url}/api/runs").json()["total"] == 0

    # One element, a reset after every 2 episodes, 3 episodes: exactly one human reset.
    page.get_by_test_id("input-reset_every").fill("2")
    expect(page.get_by_test_id("error-reset_every")).to_be_hidden()  # the fixed value drops the old error
    expect(page.get_by_test_id("resets-estimate")).to_contain_text("1 human reset for you to do over 3 episodes")
    page.get_by_test_id("input-preset").select_option("smoke")
    expect(page.get_by_test_id("preset-cost")).to_contain_text("does not learn")
    page.get_by_test_id("input-graph_weights").select_option("learned")  # the graph then shows p̂ per edge
    page.get_by_test_id("input-arm_home").select_option("after_failure")
    page.get_by_test_id("input-learner").select_option("iql")
    page.get_by_test_id("reset-sound").check()  # the header's box: a chime when a reset falls due
    page.get_by_test_id("start-run").click()
    expect(page).to_have_url(re.compile(r"#/runs/\d+$"))
    run_id = int(page.url.rsplit("/", 1)[1])
    # A run that asks for resets started: the page offers notifications, once.
    expect(page.get_by_test_id("notify-offer")).to_contain_text(f"Run #{run_id} will ask for human resets")
    page.get_by_test_id("notify-dismiss").click()
    expect(page.get_by_test_id("notify-offer")).to_have_count(0)
    assert page.evaluate("localStorage.getItem('dbap.notifyOffered')") == "1"  # not offered again
    config = httpx.get(f"{url}/api/runs/{run_id}").json()["config"]
    assert (config["arm_home"], config["learner"]) == ("after_failure", "iql")
    expect(page.get_by_test_id("smoke-note")).to_contain_text("does not learn")

    banner = page.get_by_test_id("reset-banner")
    expect(banner).to_be_visible(timeout=RUN_TIMEOUT_MS)
    expect(banner.get_by_test_id("reset-episode")).to_have_text("After episode 2")
    expect(banner.get_by_test_id("reset-reason")).to_have_text("scheduled: every 2 episodes")
    expect(page.get_by_test_id("run-status")).to_have_text("waiting for reset")
    assert page.title().startswith("(1) Reset needed")
    icon = page.locator("link[rel~='icon']")
    expect(icon).to_have_attribute("href", re.compile(r"^data:image/svg\+xml,.*dc2626"))  # the tab's icon: a red badge
    assert page.evaluate("window.chimes") >= 2  # the two tones played (WebAudio oscillators started)
    # the banner comes with the reset_due event; the run's figures follow with its refetch
    expect(page.get_by_test_id("stat-episodes")).to_have_text("2")
    assert stat(page, "resets") == 0
    expect(page.get_by_test_id("reset-row")).to_have_count(1)
    expect(page.get_by_test_id("reset-by")).to_have_text("pending")
    # Times tick between events: the run's elapsed time counts on while the run waits.
    elapsed = page.get_by_test_id("run-elapsed")
    before = elapsed.inner_text()
    expect(elapsed).not_to_have_text(before, timeout=10_000)
    waited = page.get_by_test_id("reset-waited")  # and so does the pending reset's wait
    expect(waited).not_to_have_text(waited.inner_text(), timeout=10_000)

    # A second tab that has not heard of the acknowledgement yet: its click loses, and it says to whom.
    other = signed_in_page(browser, url, token)
    other.goto(f"{url}/#/runs/{run_id}")
    other_banner = other.get_by_test_id("reset-banner")
    expect(other_banner).to_be_visible()
    stale = httpx.get(f"{url}/api/resets", params={"status": "pending"}).text
    # Until its own click, the second tab's refetches of the pending resets get the stale answer (the
    # run's later events would otherwise make it refetch and drop the banner); after it, the real one.
    clicked: list[str] = []
    other.on("request", lambda r: r.method == "POST" and r.url.endswith("/ack") and clicked.append(r.url))
    other.route(re.compile(r"/api/resets\?status=pending$"), lambda route: route.continue_() if clicked
                else route.fulfill(body=stale, content_type="application/json"))
    watcher = signed_in_page(browser, url, token)  # a third tab that hears everything
    watcher.goto(f"{url}/#/runs")
    expect(watcher.get_by_test_id("reset-banner")).to_be_visible()
    page.once("dialog", lambda dialog: dialog.accept())  # R acknowledges, once the operator confirms
    page.keyboard.press("r")
    expect(banner).to_have_count(0)
    expect(icon).not_to_have_attribute("href", re.compile("dc2626"))  # the plain icon again
    other_banner.get_by_test_id("reset-done").click()
    for tab in (other, watcher):  # the losing click and the vanished banner both say who did it, in local time
        notice = tab.get_by_test_id("reset-notice")
        expect(notice.get_by_test_id("notice-by")).to_have_text(operator)
        at = notice.get_by_test_id("notice-at")
        expect(at).to_have_text(re.compile(r"^\d{1,2}:\d\d"))
        local = tab.evaluate("(iso) => new Date(iso).toLocaleTimeString([], {hour: '2-digit', minute: '2-digit'})",
                             at.get_attribute("datetime"))
        expect(at).to_have_text(local)
    watcher.context.close()
    notice = other.get_by_test_id("reset-notice")
    expect(other_banner).to_have_count(0)
    other.get_by_test_id("dismiss-notice").click()
    expect(notice).to_have_count(0)
    other.context.close()

    expect(page.get_by_test_id("run-status")).to_have_text("finished", timeout=RUN_TIMEOUT_MS)
    expect(page.get_by_test_id("stat-episodes")).to_have_text("3")
    expect(page.get_by_test_id("stat-resets")).to_have_text("1")
    expect(page.get_by_test_id("episode-row")).to_have_count(3)
    expect(page.get_by_test_id("entropy-plot").locator("canvas")).to_have_count(1)
    assert [one["points"] for one in plotted(page.get_by_test_id("entropy-plot"))["series"]] == [3]  # one curve, 3 episodes
    expect(page.get_by_test_id("task-graph").get_by_test_id("graph-edge").first).to_be_attached()
    expect(page.get_by_test_id("task-graph").get_by_test_id("edge-p-hat").first).to_contain_text("p̂ 0.")
    expect(page.get_by_test_id("reset-by")).to_have_text(operator)  # the reset history, as the operator did it
    expect(page.get_by_test_id("reset-waited")).to_have_text(re.compile(r"^\d+ s$|min"))

    resets = httpx.get(f"{url}/api/runs/{run_id}/resets").json()["items"]
    assert [(r["status"], r["episode"], r["acknowledged_by"]) for r in resets] == [("acknowledged", 2, operator)]

    # The operator names the run and writes a note; the list shows the name.
    page.get_by_test_id("action-edit").click()
    page.get_by_test_id("input-run-name").fill("slider wiring check")
    page.get_by_test_id("input-run-notes").fill("first run on this machine")
    page.get_by_test_id("save-annotation").click()
    expect(page.get_by_test_id("run-title")).to_have_text("slider wiring check")
    expect(page.get_by_test_id("run-notes")).to_have_text("first run on this machine")
    shot = tmp_path / "run.png"
    page.screenshot(path=str(shot), full_page=True)
    assert distinct_colours(shot) > 200, "the screenshot looks blank or unstyled"
    page.goto(f"{url}/#/runs")
    expect(page.get_by_test_id("run-name")).to_have_text("slider wiring check")

    # Delete goes back to the runs list (not to "There is no run").
    page.goto(f"{url}/#/runs/{run_id}")
    page.once("dialog", lambda dialog: dialog.accept())
    page.get_by_test_id("action-delete").click()
    expect(page.get_by_test_id("runs-empty")).to_be_visible()
    page.wait_for_timeout(1500)  # a refetch the deleted run's page had under way must not draw over the list
    expect(page.get_by_test_id("run-missing")).to_have_count(0)
    assert page.url.endswith("#/runs")
    assert page_errors == []
    assert len(changes) >= 5 and all(h.get("authorization") == f"Bearer {token}" for h in changes)


def test_api_docs_load_from_this_server_alone(server: tuple[str, str], browser: Browser) -> None:
    url, _ = server
    page = browser.new_page()
    requested: list[str] = []
    page.on("request", lambda r: requested.append(r.url))
    page.goto(f"{url}/docs")
    expect(page.locator(".swagger-ui .opblock-summary-path", has_text="/api/me").first).to_be_visible(timeout=30_000)
    foreign = [u for u in requested if not u.startswith(url) and not u.startswith("data:")]
    assert foreign == [], foreign
    page.close()
