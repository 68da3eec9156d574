"""The `dbap` commands that do not train stay light: `dbap --help`, `dbap token …` and every command's
`--help` load neither the training stack (torch, MuJoCo) nor the plotting and 3D-view libraries, so an
operator's token takes a second, not the half a minute a loaded machine needs to import torch.

Each check runs in a fresh interpreter and reads its `sys.modules`: what was imported is a fact, not a
timing."""
from __future__ import annotations

import json
import resource
import subprocess
import sys
import textwrap

from tests.api_support import DBAP

HEAVY = ("torch", "mujoco", "matplotlib", "viser")

PROBE = textwrap.dedent("""
    import json, sys
    from typer.testing import CliRunner
    from app.commands.cli import app

    for args in json.loads(sys.argv[1]):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 0, (args, result.output)
    print(json.dumps(sorted(m for m in json.loads(sys.argv[2]) if m in sys.modules)))
""")


def _heavy_modules_after(*commands: list[str]) -> list[str]:
    done = subprocess.run([sys.executable, "-c", PROBE, json.dumps(commands), json.dumps(HEAVY)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_importing_the_cli_loads_no_training_stack():
    assert _heavy_modules_after() == []


def test_help_and_token_commands_load_no_training_stack(tmp_path):
    db = f"sqlite:///{tmp_path}/db.sqlite"
    commands = [["--help"], ["token", "--help"], ["token", "create", "alice", "--db", db], ["token", "list", "--db", db],
                ["token", "revoke", "alice", "--db", db]]
    commands += [[name, "--help"] for name in ("serve", "practice", "evaluate", "demos", "reproduce")]
    assert _heavy_modules_after(*commands) == []


def test_token_create_takes_little_cpu(tmp_path):
    """The real `dbap` script, as an operator runs it: well under 3 s of CPU (about 1 s measured)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run([str(DBAP), "token", "create", "bob", "--db",
                           f"sqlite:///{tmp_path}/db.sqlite"], capture_output=True, text=True, timeout=300)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1]
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert cpu < 3.0, f"dbap token create used {cpu:.1f} s of CPU"


def test_json_output_is_the_json_alone_on_stdout(tmp_path):
    """`dbap demos --json`, as a pipe into `jq` reads it: stdout is one JSON document, the success
    table and the summary line go to stderr. (`dbap practice --json`: tests/test_datasets.py.)"""
    done = subprocess.run([str(DBAP), "demos", "--elements", "slider", "--episodes", "2", "--out",
                           str(tmp_path / "play.npz"), "--json"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["toggles"] == 2 and "toggles, success" in done.stderr
