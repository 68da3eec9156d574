"""`dbap robot serve|token create|status`: the robot's computer's side of the link (app/robot/).

`serve` runs on the robot's computer and serves the simulated kitchen, the stock gymnasium kitchen or
a lab's own robot (`--robot module:factory`); the supervisor connects to it with the robot's token.
The robot keeps only the token's hash; `token create` makes one. The robot stack (gRPC, MuJoCo) loads
inside the commands, so `dbap --help` stays light.
"""
from __future__ import annotations

import importlib
import json
import logging
import os
import signal
import threading
from dataclasses import asdict
from pathlib import Path
from typing import Annotated, Any

import typer

robot_app = typer.Typer(no_args_is_help=True, help="A robot on another computer: serve it, its token, its status.")
token_app = typer.Typer(no_args_is_help=True, help="The robot's token (the robot keeps only its hash).")
robot_app.add_typer(token_app, name="token")

SIMS = ("kitchen", "gym-kitchen")
DEFAULT_TOKEN_HASH_FILE = Path("var/robot-token.sha256")
TOKEN_ENV = "DBAP_ROBOT_TOKEN"


def _build_robot(sim: str | None, robot: str | None, elements: str, seed: int, action_mode: str, realtime: bool) -> Any:
    """The robot to serve, from --sim or --robot (BadParameter naming the flag that is wrong)."""
    if sim is not None and robot is not None:
        raise typer.BadParameter("give --sim or --robot, not both", param_hint="--robot")
    if robot is not None:
        return _load_factory(robot)
    sim = sim or "kitchen"
    if sim not in SIMS:
        raise typer.BadParameter(f"{sim!r}: choose from {', '.join(SIMS)}", param_hint="--sim")
    from sim.elements import parse_elements

    try:
        names = [e.name for e in parse_elements(elements)]
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--elements") from None
    if sim == "gym-kitchen":
        from app.robot.gym_kitchen import TASK_ELEMENTS, GymKitchenRobot

        task_of = {element: task for task, element in TASK_ELEMENTS.items()}
        return GymKitchenRobot(tuple(task_of[n] for n in names), seed=seed)
    from app.robot.kitchen_robot import KitchenRobot
    from sim.env import ACTION_MODES

    if action_mode not in ACTION_MODES:
        raise typer.BadParameter(f"{action_mode!r}: choose from {', '.join(ACTION_MODES)}", param_hint="--action-mode")
    return KitchenRobot(names, seed=seed, action_mode=action_mode, realtime=realtime)


def _load_factory(target: str) -> Any:
    """`module:factory` → factory(), checked to be an app.robot.interface.Robot."""
    from app.robot.interface import Robot

    module_name, _, factory_name = target.partition(":")
    if not module_name or not factory_name:
        raise typer.BadParameter(f"{target!r}: give MODULE:FACTORY (e.g. mylab.arm:make_robot)", param_hint="--robot")
    try:
        factory = getattr(importlib.import_module(module_name), factory_name)
    except (ImportError, AttributeError) as e:
        raise typer.BadParameter(f"cannot load {target}: {e}", param_hint="--robot") from None
    robot = factory()
    if not isinstance(robot, Robot):
        raise typer.BadParameter(f"{target} returned a {type(robot).__name__}, which lacks Robot's methods "
                                 "(spec, observe, act, hold, home, stop: app/robot/interface.py)", param_hint="--robot")
    return robot


def _token_hash(token_hash_file: Path | None) -> str:
    """--token-hash-file, else DBAP_ROBOT_TOKEN (hashed here, never written), else the default file."""
    from app.robot.tokens import hash_token, read_token_hash

    if token_hash_file is None and os.environ.get(TOKEN_ENV):
        return hash_token(os.environ[TOKEN_ENV])
    path = token_hash_file or DEFAULT_TOKEN_HASH_FILE
    try:
        return read_token_hash(path)
    except FileNotFoundError:
        raise typer.BadParameter(f"no token hash at {path}: make one with `dbap robot token create --out {path}`, "
                                 f"or set {TOKEN_ENV}", param_hint="--token-hash-file") from None
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--token-hash-file") from None


