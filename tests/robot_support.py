"""`dbap robot serve` as its own process, as a robot's computer runs it: what a kill -9 can really hit,
and what comes back on the same port as a new session."""
from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

from tests.api_support import DBAP, free_port

ROBOT_TOKEN = "robot-token-for-tests-0123456789abcdef"
START_S = 60  # MuJoCo's import and the kitchen's model on loaded cores


class RobotProcess:
    """The simulated kitchen behind the robot server on a free loopback port (the same port on every
    start, as a robot's address stays), its log in `log_dir`."""

    def __init__(self, log_dir: Path, *args: str) -> None:
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.args = args
        self.proc: subprocess.Popen | None = None
        self._log = log_dir / f"robot-{self.port}.log"

    def start(self) -> None:
        env = {**os.environ, "DBAP_ROBOT_TOKEN": ROBOT_TOKEN}
        before = len(self.log())
        with open(self._log, "ab") as log:
            self.proc = subprocess.Popen([str(DBAP), "robot", "serve", "--port", str(self.port), *self.args],
                                         env=env, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + START_S
        while "dbap robot: serving" not in self.log()[before:]:
            assert self.proc.poll() is None, f"dbap robot serve exited with {self.proc.returncode}:\n{self.log()}"
            assert time.monotonic() < deadline, f"dbap robot serve did not start in {START_S} s:\n{self.log()}"
            time.sleep(0.1)

    def kill(self) -> None:
        """kill -9: the robot's computer loses power, as far as the supervisor can tell."""
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait()

    def log(self) -> str:
        return self._log.read_text(errors="replace") if self._log.exists() else ""

    def declaration(self, name: str = "kitchen") -> str:
        """DBAP_ROBOTS for a server that practises on this robot under `name`."""
        return f'{{"{name}": {{"address": "{self.address}", "token": "{ROBOT_TOKEN}"}}}}'

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
