"""Viser clients without a browser, for the tests and the benchmarks: a websocket that connects on a
path (as the web UI's links make viser's page connect), announces a camera (viser counts a client as
connected, and so gives it a view, only after its first camera message) and reads everything the
server sends, so the server does a browser's work; and what a hostile client does with one: read
the GUI the server sent (`messages_of`, `slider_uuid`) and send any value to a slider
(`set_gui_value`), in range or not."""
from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import msgspec
import viser
import zstandard
from viser._messages import GuiUpdateMessage, ViewerCameraMessage
from websockets.sync.client import ClientConnection, connect

CAMERA = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(2.6, -2.9, 2.5), fov=1.0, near=0.01, far=100.0,
                             image_height=600, image_width=800, look_at=(1.2, 0.6, 1.3), up_direction=(0.0, 0.0, 1.0))


def open_client(url: str, origin: str | None = None) -> ClientConnection:
    """A websocket to viser at `url` (ws://host:port/path) that viser counts as a client; with
    `origin`, as a page of that origin opens it (else as a client that is no browser)."""
    ws = connect(url, origin=origin, subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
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


def messages_of(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one frame the server sent (viser's wire format: the msgpack's size and its
    zstd-compressed size, 8 bytes each, the compressed msgpack, then binary buffers)."""
    size, compressed = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed], max_output_size=size)
    return msgspec.msgpack.decode(inner)["messages"]


def slider_uuid(ws: ClientConnection, label: str, timeout_s: float = 30.0) -> str:
    """The id of the slider labelled `label` among the GUI the server sends this client."""
    while True:
        for message in messages_of(ws.recv(timeout=timeout_s)):
            if message.get("type") == "GuiSliderMessage" and message.get("props", {}).get("label") == label:
                return message["uuid"]


def set_gui_value(ws: ClientConnection, uuid: str, value: Any) -> None:
    """What a tab sends when its GUI input `uuid` changes, with any `value` at all."""
    ws.send(msgspec.msgpack.encode(GuiUpdateMessage(uuid, {"value": value}).as_serializable_dict()))