@robot_app.command("serve")
def serve(
    sim: Annotated[str | None, typer.Option(help=f"a simulated robot: {' or '.join(SIMS)} (default kitchen)")] = None,
    robot: Annotated[str | None, typer.Option(help="a robot of your own: MODULE:FACTORY, the factory returns an "
                                                   "app.robot.interface.Robot")] = None,
    elements: Annotated[str, typer.Option(help="the simulated kitchen's elements, comma-separated")] = "slider,cabinet",
    seed: Annotated[int, typer.Option(help="the simulator's seed")] = 0,
    action_mode: Annotated[str, typer.Option(help="--sim kitchen: joint or ee")] = "joint",
    realtime: Annotated[bool, typer.Option(help="--sim kitchen: one action per control period in real time "
                                                "(12.5 Hz), as a real arm")] = False,
    host: Annotated[str, typer.Option(help="bind address (loopback unless told)")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=0, max=65535, help="gRPC port (0: a free one)")] = 50051,
    token_hash_file: Annotated[Path | None, typer.Option(help=f"the token's hash (default {DEFAULT_TOKEN_HASH_FILE}, "
                                                              f"or the token itself in {TOKEN_ENV})")] = None,
    latency_ms: Annotated[float, typer.Option(min=0, help="injected delay before every answer")] = 0.0,
    jitter_ms: Annotated[float, typer.Option(min=0, help="± uniform jitter of that delay")] = 0.0,
    drop_after: Annotated[int | None, typer.Option(min=1, help="injected drop: after N actions, every call "
                                                               "UNAVAILABLE for --drop-for-s")] = None,
    drop_for_s: Annotated[float, typer.Option(min=0, help="how long the injected drop lasts")] = 5.0,
) -> None:
    """Serve a robot to the supervisor until SIGTERM or Ctrl-C."""
    from app.robot.server import serve_robot

    token_hash = _token_hash(token_hash_file)
    served = _build_robot(sim, robot, elements, seed, action_mode, realtime)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        server = serve_robot(served, f"{host}:{port}", token_hash=token_hash, latency_ms=latency_ms,
                             jitter_ms=jitter_ms, drop_after=drop_after, drop_for_s=drop_for_s)
    except OSError as e:
        raise typer.BadParameter(str(e), param_hint="--port") from None
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    typer.echo(f"dbap robot: serving {served.spec().robot_id} on {host}:{server.port} (session {server.session_id})",
               err=True)
    stop.wait()
    server.stop()
    typer.echo("dbap robot: stopped", err=True)


@token_app.command("create")
def token_create(out: Annotated[Path, typer.Option(help="where the robot's computer keeps the token's hash")]
                 = DEFAULT_TOKEN_HASH_FILE) -> None:
    """Make a robot token: its hash goes to --out, the token is printed once (the last line, alone)."""
    from app.robot.tokens import hash_token, new_token, write_token_hash

    token = new_token()
    write_token_hash(out, hash_token(token))
    typer.echo(f"robot token, hash in {out} (shown once; give it to the supervisor as {TOKEN_ENV}):", err=True)
    typer.echo(token)


@robot_app.command("status")
def status(
    address: Annotated[str, typer.Option(help="the robot's server, HOST:PORT")] = "127.0.0.1:50051",
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """What a robot's server says of itself (read-only: it does not take the robot). Token from DBAP_ROBOT_TOKEN."""
    from app.robot.client import RobotClient, RobotError

    token = os.environ.get(TOKEN_ENV)
    if not token:
        raise typer.BadParameter(f"set {TOKEN_ENV} to the robot's token", param_hint=TOKEN_ENV)
    client = RobotClient(address, token, client_name="dbap robot status")
    try:
        info, state = client.handshake(), client.status()
    except RobotError as e:
        typer.echo(f"dbap robot status: {e}", err=True)
        raise typer.Exit(1) from None
    finally:
        client.close()
    document = {"handshake": asdict(info), "status": asdict(state)}
    if as_json:
        typer.echo(json.dumps(document, indent=2))
        return
    spec = info.spec
    typer.echo(f"{info.robot_id} at {address}, protocol v{info.protocol_version}, session {info.session_id}")
    typer.echo(f"  state: {spec.observation_dim} floats ({spec.state_layout} layout); action: {spec.action_dim}-D; "
               f"{spec.control_rate_hz:g} Hz, {'paced' if spec.paced else 'not paced'}, "
               f"{'simulated' if spec.simulated else 'real'}")
    typer.echo("  elements: " + (", ".join(f"{e.name} (θ at {e.index}, {e.closed:g} → {e.open:g})"
                                           for e in spec.elements) or "none"))
    typer.echo(f"  steps {state.steps}, clipped {state.clipped}, watchdog holds {state.holds}, lease expiries "
               f"{state.lease_expiries}, uptime {state.uptime_s:.0f} s")
    typer.echo(f"  held by {state.holder} for {state.lease_age_s:.1f} s" if state.holder else "  not held")


def register(app: typer.Typer) -> None:
    app.add_typer(robot_app, name="robot")
