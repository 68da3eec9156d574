"""`run_suite`: plan a suite's units, skip those already finished, run the rest serially, in worker
processes or as Ray tasks (app.reproduce.dispatch: each unit as soon as the play and the pretrained
policy it loads are made), and write results/SUITE.json, SUITE.md and the plots.

Resume: every finished unit leaves results/SUITE/units/UNIT.json, and every practice unit is also a
finished run in the database; a unit found in either is not run again. Nor is a practice unit that is
the same run as another suite's finished unit (the same config, demonstrations and learner config:
real3's DBAP and finetune's IQL practice, sim2's DBAP and adoption's): its file is copied into this
suite's units with `same_run_as` naming the original. A unit file is written by the
driver as soon as its unit finishes, so an interrupted suite loses at most the units in flight. A unit
is found whichever commit made it, if its config, demonstrations and learner config match; with
`rerun_stale` only one made at or after the learning code's last commit is (provenance), so a suite
resumed after a change to the learning code reruns what that change made stale.

Same results whichever way they ran: each unit is seeded, runs alone in its process or task with one
torch thread, and SUITE.json holds only seeded figures (no wall-clock times) besides its provenance
(`commit`, `made_at`), so `--workers 1`, `--workers N` and `--ray` write files identical but for `made_at`.
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable, Hashable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from pydantic import ValidationError
from tqdm import tqdm

from app.reproduce.dispatch import Job, MissingExtra, dispatch
from app.reproduce.provenance import UNKNOWN, GitUnavailable, commit_status, learning_code_commit
from app.reproduce.report import aggregate, write_markdown
from app.reproduce.plots import write_plots
from app.reproduce.sizes import SIZES
from app.reproduce.suites import SUITES, Setting, Unit, units
from app.reproduce.units import (UnitContext, execute_unit, learner_identity, prepare_demos, prepare_pretraining,
                                 unit_config)
from core.config import RunConfig


class ReproduceError(ValueError):
    """A request the runner cannot carry out; `param` names the CLI argument it is about."""

    def __init__(self, message: str, param: str) -> None:
        super().__init__(message)
        self.param = param


@dataclass
class SuiteOutcome:
    json_path: Path
    markdown_path: Path
    plots: list[Path]
    ran: list[str]  # unit keys run by this invocation
    skipped: list[str]  # unit keys found finished
    wall_s: float


def run_suite(name: str, *, seeds: list[int], preset: str, out: Path, ctx: UnitContext, workers: int = 1,
              ray_address: str | None = None, methods: list[str] | None = None,
              settings: list[str] | None = None, progress: bool = True,
              eval_trials: int | None = None, rerun_stale: bool = False,
              paired_seeds: list[int] | None = None) -> SuiteOutcome:
    """Run (or resume) a suite; `methods` and `settings` (labels such as "2el" or "reset50") restrict
    it to some of its methods and settings (SUITE.json then holds only those, so a suite too long for
    one sitting runs in parts that resume from their unit files); `eval_trials` = passes over the
    long-horizon tasks per evaluation (default: the preset's, app.reproduce.sizes); `rerun_stale`: reuse
    only units made at or after the learning code's last commit (module docstring); `paired_seeds`: more
    seeds for the methods the suite compares in pairs (suites.units), a superset of `seeds`."""
    if name not in SUITES:
        raise ReproduceError(f"unknown suite {name!r}; choose from {sorted(SUITES)}", "SUITE")
    suite = SUITES[name]
    if methods is not None:
        unknown = [m for m in methods if m not in suite.methods]
        if unknown or not methods:
            raise ReproduceError(f"suite {name} has no method(s) {unknown}; choose from {list(suite.methods)}", "--methods")
        suite = replace(suite, methods=tuple(m for m in suite.methods if m in methods))
    if settings is not None:
        labels = [s.label for s in suite.settings]
        unknown = [s for s in settings if s not in labels]
        if unknown or not settings:
            raise ReproduceError(f"suite {name} has no setting(s) {unknown}; choose from {labels}", "--settings")
        suite = replace(suite, settings=tuple(s for s in suite.settings if s.label in settings))
    if preset not in SIZES:
        raise ReproduceError(f"unknown preset {preset!r}; choose from {sorted(SIZES)}", "--preset")
    if workers < 1:
        raise ReproduceError(f"workers must be at least 1, got {workers}", "--workers")
    eval_trials = SIZES[preset].eval_trials if eval_trials is None else eval_trials
    try:  # the run's own bounds, checked before any unit starts
        RunConfig(eval_trials=eval_trials)
    except ValidationError as e:
        raise ReproduceError(f"eval trials {eval_trials}: {e.errors()[0]['msg']}", "--eval-trials") from None
    if not seeds:
        raise ReproduceError("at least one seed is needed", "--seeds")
    if paired_seeds is not None:
        if not suite.paired:
            raise ReproduceError(f"suite {name} compares no methods in pairs", "--paired-seeds")
        if not set(seeds) <= set(paired_seeds):
            raise ReproduceError(f"the paired methods' seeds {paired_seeds} must include every seed of --seeds "
                                 f"{seeds}", "--paired-seeds")
        paired_seeds = sorted(paired_seeds) if sorted(paired_seeds) != sorted(seeds) else None
    reusable = _current_commits() if rerun_stale else (lambda commit: True)
    t0 = time.monotonic()
    unit_dir = out / name / "units"
    unit_dir.mkdir(parents=True, exist_ok=True)
    planned = units(suite, seeds, preset, eval_trials, paired_seeds)
    if suite.kind == "practice":
        _prepare_database(ctx)
    results: dict[str, dict[str, Any]] = {}
    elsewhere = _RunsElsewhere(out, name)
    for unit in planned:
        found = _finished(unit, unit_dir, ctx, reusable, elsewhere)
        if found is not None:
            results[unit.key] = found
    todo = [u for u in planned if u.key not in results]
    skipped = [u.key for u in planned if u.key in results]
    jobs = _jobs(suite.kind, todo, ctx)
    sharing = sum(1 for job in jobs if job.fn is prepare_pretraining)
    shared_bar = tqdm(total=sharing, desc=f"{name} shared pretraining", unit="policy",
                      disable=not progress or not sharing)
    bar = tqdm(total=len(todo), desc=f"{name} units", unit="unit", disable=not progress)
    try:
        for job, result in dispatch(jobs, workers, ray_address):
            if job.fn is execute_unit:
                unit = job.args[0]
                results[unit.key] = _write_unit(unit_dir, unit, result)
                bar.update(1)
            elif job.fn is prepare_pretraining:
                shared_bar.update(1)
    except MissingExtra as e:
        raise ReproduceError(f"--ray: {e}", "--ray") from None
    finally:
        shared_bar.close()
        bar.close()
    document = aggregate(suite, seeds, preset, [results[u.key] for u in planned], eval_trials, paired_seeds)
    json_path = out / f"{name}.json"
    json_path.write_text(json.dumps(document, indent=2) + "\n")
    plots = write_plots(suite, [results[u.key] for u in planned], out)
    wall = time.monotonic() - t0
    md_path = write_markdown(suite, document, [results[u.key] for u in planned], out, plots, wall_s=wall,
                             ran=len(todo), workers=workers, ray_address=ray_address)
    return SuiteOutcome(json_path, md_path, plots, [u.key for u in todo], skipped, wall)


def _current_commits() -> Callable[[str], bool]:
    """Whether a commit was made at or after the learning code's last commit (`--rerun-stale`)."""
    try:
        learning = learning_code_commit()
    except GitUnavailable as e:
        raise ReproduceError(f"cannot tell stale units without git: {e}", "--rerun-stale") from None
    return lambda commit: commit_status(commit, learning)[0] == "current"


def _finished(unit: Unit, unit_dir: Path, ctx: UnitContext, reusable: Callable[[str], bool],
              elsewhere: _RunsElsewhere) -> dict[str, Any] | None:
    """A unit's stored result: its unit file, or (practice) the same run in another suite's unit files or
    a finished run with its config, demos and learner in the DB, made by a `reusable` commit. A unit file
    cut short by a crash, or made for another unit, from other demos or by another learner config (the
    preset's changed since), is not a result."""
    path = unit_dir / f"{unit.key}.json"
    stored = _read_unit_file(path)
    if (stored is not None and stored.get("unit") == asdict(unit) and stored.get("demos") == _unit_demos(unit)
            and stored.get("learner") == _unit_learner(unit) and reusable(stored.get("commit", UNKNOWN))):
        return stored
    if unit.kind != "practice":
        return None
    same = elsewhere.find(unit, reusable)
    if same is not None:
        return _write_unit(unit_dir, unit, same)
    from app.reproduce import recording
    from storage.db import make_engine, make_session_factory

    config = unit_config(unit)
    engine = make_engine(ctx.db_url)
    try:
        with make_session_factory(engine)() as s:
            run_id = recording.finished_run_id(s, config.model_dump(mode="json"), _unit_demos(unit),
                                               _unit_learner(unit), reusable)
            if run_id is None:
                return None
            return _write_unit(unit_dir, unit, recording.run_result(s, run_id))
    finally:
        engine.dispose()


def _read_unit_file(path: Path) -> dict[str, Any] | None:
    """A unit file's content; None where there is none or it was cut short."""
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _run_identity(config: RunConfig, demos: str | None, learner: dict[str, Any] | None) -> str:
    """What makes two practice units the same run: the run config, the demonstrations, the learner config."""
    return json.dumps([config.model_dump(mode="json"), demos, learner], sort_keys=True)


class _RunsElsewhere:
    """The finished practice units of the other suites under `out`, by run identity (read on first use):
    today's config of the unit a file names, with the demos and learner config the file stored. Demos
    and learner config follow from the config, so a file made from other demos or by another learner
    config than its unit's today is the same run as nothing; so is one whose suite or method is gone."""

    def __init__(self, out: Path, suite: str) -> None:
        self._out, self._suite = out, suite
        self._index: dict[str, list[tuple[Path, dict[str, Any]]]] | None = None

    def find(self, unit: Unit, reusable: Callable[[str], bool]) -> dict[str, Any] | None:
        """The result of another suite's unit that is the same run as `unit`, made by a `reusable`
        commit (with the skill checks where `unit`'s suite asks for them), ready for `_write_unit`."""
        wants_skills = SUITES[unit.suite].edges
        identity = _run_identity(unit_config(unit), _unit_demos(unit), _unit_learner(unit))
        for path, stored in self._runs().get(identity, []):
            if reusable(stored.get("commit", UNKNOWN)) and (not wants_skills or "skills" in stored):
                origin = stored.get("same_run_as") or f"{path.parent.parent.name}/{path.stem}"
                result = {k: v for k, v in stored.items() if k not in ("unit", "method_key", "demos", "learner")}
                return {**result, "same_run_as": origin}
        return None

    def _runs(self) -> dict[str, list[tuple[Path, dict[str, Any]]]]:
        if self._index is None:
            self._index = {}
            for path in sorted(self._out.glob("*/units/*.json")):
                if path.parent.parent.name == self._suite:
                    continue
                stored = _read_unit_file(path)
                other = _stored_unit(stored)
                if other is None or other.kind != "practice":
                    continue
                try:
                    identity = _run_identity(unit_config(other), stored.get("demos"), stored.get("learner"))
                except ValidationError:  # its method's switches are no longer a valid run
                    continue
                self._index.setdefault(identity, []).append((path, stored))
        return self._index


def _stored_unit(stored: dict[str, Any] | None) -> Unit | None:
    """The Unit a unit file names, or None where it names none that exists today."""
    try:
        fields = dict(stored["unit"])  # type: ignore[index]
        unit = Unit(**{**fields, "setting": Setting(**fields["setting"])})
    except (KeyError, TypeError):
        return None
    return unit if unit.suite in SUITES and unit.method in SUITES[unit.suite].methods else None


def _unit_demos(unit: Unit) -> str | None:
    """The demonstrations a practice or demos unit is made from (app.assembly.demo_source: the cache
    name carries the demonstrator version), stored in its unit file: a file made from other demos
    is run again, not taken for this unit's result. None for units that use no demos."""
    if unit.kind not in ("practice", "demos"):
        return None
    from app.assembly import demo_source
    from core.presets import PRESETS

    config = unit_config(unit)
    return demo_source(config, PRESETS[config.preset])


def _unit_learner(unit: Unit) -> dict[str, Any] | None:
    """The learner config a practice unit trains (app.reproduce.units.learner_identity), stored in its unit file
    beside the demos: a file made before the preset's learner changed is run again. None for others."""
    return learner_identity(unit_config(unit)) if unit.kind == "practice" else None


def _write_unit(unit_dir: Path, unit: Unit, result: dict[str, Any]) -> dict[str, Any]:
    stored = {"unit": asdict(unit), "method_key": unit.method_key, "demos": _unit_demos(unit),
              "learner": _unit_learner(unit), **result}
    path = unit_dir / f"{unit.key}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(stored) + "\n")
    tmp.replace(path)
    return json.loads(path.read_text())  # exactly what a resumed invocation reads back


def _prepare_database(ctx: UnitContext) -> None:
    """Create the database or bring its schema to the latest migration, once, before any unit is
    looked up in it or a worker writes to it (as the server does at start-up)."""
    from storage.db import make_engine, upgrade

    engine = make_engine(ctx.db_url)
    upgrade(engine)
    engine.dispose()


def _jobs(kind: str, todo: list[Unit], ctx: UnitContext) -> list[Job]:
    """The jobs that run `todo`: for practice units, first each (elements, seed)'s play and each
    pretrained low level that several units share and the cache lacks (so side-by-side units do not
    each make the same file), then the units, each after the play and pretraining it loads."""
    if kind != "practice" or not todo:
        return [Job(("unit", u.key), execute_unit, (u, ctx)) for u in todo]
    from app.assembly import pretrained_cache  # torch is imported only where a unit trains
    from core.presets import PRESETS

    play: dict[Hashable, Job] = {}
    pretraining: dict[Hashable, Job] = {}
    units: list[Job] = []
    for unit in todo:
        config = unit_config(unit)
        play_name = ("play", *config.elements, config.seed)
        play.setdefault(play_name, Job(play_name, prepare_demos, (config, ctx)))
        after: tuple[Hashable, ...] = (play_name,)
        path = pretrained_cache(config, PRESETS[config.preset], ctx.demo_cache)
        if path is not None and not path.exists():
            name = ("pretraining", str(path))
            pretraining.setdefault(name, Job(name, prepare_pretraining, (config, ctx), after=(play_name,)))
            after += (name,)
        units.append(Job(("unit", unit.key), execute_unit, (unit, ctx), after=after))
    return [*play.values(), *pretraining.values(), *units]
