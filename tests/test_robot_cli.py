"""`dbap robot`: the real `dbap robot serve` process a lab runs on the robot's computer (ready line,
a client driving it, `dbap robot status`, SIGTERM), the token command, and bad flags named."""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from app.commands.cli import app
from app.robot.client import RobotClient
from app.robot.tokens import hash_token, read_token_hash
from tests.api_support import DBAP

READY = re.compile(r"dbap robot: serving (\S+) on 127\.0\.0\.1:(\d+) \(session ([0-9a-f]{32})\)")
TOKEN = "cli-robot-token"


def _wait_for_ready(proc: subprocess.Popen, log: Path, timeout_s: float = 60) -> re.Match:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready = READY.search(log.read_text())
        if ready:
            return ready
        assert proc.poll() is None, f"dbap robot serve exited with {proc.returncode}:\n{log.read_text()}"
        time.sleep(0.1)
    raise AssertionError(f"dbap robot serve was not ready in {timeout_s} s:\n{log.read_text()}")


def test_dbap_robot_serve_serves_the_kitchen_until_sigterm(tmp_path):
    env = {**os.environ, "DBAP_ROBOT_TOKEN": TOKEN}
    log = tmp_path / "robot.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen([str(DBAP), "robot", "serve", "--sim", "kitchen", "--elements", "slider,cabinet",
                                 "--port", "0"], env=env, stdout=out, stderr=out)
    try:
        robot_id, port, session = _wait_for_ready(proc, log).groups()
        client = RobotClient(f"127.0.0.1:{port}", TOKEN, client_name="cli-test")
        info = client.connect()
        assert robot_id == "kitchen-sim"
        assert (info.robot_id, info.session_id, info.spec.observation_dim) == (robot_id, session, 32)
        client.act(np.full(9, 2.0))
        status = subprocess.run([str(DBAP), "robot", "status", "--address", f"127.0.0.1:{port}", "--json"], env=env,
                                capture_output=True, text=True, timeout=60)
        assert status.returncode == 0, status.stderr
        said = json.loads(status.stdout)
        assert said["handshake"]["session_id"] == session
        assert (said["status"]["holder"], said["status"]["steps"], said["status"]["clipped"]) == ("cli-test", 1, 1)
        client.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
        assert "dbap robot: stopped" in log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_token_create_prints_the_token_once_and_keeps_its_hash(tmp_path):
    out = tmp_path / "robot-token.sha256"
    result = CliRunner().invoke(app, ["robot", "token", "create", "--out", str(out)])
    assert result.exit_code == 0, result.output
    token = result.stdout.strip().splitlines()[-1]
    assert read_token_hash(out) == hash_token(token) and token not in out.read_text()


@pytest.mark.parametrize(("args", "flag", "says"), [
    (["--elements", "slider,oven"], "--elements", "unknown element"),
    (["--sim", "mars-rover"], "--sim", "choose from kitchen, gym-kitchen"),
    (["--action-mode", "torque"], "--action-mode", "choose from joint, ee"),
    (["--robot", "nowhere"], "--robot", "MODULE:FACTORY"),
    (["--robot", "json:loads", "--sim", "kitchen"], "--robot", "not both"),
    (["--robot", "collections:OrderedDict"], "--robot", "lacks Robot's methods"),
])
def test_bad_serve_flags_are_named(args, flag, says, monkeypatch):
    monkeypatch.setenv("DBAP_ROBOT_TOKEN", TOKEN)
    result = CliRunner().invoke(app, ["robot", "serve", *args])
    assert result.exit_code == 2
    assert flag in result.output and says in " ".join(result.output.split())


def test_serve_without_a_token_names_the_token_hash_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DBAP_ROBOT_TOKEN", raising=False)
    result = CliRunner().invoke(app, ["robot", "serve"])
    assert result.exit_code == 2 and "--token-hash-file" in result.output and "token create" in result.output


def test_serve_on_a_port_in_use_names_the_port(monkeypatch):
    monkeypatch.setenv("DBAP_ROBOT_TOKEN", TOKEN)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        result = CliRunner().invoke(app, ["robot", "serve", "--elements", "slider", "--port",
                                          str(taken.getsockname()[1])])
    assert result.exit_code == 2 and "--port" in result.output and "cannot listen" in result.output


def test_the_token_and_help_commands_load_no_simulator_or_learner(tmp_path):
    probe = ("import sys; from typer.testing import CliRunner; from app.commands.cli import app; "
             f"assert CliRunner().invoke(app, ['robot', 'token', 'create', '--out', {str(tmp_path / 'h')!r}]).exit_code == 0; "
             "assert CliRunner().invoke(app, ['robot', 'serve', '--help']).exit_code == 0; "
             "print([m for m in ('torch', 'mujoco', 'grpc') if m in sys.modules])")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
