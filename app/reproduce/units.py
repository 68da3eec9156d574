"""Running one unit of a suite. `execute_unit` is what a worker process or a Ray task calls: it takes
only picklable arguments, holds torch to one thread (results must not depend on how many units run
side by side), and returns a JSON-safe dict.

Practice units build their loop with `app.assembly.build_loop`, exactly as `dbap practice` and the
server do, and record it in the database (app.reproduce.recording). The loop evaluates right after
pretraining (episode 0, so the curves start where the paper's do), every `eval_every` episodes and at
the end, each time `eval_trials` passes over the 2^k tasks.
"""
from __future__ import annotations

import json
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.reproduce.provenance import code_commit
from app.reproduce.sizes import SIZES
from app.reproduce.suites import DEMO_ELEMENTS, OFFLINE_CONTROLS, PRACTICE_METHODS, SUITES, Unit
from core.chain import practice_chain
from core.config import RunConfig
from core.density import entropy_bits
from core.events import Pretrained
from core.ideal import evaluate_ideal, ideal_planner, toggle_play


@dataclass(frozen=True)
class UnitContext:
    """Where a unit's side effects go; the same for every unit of an invocation."""

    db_url: str
    runs_dir: Path  # run work dirs (checkpoints), as the server's data_dir/runs
    demo_cache: Path  # generated demos, shared with the server (data_dir/demos)


def unit_config(unit: Unit) -> RunConfig:
    """The RunConfig of a practice or demos unit: the method's switches, overridden by the suite's setting
    (so the adoption suite runs the fine-tuning methods with its own resets). An RL low level's learner is
    named, the preset's where the method leaves it open, so DBAP's unit in real3 and IQL's practice in
    finetune, the same run, have the same config (runner: a unit another suite made is reused)."""
    from core.presets import PRESETS

    params = dict(unit.setting.params)
    if "n_elements" in params:
        params = {"elements": list(DEMO_ELEMENTS[params.pop("n_elements")])}
    episodes = SIZES[unit.preset].episodes.get(unit.suite, 1)
    config = RunConfig(**{**PRACTICE_METHODS.get(unit.method, {}), **params}, episodes=episodes, seed=unit.seed,
                       preset=unit.preset, eval_trials=unit.eval_trials, auto_reset=True)
    if config.low_level == "awac" and config.learner is None:
        config = config.model_copy(update={"learner": PRESETS[unit.preset].learner_name(config)})
    if unit.method in OFFLINE_CONTROLS:
        config = config.model_copy(update={"offline_updates": matched_offline_updates(config)})
    return config


def learner_identity(config: RunConfig) -> dict[str, Any]:
    """The config of the low level a unit's run trains (its learner's, or BC's), as plain values: with
    the demonstrations, what a stored result must match before it is reused (app.reproduce.runner),
    since a preset's learner can change (its inputs, sizes, rule) while the unit's RunConfig stays."""
    from core.presets import PRESETS

    # as a JSON file or a run's summary holds it (tuples become lists), so the two compare equal
    return json.loads(json.dumps(asdict(PRESETS[config.preset].low_level_config(config))))


def matched_offline_updates(config: RunConfig) -> int:
    """The offline-RL control's extra updates: the most DBAP's practice of the same length can make,
    every episode running all T steps (its episodes end early when they reach their goal, so it makes
    fewer; the control is given the upper bound, not less than DBAP had)."""
    from core.presets import PRESETS

    practising = PRESETS[config.preset].practice_settings(config.model_copy(update={"practice": True}))
    return config.episodes * practising.max_updates_per_episode


def _one_torch_thread() -> None:
    """Units that train or simulate hold torch to one thread: the same floating-point sums whether
    one unit runs or many side by side (the idealized units do not import torch at all)."""
    import torch

    torch.set_num_threads(1)


def execute_unit(unit: Unit, ctx: UnitContext) -> dict[str, Any]:
    t0 = time.monotonic()
    runner = {"practice": _practice_unit, "chain": _chain_unit, "ideal": _ideal_unit, "demos": _demos_unit}[unit.kind]
    result = runner(unit, ctx)
    result.setdefault("wall_s", time.monotonic() - t0)
    result.setdefault("commit", code_commit())  # practice units: the run's, stored with it (recording)
    return result


def prepare_demos(config: RunConfig, ctx: UnitContext) -> str:
    """Generate (or find cached) the demos a config needs, before units that share them start
    side by side and would otherwise each generate the same file."""
    from app.assembly import demonstrations
    from core.presets import PRESETS

    _one_torch_thread()
    demonstrations(config, PRESETS[config.preset], ctx.demo_cache)
    return "-".join(config.elements)


def prepare_pretraining(config: RunConfig, ctx: UnitContext) -> str:
    """Pretrain the low level that several units share (DBAP and the baselines that keep its
    pretrained policy, on one seed) into the pretrained cache, before those units start side by side
    and would each train it (app.assembly.pretrained_cache)."""
    from app.assembly import build_loop
    from core.practice import ImmediateResetGate

    _one_torch_thread()
    with tempfile.TemporaryDirectory() as work:
        loop = build_loop(config, Path(work), ImmediateResetGate(), cache_dir=ctx.demo_cache)
        loop.pretrain()
    return str(loop.pretrained_cache)


