"""Screenshots of the viser page in headless Chromium, offline: used by the test that checks the
page renders (tests/test_viz.py) and by the README screenshot script (bench/screenshot_viser.py).

Headless Chromium has no GPU here, so WebGL runs on SwiftShader through ANGLE
(`--use-gl=angle --use-angle=swiftshader --enable-unsafe-swiftshader`; without them viser's
canvas stays empty). Every request to a host other than the viser server is aborted and recorded,
which is how we check the page needs no internet: viser ships its client (and its environment map)
inside the Python package.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
)


@dataclass
class Snapshot:
    png: bytes
    requested: list[str] = field(default_factory=list)  # every URL the page asked for
    blocked: list[str] = field(default_factory=list)  # those aimed at another host (aborted)
    console: list[str] = field(default_factory=list)


def capture(url: str, path: Path | None = None, *, settle_s: float = 6.0,
            ready: Callable[[bytes], bool] | None = None, timeout_s: float = 60.0,
            viewport: tuple[int, int] = (1280, 800)) -> Snapshot:
    """Open `url`, wait for viser's canvas and `settle_s` more seconds (the scene streams in over
    the websocket and SwiftShader draws slowly), hide the software-rendering notice, screenshot.
    With `ready`, screenshots are retaken each second until `ready(png)` holds or `timeout_s`
    passes (a loaded CI machine renders slowly); the last one is returned either way."""
    from playwright.sync_api import sync_playwright  # test extra: only the checks need a browser

    own = urlsplit(url).netloc
    shot = Snapshot(b"")

    def route(r) -> None:  # noqa: ANN001 (playwright Route)
        shot.requested.append(r.request.url)
        netloc = urlsplit(r.request.url).netloc
        if netloc and netloc != own:
            shot.blocked.append(r.request.url)
            r.abort()
        else:
            r.continue_()

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS))
        try:
            page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
            page.route("**/*", route)
            page.on("console", lambda m: shot.console.append(m.text))
            page.goto(url)
            page.wait_for_selector("canvas", timeout=30_000)
            time.sleep(settle_s)
            page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
            deadline = time.monotonic() + timeout_s
            shot.png = page.screenshot(timeout=60_000)  # SwiftShader on a busy CPU can take a while per frame
            while ready is not None and not ready(shot.png) and time.monotonic() < deadline:
                time.sleep(1.0)
                shot.png = page.screenshot(timeout=60_000)
            if path is not None:
                Path(path).write_bytes(shot.png)
        finally:
            browser.close()
    return shot
