"""Viser clients without a browser, for the tests and the benchmarks: a websocket that connects on a
path (as the web UI's links make viser's page connect), announces a camera (viser counts a client as
connected, and so gives it a view, only after its first camera message) and reads everything the
server sends, so the server does a browser's work."""
from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import msgspec
import viser
from viser._messages import ViewerCameraMessage
from websockets.sync.client import ClientConnection, connect

CAMERA = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(2.6, -2.9, 2.5), fov=1.0, near=0.01, far=100.0,
                             image_height=600, image_width=800, look_at=(1.2, 0.6, 1.3), up_direction=(0.0, 0.0, 1.0))


def open_client(url: str) -> ClientConnection:
    """A websocket to viser at `url` (ws://host:port/path) that viser counts as a client."""
    ws = connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
    ws.send(msgspec.msgpack.encode(CAMERA.as_serializable_dict()))
    return ws


def drain(ws: ClientConnection, stop: threading.Event | Any) -> None:
    """Read (and drop) everything the server sends until `stop` (a threading or multiprocessing
    Event) is set or the socket closes."""
    while not stop.is_set():
        try:
            ws.recv(timeout=0.2)
        except TimeoutError:
            continue
        except Exception:  # closed: the caller or the server ended it
            return


@contextmanager
def viser_client(port: int, path: str = "/") -> Iterator[None]:
    """A connected client of the viser server on `port` whose websocket opened on `path`."""
    stop = threading.Event()
    with open_client(f"ws://127.0.0.1:{port}{path}") as ws:

        reader = threading.Thread(target=drain, args=(ws, stop), daemon=True)
        reader.start()
        try:
            yield
        finally:
            stop.set()
            reader.join(timeout=2)
