"""A real `dbap serve` for the bench scripts: its own process on a free loopback port, a temp SQLite
file, and an operator token made with `dbap token create`, so benches measure what an
operator's server does, auth included; and a real `dbap robot serve`, as a robot's computer runs it."""
from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
DBAP = [sys.executable, "-c", "from app.commands.cli import main; main()"]
ROBOT_TOKEN = "bench-robot-token"
ROBOT_READY = re.compile(r"serving \S+ on 127\.0\.0\.1:(\d+)")


@dataclass(frozen=True)
class Served:
    url: str
    headers: dict[str, str]  # the operator's Authorization header
    db_url: str
    data_dir: Path  # DBAP_DATA_DIR: run folders, exports, datasets
    viser_port: int | None  # the 3D view's port, when it was started


def add_run_flags(parser: argparse.ArgumentParser) -> None:
    """The flags every server bench shares: what the measured run trains, and the demo cache."""
    parser.add_argument("--preset", default="quick", choices=["smoke", "quick", "paper"])
    parser.add_argument("--elements", default="slider,cabinet")
    parser.add_argument("--cache-dir", type=Path, default=ROOT / "var" / "cache", help="demo cache (shared with make run)")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_until(probe, what: str, timeout_s: float, every_s: float = 0.2):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            value = probe()
        except httpx.TransportError:
            value = None
        if value:
            return value
        time.sleep(every_s)
    raise SystemExit(f"timed out after {timeout_s:.0f}s waiting for {what}")


@contextmanager
def served(cache_dir: Path, *, start_timeout_s: float = 60, env: dict[str, str] | None = None,
           viser: bool = False, log: Path | None = None) -> Iterator[Served]:
    """`dbap serve` (`--no-viser` unless `viser`; `env` adds DBAP_* settings) until the block ends
    (then SIGTERM: runs stop at an episode boundary); its output goes to `log` if given."""
    port, viser_port = free_port(), free_port() if viser else None
    with tempfile.TemporaryDirectory(prefix="dbap-bench-") as tmp:
        db_url = f"sqlite:///{tmp}/bench.sqlite"
        token = subprocess.run([*DBAP, "token", "create", "bench", "--db", db_url], cwd=ROOT, check=True,
                               capture_output=True, text=True).stdout.strip().splitlines()[-1]
        env = {**os.environ, "DBAP_DATA_DIR": f"{tmp}/var", "DBAP_CACHE_DIR": str(cache_dir), **(env or {})}
        view = ["--viser-port", str(viser_port)] if viser_port else ["--no-viser"]
        out = log.open("wb") if log is not None else subprocess.DEVNULL
        server = subprocess.Popen([*DBAP, "serve", "--port", str(port), "--db", db_url, *view],
                                  cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
        url = f"http://127.0.0.1:{port}"
        try:
            wait_until(lambda: httpx.get(f"{url}/api/info", timeout=5).status_code == 200, "the server to start",
                       start_timeout_s)
            yield Served(url, {"Authorization": f"Bearer {token}"}, db_url, Path(tmp) / "var", viser_port)
        finally:
            server.terminate()
            server.wait(timeout=120)
            if log is not None:
                out.close()


@contextmanager
def served_robot(*flags: str, start_timeout_s: float = 60) -> Iterator[str]:
    """`dbap robot serve --port 0 FLAGS` (the token ROBOT_TOKEN) until the block ends; yields its
    address, HOST:PORT."""
    with tempfile.NamedTemporaryFile(suffix=".log") as log:
        proc = subprocess.Popen([*DBAP, "robot", "serve", "--port", "0", *flags], cwd=ROOT,
                                env={**os.environ, "DBAP_ROBOT_TOKEN": ROBOT_TOKEN}, stdout=log, stderr=log)
        try:
            deadline = time.monotonic() + start_timeout_s
            while not (ready := ROBOT_READY.search(Path(log.name).read_text())):
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"dbap robot serve did not start:\n{Path(log.name).read_text()}")
                time.sleep(0.1)
            yield f"127.0.0.1:{ready.group(1)}"
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=30)
