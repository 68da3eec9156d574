"""The 3D view's port answers only trusted hosts and origins, as the API does: a real viser server
(PracticeViewer) started as `dbap serve` starts it, probed over HTTP and websockets."""
from __future__ import annotations

import http.client

import pytest
import viser
import websockets.asyncio.server as ws_server
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app.config import Settings
from app.viz import PracticeViewer
from app.viz import trusted as trusted_module
from app.viz.trusted import guard_viser, host_name, refusal
from tests.api_support import free_port


@pytest.fixture
def viewer(monkeypatch):
    monkeypatch.setattr(ws_server, "serve", ws_server.serve)  # undone after the test, as the guard's hosts are
    monkeypatch.setattr(trusted_module, "_trusted", ())
    guard_viser(Settings(allowed_hosts="lab.example").viser_hosts)
    view = PracticeViewer(port=free_port(), host="127.0.0.1")
    view.start()
    yield view
    view.stop()


def _get(port: int, host: str) -> int:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    conn.request("GET", "/", headers={"Host": host})
    status = conn.getresponse().status
    conn.close()
    return status


def test_viser_refuses_other_hosts_and_origins(viewer):
    port = viewer.port
    assert _get(port, f"127.0.0.1:{port}") == 200 and _get(port, "lab.example") == 200
    assert _get(port, "evil.example") == 400 and _get(port, f"evil.example:{port}") == 400
    url = f"ws://127.0.0.1:{port}"
    for origin in ("http://evil.example", "null", "http://127.0.0.1.evil.example:8080"):
        with pytest.raises(InvalidStatus) as refused:
            connect(url, origin=origin, subprotocols=[f"viser-v{viser.__version__}"], open_timeout=30).close()
        assert refused.value.response.status_code == 403, origin
    with pytest.raises(InvalidStatus) as refused:
        connect(url, additional_headers={"Host": "evil.example"}, open_timeout=30).close()
    assert refused.value.response.status_code == 400
    for origin in (f"http://127.0.0.1:{port}", "http://lab.example", None):  # its own page, a named host, no browser
        with connect(url, origin=origin, subprotocols=[f"viser-v{viser.__version__}"], open_timeout=30) as ws:
            assert ws.recv(timeout=30)  # the scene's first message


def test_host_headers_are_read_as_the_api_reads_them():
    assert [host_name(h) for h in ("127.0.0.1:8080", "[::1]:8080", "LocalHost", "::1")] == \
        ["127.0.0.1", "::1", "localhost", "::1"]
    assert refusal({"Host": "a.lab.example"}, ["*.lab.example"]) is None
    assert refusal({"Host": "lab.example.evil"}, ["*.lab.example"])[0] == 400
    assert Settings(viser_url="http://viewer.example:9000/").viser_hosts[-1] == "viewer.example"
