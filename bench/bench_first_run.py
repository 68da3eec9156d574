"""A first `quick` run on two elements from an empty cache, serial against parallel, phase by phase →
results/first_run.json.

    .venv/bin/python bench/bench_first_run.py timing [--seed 0]         # both runs, one after the other
    .venv/bin/python bench/bench_first_run.py learning --seeds 1,2      # parallel runs' success, more seeds
    .venv/bin/python bench/bench_first_run.py actor-rate                # the paced robot with and without learning

Each run is the adoption suite's two-element `iql_practice` unit (quick, slider and cabinet, a reset every
10, 200 episodes, 4 evaluation passes) made as a new operator's first run makes it: in a process of its
own with an empty cache, so it plays, pretrains, practises and evaluates. Serial is `cores=1` (every phase
on one core, the paper's loop); parallel is `cores=2` (app.assembly.build_loop: play on two processes,
practice as an actor beside its learner; pretraining on one thread in both). Both play the preset's 8 shards,
so they learn from the same demonstrations (tests/test_sim_demos.py).

Beside each phase its limit on this machine, measured in the same invocation: play and practice by
their `mj_step`s (40 a control step) at the raw rate over the cores they had, pretraining by its updates
at the update rate of one thread alone; and that rate on two threads, the 1-vs-2 measurement.

`learning` pairs each seed's parallel run, task by task, with that seed's serial unit of the adoption
suite (results/adoption/units, one continuous stream of play): the speed may cost no learning.
`actor-rate` serves the kitchen paced at its control rate (12.5 Hz, as a robot) and practises it for a
few episodes serially, split, and with learning off: a robot must not wait on the learner.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from served import ROBOT_TOKEN, ROOT, served_robot  # noqa: E402

OUT = ROOT / "results" / "first_run.json"
UNITS = ROOT / "results" / "adoption" / "units"
RUN = dict(preset="quick", elements=["slider", "cabinet"], reset_every=10, episodes=200, eval_trials=4)


def one_run(cores: int, seed: int, cache: Path) -> dict[str, Any]:
    """A first run in this process (the `one` mode): its phases' wall times, work and outcome."""
    import torch

    from app.assembly import build_loop
    from core.config import RunConfig
    from core.events import Evaluated, Finished, Pretrained
    from core.practice import ImmediateResetGate

    torch.set_num_threads(1)
    evaluating, evaluate_s = [0.0], [0.0]

    def progress(stage: str, done: int, total: int) -> None:
        if stage == "evaluate" and done == 0:
            evaluating[0] = time.monotonic()
        elif stage == "evaluate" and done == total:
            evaluate_s[0] += time.monotonic() - evaluating[0]

    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="dbap-first-run-") as work:
        loop = build_loop(RunConfig(**RUN, seed=seed), Path(work), ImmediateResetGate(), cache_dir=cache,
                          on_progress=progress, cores=cores)
        play_s = time.monotonic() - start
        play_steps = int(loop.replay.offline[:len(loop.replay)].sum())
        for event in loop.run():
            if isinstance(event, Pretrained):
                pretrain_s = event.wall_s
            elif isinstance(event, Evaluated):
                last = event
            elif isinstance(event, Finished):
                summary = event.summary
    total_s = time.monotonic() - start
    return {"cores": cores, "seed": seed, "total_s": round(total_s, 1),
            "phases_s": {"play": round(play_s, 1), "pretrain": round(pretrain_s, 1),
                         "practice": round(total_s - play_s - pretrain_s - evaluate_s[0], 1),
                         "evaluate": round(evaluate_s[0], 1)},
            "play_steps": play_steps, "practice_env_steps": summary["env_steps"], "updates": summary["updates"],
            "pretrain_updates": loop.settings.pretrain_steps, "actor_waited_s": round(summary["actor_waited_s"], 1),
            "success_rate": summary["success_rate"], "path_length": summary["path_length"],
            "outcomes": {"successes": sum(t.success for t in last.tasks), "tasks": len(last.tasks),
                         "per_task": [int(t.success) for t in last.tasks]}}


