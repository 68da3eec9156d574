"""Shared by the tests/test_api_*.py files: settings on a temp SQLite file, an operator token in it, a
small real run, polling until the server shows a state, a real uvicorn server on a free loopback port, and a
webhook receiver."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, TypeVar

import httpx
import uvicorn
from fastapi import FastAPI

from app.api.application import create_app
from app.api.server import Server
from app.config import Settings
from storage.db import make_engine, make_session_factory, upgrade
from storage.tokens import create_token

T = TypeVar("T")
DBAP = Path(sys.executable).with_name("dbap")

# A run small enough to finish in seconds on 2 cores: one element (2 goal states), the smoke preset.
TESTCLIENT_HOST = "testserver"
SMOKE_RUN: dict[str, Any] = {"elements": ["slider"], "preset": "smoke", "episodes": 4, "reset_every": 2, "seed": 0}


def settings_for(tmp_path: Path, cache_dir: Path, **overrides: Any) -> Settings:
    """A server whose database and run files live in `tmp_path`; demos are cached in `cache_dir`
    (shared by the session's tests, as `make run` shares var/cache). It answers to "testserver" too,
    the Host that FastAPI's TestClient sends."""
    overrides = {"allowed_hosts": TESTCLIENT_HOST, "max_concurrent_runs": 1, **overrides}  # on any machine
    return Settings(db_url=f"sqlite:///{tmp_path}/dbap.sqlite", data_dir=tmp_path / "var", cache_dir=cache_dir,
                    viser=False, **overrides)


def operator_headers(settings: Settings, name: str = "tester") -> dict[str, str]:
    """An operator token for `name` in the settings' database (as `dbap token create` makes it),
    as the header every state-changing request needs."""
    engine = make_engine(settings.db_url)
    upgrade(engine)
    with make_session_factory(engine).begin() as session:
        token = create_token(session, name)
    engine.dispose()
    return {"Authorization": f"Bearer {token}"}


def wait_for(probe: Callable[[], T | None], what: str, timeout_s: float = 60.0, every_s: float = 0.05) -> T:
    """Poll `probe` until it returns something truthy; fail naming `what` after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = probe()
        if value:
            return value
        time.sleep(every_s)
    raise AssertionError(f"timed out after {timeout_s:.0f}s waiting for {what}")


def answered_query(client: Any, run_id: int, start: int, goal: int, what: str) -> dict[str, Any]:
    """POST a long-horizon query (202), then poll its job until it is done or failed; the job."""
    job = client.post(f"/api/runs/{run_id}/long-horizon", json={"start": start, "goal": goal})
    assert job.status_code == 202, job.text
    url = f"/api/runs/{run_id}/long-horizon/{job.json()['id']}"
    return wait_for(lambda: (j := client.get(url).json())["status"] in ("done", "failed") and j, what, 120)


def stalled_get(base: str, path: str, source: str | None = None) -> socket.socket:
    """A GET whose client never reads the answer, through a 2 KB receive window (a stalled download);
    from the loopback address `source` (127.0.0.2, ...: every 127/8 address is this machine) if given."""
    host, port = base.removeprefix("http://").split(":")
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
    if source is not None:
        sock.bind((source, 0))
    sock.connect((host, int(port)))
    sock.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
    return sock


def status_of(sock: socket.socket, timeout_s: float = 60) -> int:
    """The status code a stalled GET was answered with (its first bytes, read only now)."""
    sock.settimeout(timeout_s)
    return int(sock.recv(64).split(b" ", 2)[1])


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextmanager
def live_app(settings: Settings) -> Iterator[tuple[str, FastAPI]]:
    """`create_app(settings)` on a real uvicorn server in a thread; yields its base URL and the app."""
    port = free_port()
    app = create_app(settings)
    server = Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", timeout_graceful_shutdown=2))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, "uvicorn to start", timeout_s=30)
    try:
        yield f"http://127.0.0.1:{port}", app
    finally:
        server.should_exit = True
        thread.join(timeout=90)


@contextmanager
def live_server(settings: Settings) -> Iterator[str]:
    """`create_app(settings)` on a real uvicorn server in a thread; yields its base URL."""
    with live_app(settings) as (url, _):
        yield url


def demo_cache_dir(tmp_path_factory: Any) -> Path:
    """One demo cache for the whole test session (the first run generates, the others load)."""
    path = tmp_path_factory.getbasetemp() / "demo-cache"
    path.mkdir(exist_ok=True)
    return path


@contextmanager
def local_ray(attempts: int = 3) -> Iterator[None]:
    """A local Ray with room for two workers, shut down after. Its start is retried: on the 2-core CI box
    under the suite's load one start timed out waiting for its GCS even at a 120 s wait (RuntimeError:
    "Timed out waiting for file .../gcs_server_port_...") while the next start in the same process works.
    What is under test is what runs on Ray, not how fast Ray starts."""
    import ray

    os.environ.setdefault("RAY_gcs_server_port_wait_time_s", "60")  # 30 s by default
    for attempt in range(1, attempts + 1):
        try:
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
            break
        except RuntimeError:
            ray.shutdown()  # what the failed start left running
            if attempt == attempts:
                raise
    try:
        yield
    finally:
        ray.shutdown()


class ServerProcess:
    """`dbap serve` as its own process (as an operator runs it) on a free loopback port, its SQLite file
    and run data under `data_dir`: what a kill -9 or a SIGTERM can really hit."""

    def __init__(self, data_dir: Path, cache_dir: Path, env: dict[str, str] | None = None) -> None:
        data_dir.mkdir(parents=True, exist_ok=True)
        self.data_dir, self.cache_dir, self.env = data_dir, cache_dir, env or {}
        self.db_url = f"sqlite:///{data_dir / 'db.sqlite'}"
        self.proc: subprocess.Popen | None = None
        self.url = ""
        self._log = data_dir / "server.log"

    def create_token(self, name: str, timeout_s: float = 60) -> dict[str, str]:
        """`dbap token create NAME --db …` (the token alone on the last line), as the header to send."""
        done = subprocess.run([str(DBAP), "token", "create", name, "--db", self.db_url], capture_output=True,
                              text=True, check=True, timeout=timeout_s)
        return {"Authorization": f"Bearer {done.stdout.strip().splitlines()[-1]}"}

    def start(self, timeout_s: float = 60) -> str:
        port = free_port()
        env = {**os.environ, "DBAP_DATA_DIR": str(self.data_dir / "var"), "DBAP_CACHE_DIR": str(self.cache_dir),
               **self.env}
        with open(self._log, "ab") as log:
            self.proc = subprocess.Popen([str(DBAP), "serve", "--port", str(port), "--db", self.db_url, "--no-viser"],
                                         env=env, stdout=log, stderr=subprocess.STDOUT)
        self.url = f"http://127.0.0.1:{port}"

        def answers() -> bool:
            assert self.proc.poll() is None, f"dbap serve exited with {self.proc.returncode}:\n{self.log()}"
            try:
                return httpx.get(f"{self.url}/api/info", timeout=2).status_code == 200
            except httpx.TransportError:
                return False

        wait_for(answers, "dbap serve to answer", timeout_s, every_s=0.2)
        return self.url

    def signal(self, signum: int, timeout_s: float = 60) -> int:
        """Send `signum` and wait for the process to end; its exit code."""
        assert self.proc is not None
        self.proc.send_signal(signum)
        return self.proc.wait(timeout=timeout_s)

    def log(self) -> str:
        return self._log.read_text(errors="replace")

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


class WebhookReceiver(ThreadingHTTPServer):
    """A local webhook receiver (as Slack's or ntfy's): keeps every JSON body POSTed to it, and
    answers the first with 500, as a receiver that hiccups does."""

    def __init__(self) -> None:
        self.bodies: list[dict] = []
        self.refused = 0
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server's name)
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                if not receiver.refused:
                    receiver.refused += 1
                    self.send_response(500)
                else:
                    receiver.bodies.append(body)
                    self.send_response(204)
                self.end_headers()

            def log_message(self, *_: object) -> None:
                pass

        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()
