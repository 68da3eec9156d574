"""The operator's round trip in a real browser: a real `dbap serve` process on a free port
with its own SQLite file, headless Debian Chromium driven by Playwright. The operator starts a run
from the form, the reset banner appears when the run waits, "Reset done" lets the run go on past
the reset, and the page ends showing the finished run. No part is mocked.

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
from playwright.sync_api import Browser, Page, expect, sync_playwright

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
def running_server(data_dir: Path, *extra: str) -> Iterator[tuple[str, str]]:
    """`dbap serve` as a subprocess on a free loopback port, its database and run data under
    `data_dir`; yields the base URL and an operator token once the API answers, and stops the
    server (SIGTERM) after."""
    data_dir.mkdir(parents=True, exist_ok=True)
    db_url = f"sqlite:///{data_dir / 'db.sqlite'}"
    token = create_token(db_url, "browser-operator")
    port = free_port()
    dbap = Path(sys.executable).with_name("dbap")
    log_path = data_dir / "server.log"
    env = {**os.environ, "DBAP_DATA_DIR": str(data_dir)}
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([str(dbap), "serve", "--port", str(port), "--db", db_url,
                                 "--no-viser", *extra], env=env, stdout=log, stderr=subprocess.STDOUT)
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


def distinct_colours(png: Path) -> int:
    """How many distinct RGB colours a screenshot holds: a blank or unstyled page has a handful."""
    with Image.open(png) as image:
        return len(image.convert("RGB").getcolors(maxcolors=1 << 24))


def stat(page: Page, name: str) -> int:
    return int(page.get_by_test_id(f"stat-{name}").inner_text())


@pytest.mark.timeout(360)
def test_operator_starts_a_run_and_acknowledges_its_reset(tmp_path: Path) -> None:
    (tmp_path / "server" / "datasets").mkdir(parents=True)  # the server's datasets folder (DBAP_DATA_DIR/datasets)
    (tmp_path / "server" / "datasets" / "play.npz").write_bytes(b"PK\x03\x04")
    with running_server(tmp_path / "server") as (url, token), chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page_errors: list[str] = []
        page.on("pageerror", lambda error: page_errors.append(str(error)))
        changes: list[dict[str, str]] = []  # headers of every state-changing API request the page sends
        page.on("request", lambda r: r.method != "GET" and "/api/" in r.url and changes.append(r.headers))

        # The operator token is given once and kept for the tab.
        page.goto(f"{url}/#/runs")
        expect(page.get_by_test_id("runs-empty")).to_be_visible()
        page.get_by_test_id("token-button").click()
        page.get_by_test_id("token-input").fill(token)
        page.get_by_test_id("token-save").click()
        expect(page.get_by_test_id("token-button")).to_contain_text("✓")

        # The form shows the server's 422 next to the field, and starts nothing.
        page.goto(f"{url}/#/new")
        options = page.get_by_test_id("dataset-options").locator("option")
        expect(options).to_have_count(1)  # the dataset field suggests the server's datasets
        assert options.get_attribute("value") == "play.npz"
        page.get_by_test_id("element-cabinet").uncheck()
        page.get_by_test_id("input-reset_every").fill("0")
        page.get_by_test_id("start-run").click()
        expect(page.get_by_test_id("error-reset_every")).to_contain_text("greater than or equal to 1")
        assert httpx.get(f"{url}/api/runs").json()["total"] == 0

        # One element, a reset after every 2 episodes, 3 episodes: exactly one human reset.
        page.get_by_test_id("input-reset_every").fill("2")
        page.get_by_test_id("input-episodes").fill("3")
        page.get_by_test_id("input-preset").select_option("smoke")
        page.get_by_test_id("input-graph_weights").select_option("learned")  # the graph then shows p̂ per edge
        page.get_by_test_id("start-run").click()
        expect(page).to_have_url(re.compile(r"#/runs/\d+$"))
        run_id = int(page.url.rsplit("/", 1)[1])

        banner = page.get_by_test_id("reset-banner")
        expect(banner).to_be_visible(timeout=RUN_TIMEOUT_MS)
        expect(banner.get_by_test_id("reset-episode")).to_have_text("After episode 2")
        expect(page.get_by_test_id("run-status")).to_have_text("waiting for reset")
        assert page.title().startswith("(1) Reset needed")
        # the banner comes with the reset_due event; the run's figures follow with its refetch
        expect(page.get_by_test_id("stat-episodes")).to_have_text("2")
        assert stat(page, "resets") == 0

        banner.get_by_test_id("reset-done").click()
        expect(banner).to_have_count(0)
        expect(page.get_by_test_id("run-status")).to_have_text("finished", timeout=RUN_TIMEOUT_MS)
        expect(page.get_by_test_id("stat-episodes")).to_have_text("3")
        expect(page.get_by_test_id("stat-resets")).to_have_text("1")
        expect(page.get_by_test_id("episode-row")).to_have_count(3)
        expect(page.get_by_test_id("entropy-plot").locator("path.line")).to_have_count(1)
        expect(page.get_by_test_id("task-graph").get_by_test_id("graph-edge").first).to_be_attached()
        expect(page.get_by_test_id("task-graph").get_by_test_id("edge-p-hat").first).to_contain_text("p̂ 0.")

        resets = httpx.get(f"{url}/api/resets", params={"run_id": run_id}).json()["items"]
        assert [(r["status"], r["episode"]) for r in resets] == [("acknowledged", 2)]
        assert resets[0]["acknowledged_by"] == "browser-operator"  # the token's name

        shot = tmp_path / "run.png"
        page.screenshot(path=str(shot), full_page=True)
        assert distinct_colours(shot) > 200, "the screenshot looks blank or unstyled"
        assert page_errors == []
        assert len(changes) >= 3 and all(h.get("authorization") == f"Bearer {token}" for h in changes)
