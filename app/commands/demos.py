"""`dbap demos`: generate scripted play demonstrations (sim/demos.py) and print their success table."""
from __future__ import annotations

import json
import time
from pathlib import Path

import typer

# sim (MuJoCo) is imported inside the command, so `dbap --help` and `dbap token` never load it.


def _elements(value: str) -> str:
    from sim.elements import parse_elements

    try:
        parse_elements(value)
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="--elements") from None
    return value


def demos(
    elements: str = typer.Option("slider,cabinet", "--elements", callback=_elements,
                                 help="Comma-separated elements; their order fixes the goal-state bits."),
    episodes: int = typer.Option(500, "--episodes", help="Attempted toggles (demonstrations) to record."),
    seed: int = typer.Option(0, "--seed", help="Seed of the random walk, the noise and the human reset."),
    action_mode: str = typer.Option("joint", "--action-mode", help="joint | ee: the action space the play is "
                                    "recorded in (ee: end-effector displacement and gripper, sim/arm.py)."),
    shards: int = typer.Option(1, "--shards", help="Independent streams of play, each from a human reset with a seed "
                               "of its own (1: one continuous stream); the same --seed and --shards give the same "
                               "play on any number of --workers."),
    workers: int | None = typer.Option(None, "--workers", help="Processes the shards are made in (default: every usable "
                                "core, at most --shards)."),
    out: Path = typer.Option(Path("data/demos-2.npz"), "--out", help="Where to write the .npz."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary, alone on stdout (the human lines go "
                                 "to stderr)."),
) -> None:
    """Scripted play: a random walk over goal states toggling one element at a time (paper §IV-A)."""
    from tqdm import tqdm

    from app.config import usable_cores
    from sim.demos import format_success_table, generate_play, success_table, transition_counts
    from sim.env import ACTION_MODES

    if episodes < 1:
        raise typer.BadParameter(f"must be >= 1, got {episodes}", param_hint="--episodes")
    if not 1 <= shards <= episodes:
        raise typer.BadParameter(f"must be between 1 and --episodes ({episodes}), got {shards}", param_hint="--shards")
    if workers is not None and workers < 1:
        raise typer.BadParameter(f"must be >= 1, got {workers}", param_hint="--workers")
    if action_mode not in ACTION_MODES:
        raise typer.BadParameter(f"must be one of {', '.join(ACTION_MODES)}, got {action_mode!r}",
                                 param_hint="--action-mode")
    if out.suffix != ".npz":
        raise typer.BadParameter(f"must end in .npz, got {out}", param_hint="--out")
    start = time.perf_counter()
    with tqdm(total=episodes, desc="toggles", unit="toggle") as bar:
        try:
            data = generate_play(elements, episodes, seed=seed, shards=shards, workers=workers or usable_cores(),
                                 progress=bar.update, action_mode=action_mode)
        except ValueError as err:
            raise typer.BadParameter(str(err), param_hint="--elements") from None
    wall = time.perf_counter() - start
    data.save(out)
    typer.echo(format_success_table(success_table(data)), err=as_json)
    rate = float(data.seg_success.mean())
    typer.echo(f"{len(data.seg_start)} toggles, success {rate:.1%}, {len(data)} steps, {wall:.0f} s → {out}", err=as_json)
    if as_json:
        typer.echo(json.dumps({"toggles": int(len(data.seg_start)), "toggle_success_rate": rate,
                               "transitions": transition_counts(data), "steps": len(data),
                               "wall_s": round(wall, 2)}))


def register(app: typer.Typer) -> None:
    app.command("demos")(demos)
