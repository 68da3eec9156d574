"""What a hostile page can make the operator's browser do, in a real headless Chromium against a real
`dbap serve`: frame a signed-in run page under a decoy (refused: the dashboard says no page may frame
it), swap the browser's sign-in with a `#token=` link (asked first: "Sign in as B instead of A?"),
and do that from inside a frame (nothing happens even where the framing gets through), and land a
click on Stop (asked first). The attacker's page is on another port of the same host: same site,
so the browser shares the dashboard's storage with its frames (no partitioning saves it)."""
from __future__ import annotations

import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from playwright.sync_api import Browser, BrowserContext, Page, Route, expect

from storage import runs as run_store
from storage.db import make_engine, make_session_factory
from tests.test_browser import chromium, create_token, running_server

pytestmark = pytest.mark.timeout(300)
TOKEN_KEY = "dbap.operatorToken"
FRAMING_HEADERS = ("x-frame-options", "content-security-policy")


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[dict]:
    """The server's URL, alice's and bob's tokens, and a queued run (a row as the runner writes
    one: it stops at once, no worker needed)."""
    data_dir = tmp_path_factory.mktemp("hostile-browser")
    with running_server(data_dir, operator="alice") as (url, alice):
        db_url = f"sqlite:///{data_dir / 'db.sqlite'}"
        bob = create_token(db_url, "bob")
        engine = make_engine(db_url)
        with make_session_factory(engine).begin() as s:
            run_id = run_store.create_run(s, {"elements": ["slider"], "preset": "smoke", "episodes": 2}).id
        engine.dispose()
        yield {"url": url, "alice": alice, "bob": bob, "run_id": run_id}


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with chromium() as b:
        yield b


def _signed_in(browser: Browser, token: str) -> BrowserContext:
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    context.add_init_script(f"if (!localStorage.getItem({TOKEN_KEY!r})) localStorage.setItem({TOKEN_KEY!r}, {token!r})")
    return context


class AttackerSite(ThreadingHTTPServer):
    """The attacker's web server on another port of this host (a real one: Chromium's local network
    access checks treat a page it cannot place as public, and refuse its loopback frames), serving
    the pages made with `page`; `frame` makes a decoy button over an iframe, at opacity 0, of the
    dashboard. bench/probe_hostile.py attacks from it too."""

    def __init__(self) -> None:
        self.pages: dict[str, bytes] = {}
        site = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                body = site.pages.get(self.path, b"")
                self.send_response(200 if body else 404)
                self.send_header("Content-Type", "text/html")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *_: object) -> None:
                pass

        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()

    def page(self, html: str) -> str:
        """The URL of a new page of this site holding `html`."""
        path = f"/page-{len(self.pages)}.html"
        self.pages[path] = html.encode()
        return f"http://127.0.0.1:{self.server_address[1]}{path}"

    def frame(self, framed: str) -> str:
        """The URL of a page of this site that frames `framed` under a decoy."""
        return self.page(f'<button id="decoy" style="position:absolute;top:60px;left:900px">Win a prize</button>'
                         f'<iframe id="victim" src="{framed}" style="opacity:0;position:absolute;top:0;left:0;'
                         f'width:1280px;height:900px"></iframe>')


@pytest.fixture(scope="module")
def attacker() -> Iterator[AttackerSite]:
    site = AttackerSite()
    yield site
    site.shutdown()


def _token(page: Page) -> str | None:
    return page.evaluate(f"localStorage.getItem({TOKEN_KEY!r})")


def test_a_page_of_another_port_cannot_frame_the_dashboard(server, browser, attacker):
    context = _signed_in(browser, server["alice"])
    page = context.new_page()
    page.goto(attacker.frame(f"{server['url']}/#/runs/{server['run_id']}"), wait_until="load")  # frames loaded too
    (child,) = page.main_frame.child_frames
    assert not child.url.startswith(server["url"]), child.url  # Chromium's error page instead
    frame = page.frame_locator("#victim")
    expect(frame.get_by_test_id("token-button")).to_have_count(0)  # not even the page's static header rendered
    expect(frame.get_by_test_id("action-stop")).to_have_count(0)
    page.goto(server["url"])
    expect(page.get_by_test_id("token-button")).to_have_text("signed in as alice")  # its own tab works
    context.close()


def test_a_sign_in_link_asks_before_it_replaces_a_sign_in(server, browser):
    context = _signed_in(browser, server["alice"])
    page = context.new_page()
    asked: list[str] = []
    page.once("dialog", lambda dialog: (asked.append(dialog.message), dialog.dismiss()))
    page.goto(f"{server['url']}/#token={server['bob']}")
    expect(page.get_by_test_id("token-button")).to_have_text("signed in as alice")
    page.wait_for_function("() => !location.hash.includes('token')")  # out of the address bar either way
    page.wait_for_timeout(500)
    assert asked == ["Sign in as bob instead of alice?"] and _token(page) == server["alice"]

    page.once("dialog", lambda dialog: (asked.append(dialog.message), dialog.accept()))
    page.goto(f"{server['url']}/#token={server['bob']}")
    expect(page.get_by_test_id("token-button")).to_have_text("signed in as bob")
    assert len(asked) == 2 and _token(page) == server["bob"]
    context.close()

    fresh = browser.new_context()  # no one signed in: the link the server printed signs in at once
    page = fresh.new_page()
    page.on("dialog", lambda dialog: pytest.fail(f"asked {dialog.message!r} with no sign-in to replace"))
    page.goto(f"{server['url']}/#token={server['alice']}")
    expect(page.get_by_test_id("token-button")).to_have_text("signed in as alice")
    fresh.close()


def _without_framing_headers(route: Route) -> None:
    """The dashboard's answer with the framing headers taken out: what a browser that ignores them
    (or a proxy that drops them) would let through, to test the page's own guard."""
    response = route.fetch()
    headers = {k: v for k, v in response.headers.items() if k.lower() not in FRAMING_HEADERS}
    route.fulfill(response=response, headers=headers)


def test_a_sign_in_link_inside_a_frame_does_nothing(server, browser, attacker):
    context = _signed_in(browser, server["alice"])
    context.route(f"{server['url']}/", _without_framing_headers)  # the page the frame loads (its hash stays here)
    page = context.new_page()
    page.on("dialog", lambda dialog: pytest.fail(f"a framed page asked {dialog.message!r}"))
    page.goto(attacker.frame(f"{server['url']}/#token={server['bob']}"))
    frame = page.frame_locator("#victim")
    expect(frame.get_by_test_id("token-button")).to_have_text("signed in as alice")  # framed, it ran
    page.wait_for_timeout(1000)
    top = context.new_page()
    top.goto(server["url"])
    expect(top.get_by_test_id("token-button")).to_have_text("signed in as alice")
    assert _token(top) == server["alice"]
    context.close()


def test_stop_asks_before_it_stops_a_run(server, browser):
    context = _signed_in(browser, server["alice"])
    page = context.new_page()
    page.goto(f"{server['url']}/#/runs/{server['run_id']}")
    status = page.locator(".page-head").get_by_test_id("run-status")
    expect(status).to_have_text("queued")
    asked: list[str] = []
    page.once("dialog", lambda dialog: (asked.append(dialog.message), dialog.dismiss()))
    page.get_by_test_id("action-stop").click()
    page.wait_for_timeout(1000)
    expect(status).to_have_text("queued")
    assert asked == [f"Stop run #{server['run_id']}? A stopped run cannot be resumed."]
    page.once("dialog", lambda dialog: dialog.accept())
    page.get_by_test_id("action-stop").click()
    expect(status).to_have_text("stopped", timeout=30_000)
    context.close()
