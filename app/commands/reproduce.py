"""`dbap reproduce SUITE`: run one of the paper's experiments and write results/SUITE.json, .md and
plots. Practice runs are recorded in the server's database, so they show in its history.
`dbap reproduce --check`: which result files are older than the learning code they describe.
`dbap reproduce --report docs/results.md`: one page of every suite's table, made from the JSON files."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from app.config import Settings

# app.reproduce (matplotlib, and the training stack through the runs) is imported when the command
# runs; an unknown SUITE is answered with the list of suites.


def reproduce(
    suite: Annotated[str | None, typer.Argument(help="a suite of docs/reproduce.md: sim2, real3, resets, ... "
                                                     "(an unknown name lists them all)")] = None,
    seeds: Annotated[str, typer.Option(help="N: seeds 0 .. N-1; or which seeds, e.g. 2 as '2-2', '3-4' or "
                                            "'0,2' (a suite too long for one sitting runs seed by seed)")] = "3",
    paired_seeds: Annotated[str | None, typer.Option(help="seeds, as --seeds, of the methods the suite compares "
                                                          "in pairs (sim2's dbap and offline_rl): more seeds for "
                                                          "the paired difference; include --seeds' own")] = None,
    preset: Annotated[str, typer.Option(help="smoke | quick | paper (sizes: docs/reproduce.md)")] = "quick",
    out: Annotated[Path, typer.Option(help="results directory")] = Path("results"),
    workers: Annotated[int, typer.Option(help="units run in parallel processes", min=1, max=256)] = 1,
    ray: Annotated[str | None, typer.Option(help="send units to Ray: 'auto' or a cluster address")] = None,
    methods: Annotated[str | None, typer.Option(help="comma-separated subset of the suite's methods")] = None,
    setting_labels: Annotated[str | None, typer.Option("--settings", help="comma-separated subset of the suite's settings "
                                                      "(e.g. 2el for ondemand, reset50 for resets)")] = None,
    eval_trials: Annotated[int | None, typer.Option(help="passes over the 2^k long-horizon tasks per evaluation "
                                                         "(default: 4 on quick and paper, 1 on smoke)")] = None,
    db: Annotated[str | None, typer.Option(help="database URL (default: the server's, DBAP_DB_URL)")] = None,
    data_dir: Annotated[Path | None, typer.Option(help="run work dirs (default: the server's data_dir)")] = None,
    check: Annotated[bool, typer.Option("--check", help="list the --out/*.json files older than the learning "
                                                        "code; exit 1 if any is stale or of unknown age")] = False,
    rerun_stale: Annotated[bool, typer.Option("--rerun-stale", help="run again the units made before the "
                                                                    "learning code's last commit (default: reuse "
                                                                    "every finished unit whose config matches)")] = False,
    report: Annotated[Path | None, typer.Option(help="write this results page (e.g. docs/results.md) from the "
                                                     "--out/*.json files: every suite's table beside the "
                                                     "paper's numbers, with its plots")] = None,
) -> None:
    """Run a suite of the paper's baselines/ablations; units already finished are skipped."""
    if check:
        raise typer.Exit(_check(out))
    if report is not None:
        raise typer.Exit(_report(out, report))
    if suite is None:
        raise typer.BadParameter("name a suite, or pass --check or --report", param_hint="SUITE")
    from app.reproduce import ReproduceError, UnitContext, run_suite

    if ray is not None and workers > 1:
        raise typer.BadParameter("choose --workers or --ray, not both", param_hint="--ray")
    settings = Settings(**{k: v for k, v in (("db_url", db), ("data_dir", data_dir)) if v is not None})
    ctx = UnitContext(db_url=settings.db_url, runs_dir=settings.runs_dir.resolve(),
                      demo_cache=settings.cache_dir.resolve())
    try:
        outcome = run_suite(suite, seeds=parse_seeds(seeds), preset=preset, out=out, ctx=ctx, workers=workers,
                            ray_address=ray, methods=methods.split(",") if methods else None,
                            settings=setting_labels.split(",") if setting_labels else None,
                            eval_trials=eval_trials, rerun_stale=rerun_stale,
                            paired_seeds=parse_seeds(paired_seeds, "--paired-seeds") if paired_seeds else None)
    except ReproduceError as e:
        raise typer.BadParameter(str(e), param_hint=e.param) from None
    typer.echo(f"{suite}: {len(outcome.ran)} unit(s) run, {len(outcome.skipped)} already finished, "
               f"{outcome.wall_s:.0f} s")
    for path in (outcome.json_path, outcome.markdown_path, *outcome.plots):
        typer.echo(f"  {path}")


def parse_seeds(text: str, flag: str = "--seeds") -> list[int]:
    """`--seeds`: a count N (seeds 0 .. N-1, the suites' usual form), a range 'A-B' or a list 'A,B,...'
    of seeds in 0 .. 99, so one seed's units (a 600-episode budget unit is about an hour) run alone."""
    try:
        if "," in text:
            seeds = [int(part) for part in text.split(",")]
        elif "-" in text:
            low, high = (int(part) for part in text.split("-"))
            seeds = list(range(low, high + 1))
        else:
            seeds = list(range(int(text)))
    except ValueError:
        raise typer.BadParameter(f"{text!r} is not a count, a range A-B or a list A,B of seeds",
                                 param_hint=flag) from None
    if not seeds or len(set(seeds)) != len(seeds) or not all(0 <= s < 100 for s in seeds):
        raise typer.BadParameter(f"{text!r}: give at least one seed, each once, in 0 .. 99", param_hint=flag)
    return sorted(seeds)


def _check(out: Path) -> int:
    """Print every result file's age against the learning code; the exit status (0: all current)."""
    from app.reproduce.provenance import LEARNING_CODE, GitUnavailable, check_results, learning_code_commit

    try:
        learning = learning_code_commit()
        ages = check_results(out)
    except GitUnavailable as e:
        raise typer.BadParameter(f"cannot tell the results' age: {e}", param_hint="--check") from None
    typer.echo(f"learning code ({', '.join(LEARNING_CODE)}) last changed in {learning[:12]}")
    if not ages:
        typer.echo(f"no result files in {out}")
    for age in ages:
        commits = ", ".join(c[:12] + ("-dirty" if c.endswith("-dirty") else "") for c in age.commits) or "—"
        typer.echo(f"{age.status:8s} {age.path}  ({commits}: {age.reason})")
    return int(any(age.status != "current" for age in ages))


def _report(out: Path, page: Path) -> int:
    from app.reproduce.results_page import write_results_page

    written = write_results_page(out, page)
    typer.echo(f"{page}: {len(written)} suite(s) from {out} ({', '.join(written) or 'none found'})")
    return 0


def register(app: typer.Typer) -> None:
    app.command()(reproduce)
