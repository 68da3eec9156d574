"""docker-compose.yml's two services agree (no Docker engine here, so the file is read, not run): the
supervisor declares the `robot` service's kitchen at the host and port that service serves on, with
the token both take from DBAP_ROBOT_TOKEN, and the robot's command uses only flags `dbap robot serve`
has."""
from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import yaml

from app.config import Settings
from tests.api_support import DBAP

COMPOSE = Path(__file__).resolve().parents[1] / "docker-compose.yml"


def _with_token(value: str, token: str) -> str:
    return re.sub(r"\$\{DBAP_ROBOT_TOKEN:\?[^}]*\}", token, value)


def test_the_supervisor_declares_the_robot_service_it_is_composed_with():
    services = yaml.safe_load(COMPOSE.read_text())["services"]
    robots = json.loads(_with_token(services["dbap"]["environment"]["DBAP_ROBOTS"], "t0k3n"))
    target = Settings(robots=robots).robots["kitchen"].target("kitchen")
    command = services["robot"]["command"]
    port = command[command.index("--port") + 1]
    assert (target.address, target.token) == (f"robot:{port}", "t0k3n")
    assert command[command.index("--host") + 1] == "0.0.0.0" and port in services["robot"]["expose"]
    assert _with_token(services["robot"]["environment"]["DBAP_ROBOT_TOKEN"], "t0k3n") == "t0k3n"
    usage = subprocess.run([str(DBAP), "robot", "serve", "--help"], capture_output=True, text=True, check=True,
                           env={"COLUMNS": "200", "PATH": "/usr/bin:/bin"}).stdout
    assert all(flag in usage for flag in command if flag.startswith("--")), usage
