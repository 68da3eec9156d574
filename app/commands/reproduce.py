"""`dbap reproduce SUITE`: run one of the paper's experiments and write results/SUITE.json, .md and
plots (issue 6). Practice runs are recorded in the server's database, so they show in its history."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from app.config import Settings

# app.reproduce (matplotlib, and the training stack through the runs) is imported when the command
# runs; an unknown SUITE is answered with the list of suites.


def reproduce(
    suite: Annotated[str, typer.Argument(help="a suite of docs/reproduce.md: sim2, real3, resets, ... "
                                              "(an unknown name lists them all)")],
    seeds: Annotated[int, typer.Option(help="number of seeds (0 .. N-1)", min=1, max=100)] = 3,
    preset: Annotated[str, typer.Option(help="smoke | quick | paper (sizes: docs/reproduce.md)")] = "quick",
    out: Annotated[Path, typer.Option(help="results directory")] = Path("results"),
    workers: Annotated[int, typer.Option(help="units run in parallel processes", min=1, max=256)] = 1,
    ray: Annotated[str | None, typer.Option(help="send units to Ray: 'auto' or a cluster address")] = None,
    methods: Annotated[str | None, typer.Option(help="comma-separated subset of the suite's methods")] = None,
    db: Annotated[str | None, typer.Option(help="database URL (default: the server's, DBAP_DB_URL)")] = None,
    data_dir: Annotated[Path | None, typer.Option(help="run work dirs (default: the server's data_dir)")] = None,
) -> None:
    """Run a suite of the paper's baselines/ablations; units already finished are skipped."""
    from app.reproduce import ReproduceError, UnitContext, run_suite

    if ray is not None and workers > 1:
        raise typer.BadParameter("choose --workers or --ray, not both", param_hint="--ray")
    settings = Settings(**{k: v for k, v in (("db_url", db), ("data_dir", data_dir)) if v is not None})
    ctx = UnitContext(db_url=settings.db_url, runs_dir=settings.runs_dir.resolve(),
                      demo_cache=settings.cache_dir.resolve())
    try:
        outcome = run_suite(suite, seeds=list(range(seeds)), preset=preset, out=out, ctx=ctx, workers=workers,
                            ray_address=ray, methods=methods.split(",") if methods else None)
    except ReproduceError as e:
        raise typer.BadParameter(str(e), param_hint=e.param) from None
    typer.echo(f"{suite}: {len(outcome.ran)} unit(s) run, {len(outcome.skipped)} already finished, "
               f"{outcome.wall_s:.0f} s")
    for path in (outcome.json_path, outcome.markdown_path, *outcome.plots):
        typer.echo(f"  {path}")


def register(app: typer.Typer) -> None:
    app.command()(reproduce)