def run_in_process_of_its_own(cores: int, seed: int, cache: Path) -> dict[str, Any]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, __file__, "one", "--cores", str(cores), "--seed", str(seed),
                          "--cache", str(cache)], cwd=ROOT, env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def mj_step_s() -> float:
    """Seconds of one raw mj_step of the two-element kitchen on one core."""
    import mujoco

    from sim.env import make_env

    env = make_env(RUN["elements"], seed=0)
    for _ in range(200):
        mujoco.mj_step(env.model, env.data)
    start, n = time.perf_counter(), 4000
    for _ in range(n):
        mujoco.mj_step(env.model, env.data)
    return (time.perf_counter() - start) / n


def update_rates(cache: Path) -> dict[str, float]:
    """Pretraining updates a second on 1 and on 2 torch threads, on the run's demonstrations alone."""
    import torch

    from app.assembly import build_loop
    from core.config import RunConfig
    from core.practice import ImmediateResetGate

    with tempfile.TemporaryDirectory() as work:
        loop = build_loop(RunConfig(**RUN, seed=0), Path(work), ImmediateResetGate(), cache_dir=cache)
        rates = {}
        for threads in (1, 2, 1, 2):
            torch.set_num_threads(threads)
            for _ in range(20):
                loop._update()
            start = time.perf_counter()
            for _ in range(300):
                loop._update()
            rates[f"{threads}_thread"] = max(rates.get(f"{threads}_thread", 0.0), 300 / (time.perf_counter() - start))
        torch.set_num_threads(1)
    return {k: round(v, 1) for k, v in rates.items()}


def limits(run: dict[str, Any], step_s: float, updates_per_s: float) -> dict[str, float]:
    """The least each phase could take on the cores it had: physics at the raw mj_step rate, updates at
    one thread's rate (practice: the larger of its steps and its updates when split, their sum when not)."""
    cores = run["cores"]
    play = run["play_steps"] * 40 * step_s / cores
    steps = run["practice_env_steps"] * 40 * step_s
    practice_updates = (run["updates"] - run["pretrain_updates"]) / updates_per_s
    return {"play": round(play, 1), "pretrain": round(run["pretrain_updates"] / updates_per_s, 1),
            "practice": round(max(steps, practice_updates) if cores > 1 else steps + practice_updates, 1)}


def timing(args: argparse.Namespace) -> dict[str, Any]:
    runs = {}
    for name, cores in (("serial", 1), ("parallel", 2)):
        with tempfile.TemporaryDirectory(prefix="dbap-first-cache-") as cache:
            print(f"{name}: a first run on {cores} core(s) from an empty cache ...", flush=True)
            runs[name] = run_in_process_of_its_own(cores, args.seed, Path(cache))
            if name == "parallel":
                rates = update_rates(Path(cache))
        print(json.dumps(runs[name]["phases_s"]), runs[name]["total_s"], "s", flush=True)
    step_s = mj_step_s()
    for run in runs.values():
        run["limits_s"] = limits(run, step_s, rates["1_thread"])
    return {"runs": runs, "parallel_over_serial": round(runs["parallel"]["total_s"] / runs["serial"]["total_s"], 3),
            "mj_step_ms": round(step_s * 1e3, 4), "pretrain_updates_per_s": rates,
            "load_average_after": [round(x, 2) for x in os.getloadavg()]}


def learning(args: argparse.Namespace, document: dict[str, Any]) -> dict[str, Any]:
    from app.reproduce.report import paired_difference, pooled_success

    parallel = {r["seed"]: r for r in document.get("learning", {}).get("parallel", [])}
    if "timing" in document:
        timed = document["timing"]["runs"]["parallel"]
        parallel.setdefault(timed["seed"], timed)
    for seed in (int(s) for s in args.seeds.split(",") if s.strip()):
        with tempfile.TemporaryDirectory(prefix="dbap-first-cache-") as cache:
            print(f"parallel first run, seed {seed} ...", flush=True)
            parallel[seed] = run_in_process_of_its_own(2, seed, Path(cache))
    rows = [parallel[s] for s in sorted(parallel)]
    serial = []
    for row in rows:
        unit = json.loads((UNITS / f"quick-iql_practice-seed{row['seed']}.json").read_text())
        serial.append({"seed": row["seed"], "commit": unit["commit"], "success_rate": unit["metrics"]["success_rate"],
                       "path_length": unit["metrics"]["path_length"], "outcomes": unit["outcomes"]})
    return {"parallel": rows, "serial_units": serial, "parallel_pooled": pooled_success(rows),
            "serial_pooled": pooled_success(serial), "parallel_minus_serial": paired_difference(rows, serial)}