def _practice_unit(unit: Unit, ctx: UnitContext) -> dict[str, Any]:
    from app.assembly import build_loop, demo_source
    from app.reproduce import recording
    from core.presets import PRESETS
    from storage.db import make_engine, make_session_factory

    _one_torch_thread()
    config = unit_config(unit)
    engine = make_engine(ctx.db_url)
    sessions = make_session_factory(engine)
    run_id, work_dir = recording.start_run(sessions, config.model_dump(mode="json"), ctx.runs_dir)
    check_skills = SUITES[unit.suite].edges
    skills: dict[str, Any] = {}
    try:
        loop = build_loop(config, Path(work_dir), recording.RecordingResetGate(sessions, run_id),
                          cache_dir=ctx.demo_cache)
        recording.record_built(sessions, run_id, loop)
        for event in loop.run():
            recording.record_event(sessions, run_id, loop, event)
            if check_skills and config.practice and isinstance(event, Pretrained):
                skills["before"] = skill_check(loop, config)  # the pretrained policy's (the control's too)
        if check_skills:
            skills["after"] = skill_check(loop, config)
    except BaseException as e:
        recording.end_run(sessions, run_id, error=f"{type(e).__name__}: {e}")
        raise
    recording.end_run(sessions, run_id, demos=demo_source(config, PRESETS[config.preset]),
                      learner=learner_identity(config))
    with sessions() as s:
        result = recording.run_result(s, run_id)
    engine.dispose()
    if skills:
        result["skills"] = skills
    return result


EDGE_TRIALS = 2  # tries of every demonstrated toggle from home; every hand-off is tried once


def skill_check(loop: Any, config: RunConfig) -> dict[str, dict[str, float | None]]:
    """The loop's current policy on every demonstrated toggle i → j from home (success over EDGE_TRIALS
    tries) and every hand-off k → i → j (j commanded where a successful k → i left the hand; None where
    k → i failed), on an env of its own so the long-horizon evaluations' reset noise stays paired
    between a practice unit and its control. Keys "i-j" and "k-i-j"."""
    from core.evaluation import evaluate_edges, evaluate_handoffs
    from sim.env import make_env

    env = make_env(config.elements, goal_encoding=config.goal_encoding, seed=config.seed + 2,
                   action_mode=config.action_mode)
    act, steps = loop.policy(), loop.settings.max_episode_steps
    counts = loop.graph.counts_matrix("demo")
    edges = [(int(i), int(j)) for i, j in zip(*np.nonzero(counts)) if i != j]
    home: dict[str, list[bool]] = {}
    for _ in range(EDGE_TRIALS):
        for (i, j), reached in evaluate_edges(env, act, edges, steps).items():
            home.setdefault(f"{i}-{j}", []).append(reached)
    handoffs = evaluate_handoffs(env, act, edges, steps)
    return {"home": {k: float(np.mean(v)) for k, v in home.items()},
            "handoff": {f"{k}-{i}-{j}": None if r is None else float(r) for (k, i, j), r in handoffs.items()}}


def _chain_unit(unit: Unit, ctx: UnitContext) -> dict[str, Any]:
    curve = practice_chain(unit.method, n_states=unit.setting.params["n_states"], steps=SIZES[unit.preset].chain_steps,
                           seed=unit.seed)
    return {"metrics": {"final_entropy": float(curve[-1])}, "curves": {"entropy": np.round(curve, 6).tolist()}}


def _ideal_unit(unit: Unit, ctx: UnitContext) -> dict[str, Any]:
    from core.highlevel_bc import DEFAULT_WINDOW

    sizes, k = SIZES[unit.preset], unit.setting.params["n_elements"]
    play = toggle_play(k, sizes.ideal_toggles, unit.seed)
    planner = ideal_planner(unit.method, play, 2 ** k, unit.seed, DEFAULT_WINDOW)
    success, length = evaluate_ideal(planner, 2 ** k, repeats=sizes.ideal_repeats)
    return {"metrics": {"success_rate": success, "path_length": length}, "curves": {}}


def _demos_unit(unit: Unit, ctx: UnitContext) -> dict[str, Any]:
    from app.assembly import demonstrations
    from core.graph import TaskGraph
    from core.presets import PRESETS

    _one_torch_thread()
    config = unit_config(unit)
    demos = demonstrations(config, PRESETS[config.preset], ctx.demo_cache)
    n_goals = config.n_goals
    counts = TaskGraph.from_demos(demos, n_goals).counts_matrix("demo")
    visits = np.bincount(np.asarray(demos.goal_sequence, np.int64), minlength=n_goals)
    return {"metrics": {"final_entropy": entropy_bits(visits)},
            "curves": {"counts": counts.tolist(), "visits": visits.tolist(), "elements": list(demos.elements),
                       "toggles": int(len(demos.seg_success)), "toggle_success": float(np.mean(demos.seg_success)),
                       "steps": len(demos)}}
