"""The 3D view's port answers only trusted hosts and its own page's origin (scheme, host and port),
as the API answers only its hosts, and no page may frame it: a real viser server (PracticeViewer)
started as `dbap serve` starts it, probed over HTTP and websockets; and a tab that sends its
"Update rate" slider 0, -1, 1e9 or NaN leaves the view drawing for every tab."""
from __future__ import annotations

import http.client
from types import SimpleNamespace

import pytest
import viser
import websockets.asyncio.server as ws_server
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app.config import Settings
from app.viz import PracticeViewer
from app.viz import trusted as trusted_module
from app.viz.headless import open_client, set_gui_value, slider_uuid, viser_client
from app.viz.trusted import guard_viser, host_name, origin_of, refusal
from core.graph import TaskGraph
from sim.env import make_env
from tests.api_support import free_port, wait_for


PROTOCOL = [f"viser-v{viser.__version__}"]


@pytest.fixture
def viewer(monkeypatch):
    monkeypatch.setattr(ws_server, "serve", ws_server.serve)  # undone after the test, as the guard's hosts are
    monkeypatch.setattr(trusted_module, "_trusted", ())
    monkeypatch.setattr(trusted_module, "_origins", ())
    settings = Settings(allowed_hosts="lab.example", viser_url="https://view.lab.example/")
    guard_viser(settings.viser_hosts, settings.viser_origins)
    view = PracticeViewer(port=free_port(), host="127.0.0.1")
    view.start()
    yield view
    view.stop()


def _get(port: int, host: str) -> http.client.HTTPResponse:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    conn.request("GET", "/", headers={"Host": host})
    response = conn.getresponse()
    response.read()
    conn.close()
    return response


def _refused_origin(url: str, origin: str | None, **headers: str) -> int | None:
    """The status a websocket handshake from `origin` is refused with, or None if it is accepted."""
    try:
        connect(url, origin=origin, subprotocols=PROTOCOL, open_timeout=30, additional_headers=headers or None).close()
    except InvalidStatus as refused:
        return refused.response.status_code
    return None


def test_viser_refuses_other_hosts_and_origins(viewer):
    port = viewer.port
    assert _get(port, f"127.0.0.1:{port}").status == 200 and _get(port, "lab.example").status == 200
    assert _get(port, "evil.example").status == 400 and _get(port, f"evil.example:{port}").status == 400
    url = f"ws://127.0.0.1:{port}"
    other_port = port + 1 if port < 65535 else port - 1
    for origin in ("http://evil.example", "null", "http://127.0.0.1.evil.example:8080",
                   f"http://127.0.0.1:{other_port}", f"http://localhost:{other_port}",  # a page on another port
                   f"https://127.0.0.1:{port}", f"ftp://127.0.0.1:{port}",  # another scheme, the same port
                   "http://lab.example", f"http://127.0.0.1:{port}x", "https://view.lab.example:8443"):
        assert _refused_origin(url, origin) == 403, origin
    assert _refused_origin(url, None, Host="evil.example") == 400
    # its own page (by any trusted host), DBAP_VISER_URL's origin, no browser
    for origin in (f"http://127.0.0.1:{port}", f"http://LOCALHOST:{port}", f"http://lab.example:{port}",
                   "https://view.lab.example", "https://view.lab.example:443", None):
        with connect(url, origin=origin, subprotocols=PROTOCOL, open_timeout=30) as ws:
            assert ws.recv(timeout=30)  # the scene's first message


def test_no_page_may_frame_the_view(viewer):
    """Its page, and the answers it refuses, say no frame may show them (clickjacking)."""
    for host in (f"127.0.0.1:{viewer.port}", "evil.example"):
        response = _get(viewer.port, host)
        assert response.getheader("X-Frame-Options") == "DENY", host
        assert response.getheader("Content-Security-Policy") == "frame-ancestors 'none'", host


def test_host_headers_are_read_as_the_api_reads_them():
    assert [host_name(h) for h in ("127.0.0.1:8080", "[::1]:8080", "LocalHost", "::1")] == \
        ["127.0.0.1", "::1", "localhost", "::1"]
    assert refusal({"Host": "a.lab.example"}, ["*.lab.example"], 8080) is None
    assert refusal({"Host": "lab.example.evil"}, ["*.lab.example"], 8080)[0] == 400
    assert refusal({"Host": "a.lab.example", "Origin": "http://b.lab.example:8080"}, ["*.lab.example"], 8080) is None
    assert refusal({"Host": "a.lab.example", "Origin": "http://b.lab.example:8081"}, ["*.lab.example"], 8080)[0] == 403
    assert origin_of("http://[::1]:99999") is None and origin_of("HTTPS://Lab.Example") == ("https", "lab.example", 443)
    assert Settings(viser_url="http://viewer.example:9000/").viser_hosts[-1] == "viewer.example"
    assert Settings(viser_url="https://u@viewer.example/viser/").viser_origins == ["https://u@viewer.example"]


def test_a_tab_that_sends_any_update_rate_stops_no_view(viewer):
    """0 once raised ZeroDivisionError in the view's thread (no tab drew again until a restart); 1e9
    and -1 made it spin. Now each is clamped (NaN ignored), and the other tab keeps drawing."""
    loop = SimpleNamespace(env=make_env(["slider"]), graph=TaskGraph.from_goal_sequence([0, 1, 0], 2))
    loop.task_space = loop.env.task_space
    viewer.watch("r1", loop)
    with viser_client(viewer.port), open_client(f"ws://127.0.0.1:{viewer.port}/") as hostile:
        uuid = slider_uuid(hostile, "Update rate (Hz)")
        wait_for(lambda: len(viewer.views) == 2, "both tabs to connect", 30)
        bystander, attacker = viewer.views
        for value, taken in ((0, 1.0), (-1, 1.0), (1e9, 60.0), (float("nan"), 60.0), (7, 7.0), (float("inf"), 7.0)):
            sent_after = attacker._rate.update_timestamp  # the server stamps each value it receives
            set_gui_value(hostile, uuid, value)
            # received, and the view's callback (on viser's thread pool) has taken or refused it
            wait_for(lambda: attacker._rate.update_timestamp > sent_after and attacker._rate.value == taken
                     and attacker.rate_hz == taken, f"the rate {value} to be taken as {taken}", 30)
            assert 1.0 / attacker.period_s == taken
            frames, drawn = viewer.frames, bystander.next_at
            wait_for(lambda: viewer.frames > frames + 3 and bystander.next_at > drawn, "the view to draw on", 30)
        assert viewer._thread.is_alive()