def actor_rate(args: argparse.Namespace) -> dict[str, Any]:
    """Env steps a second during practice on the paced kitchen robot: serial with learning, split with
    learning, and with learning off. The one-stream play and its pretrained policy from var/cache."""
    import torch

    import core.presets as presets
    from app.assembly import build_loop
    from app.robot.target import RobotTarget
    from core.config import RunConfig
    from core.events import EpisodeEnded
    from core.practice import ImmediateResetGate

    torch.set_num_threads(1)
    presets.PRESETS["quick"] = replace(presets.QUICK, play_shards=1)  # the play var/cache already holds
    rates = {}
    for name, cores, learn in (("serial", 1, True), ("split", 2, True), ("learning_off", 1, False)):
        with served_robot("--sim", "kitchen", "--elements", "slider,cabinet", "--realtime") as address, \
                tempfile.TemporaryDirectory() as work:
            config = RunConfig(**{**RUN, "episodes": args.episodes}, seed=0, robot="kitchen", auto_setup=True)
            loop = build_loop(config, Path(work), ImmediateResetGate(), cache_dir=ROOT / "var" / "cache",
                              robot=RobotTarget("kitchen", address, ROBOT_TOKEN), setup_gate=ImmediateResetGate(),
                              cores=cores)
            loop.settings = replace(loop.settings, practice_updates=learn, actor_learner=cores > 1)
            loop.pretrain()
            ends = []
            for event in loop.run():
                if isinstance(event, EpisodeEnded):
                    ends.append((event.env_steps, event.wall_s))
                    if event.episode == args.episodes:
                        loop.request_stop()
            loop.env.close()
        (s0, t0), (s1, t1) = ends[0], ends[-1]
        rates[name] = round((s1 - s0) / (t1 - t0), 2)
        print(name, rates[name], "steps/s", flush=True)
    return {"steps_per_s": rates, "episodes": args.episodes, "control_rate_hz": 12.5,
            "split_over_learning_off": round(rates["split"] / rates["learning_off"], 3),
            "serial_over_learning_off": round(rates["serial"] / rates["learning_off"], 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    one = sub.add_parser("one", help="one first run in this process; its JSON on stdout")
    one.add_argument("--cores", type=int, required=True)
    one.add_argument("--seed", type=int, default=0)
    one.add_argument("--cache", type=Path, required=True)
    sub.add_parser("timing", help="serial and parallel first runs, one after the other").add_argument(
        "--seed", type=int, default=0)
    learn = sub.add_parser("learning", help="parallel first runs of more seeds, paired with the adoption units")
    learn.add_argument("--seeds", default="1,2")
    sub.add_parser("actor-rate", help="the paced robot's steps/s, serial, split, learning off").add_argument(
        "--episodes", type=int, default=6)
    args = parser.parse_args()
    if args.mode == "one":
        print(json.dumps(one_run(args.cores, args.seed, args.cache)))
        return
    from app.reproduce.provenance import code_commit, made_at

    document = json.loads(OUT.read_text()) if OUT.exists() else {}
    part = {"timing": lambda: timing(args), "learning": lambda: learning(args, document),
            "actor-rate": lambda: actor_rate(args)}[args.mode]()
    document[args.mode.replace("-", "_")] = {**part, "commit": code_commit(), "made_at": made_at(),
                                            "command": " ".join(["python bench/bench_first_run.py", *sys.argv[1:]])}
    # the file's age for `dbap reproduce --check`: every part's commit
    parts = [v for v in document.values() if isinstance(v, dict) and "commit" in v]
    document["commit"], document["made_at"] = code_commit(), made_at()
    document["unit_commits"] = {c: sum(v["commit"] == c for v in parts) for c in {v["commit"] for v in parts}}
    OUT.write_text(json.dumps(document, indent=2) + "\n")
    print(json.dumps(part, indent=2))
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
