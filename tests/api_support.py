"""Shared by the tests/test_api_*.py files: settings on a temp SQLite file, a small real run, polling
until the server shows a state, and a real uvicorn server on a free loopback port."""
from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import uvicorn

from app.config import Settings
from app.main import create_app

T = TypeVar("T")

# A run small enough to finish in seconds on 2 cores: one element (2 goal states), the smoke preset.
SMOKE_RUN: dict[str, Any] = {"elements": ["slider"], "preset": "smoke", "episodes": 4, "reset_every": 2, "seed": 0}


def settings_for(tmp_path: Path, cache_dir: Path, **overrides: Any) -> Settings:
    """A server whose database and run files live in `tmp_path`; demos are cached in `cache_dir`
    (shared by the session's tests, as `make run` shares var/cache)."""
    return Settings(db_url=f"sqlite:///{tmp_path}/dbap.sqlite", data_dir=tmp_path / "var", cache_dir=cache_dir,
                    viser=False, **overrides)


def wait_for(probe: Callable[[], T | None], what: str, timeout_s: float = 60.0, every_s: float = 0.05) -> T:
    """Poll `probe` until it returns something truthy; fail naming `what` after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = probe()
        if value:
            return value
        time.sleep(every_s)
    raise AssertionError(f"timed out after {timeout_s:.0f}s waiting for {what}")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextmanager
def live_server(settings: Settings) -> Iterator[str]:
    """`create_app(settings)` on a real uvicorn server in a thread; yields its base URL."""
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning",
                                           timeout_graceful_shutdown=2))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, "uvicorn to start", timeout_s=30)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=90)


def demo_cache_dir(tmp_path_factory: Any) -> Path:
    """One demo cache for the whole test session (the first run generates, the others load)."""
    path = tmp_path_factory.getbasetemp() / "demo-cache"
    path.mkdir(exist_ok=True)
    return path
