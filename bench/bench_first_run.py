"""A first `quick` run on two elements from an empty cache, serial against parallel, phase by phase →
results/first_run.json.

    .venv/bin/python bench/bench_first_run.py timing [--seed 0] [--order SPPS]   # serial and parallel runs
    .venv/bin/python bench/bench_first_run.py learning --seeds 1,2      # parallel against serial, per seed
    .venv/bin/python bench/bench_first_run.py actor-rate                # the paced robot with and without learning

Each run is the adoption suite's two-element `iql_practice` unit (quick, slider and cabinet, a reset every
10, 200 episodes, 4 evaluation passes) made as a new operator's first run makes it: in a process of its
own with an empty cache, so it plays, pretrains, practises and evaluates. Serial is `cores=1` (every phase
on one core, the paper's loop); parallel is `cores=2` (app.assembly.build_loop: play on two processes, every
update split over two, core/split_update.py; one torch thread a process in both). Both play the preset's 8
shards, so they learn from the same demonstrations (tests/test_sim_demos.py), and the split updates are the
serial ones bit for bit (tests/test_split_update.py): the two runs' outcomes are compared task by task.
The runs go in the order given (SPPS by default: serial, parallel, parallel, serial), so that a machine
whose speed drifts during the invocation weighs on both alike; the ratio is of their summed times.

Beside each phase its limit on this machine, measured in the same invocation: play and practice by
their `mj_step`s (40 a control step) at the raw rate over the cores they had, pretraining by its updates
at the update rate of one thread alone; and that rate on two threads (the 1-vs-2 measurement) and split
over two processes.

`learning` pairs each seed's parallel run, task by task, with a serial run of the same seed from the
parallel run's cached play and pretraining: the speed may cost no learning.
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
    """Pretraining updates a second on 1 and on 2 torch threads and split over two processes of one
    thread, on the run's demonstrations alone, each the best of two."""
    import torch

    from app.assembly import build_loop
    from core.config import RunConfig
    from core.practice import ImmediateResetGate

    with tempfile.TemporaryDirectory() as work:
        loop = build_loop(RunConfig(**RUN, seed=0), Path(work), ImmediateResetGate(), cache_dir=cache)
        rates = {}
        for name, threads in (("1_thread", 1), ("2_threads", 2), ("split", 1)) * 2:
            torch.set_num_threads(threads)
            loop.settings = replace(loop.settings, split_updates=name == "split")
            for _ in range(20):  # and the split's helper started
                loop._update()
            start = time.perf_counter()
            for _ in range(500):
                loop._update()
            rates[name] = max(rates.get(name, 0.0), 500 / (time.perf_counter() - start))
            loop._end_split(failed=False)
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
    runs: dict[str, list[dict[str, Any]]] = {"serial": [], "parallel": []}
    for letter in args.order:
        name, cores = {"S": ("serial", 1), "P": ("parallel", 2)}[letter]
        with tempfile.TemporaryDirectory(prefix="dbap-first-cache-") as cache:
            print(f"{name}: a first run on {cores} core(s) from an empty cache ...", flush=True)
            run = run_in_process_of_its_own(cores, args.seed, Path(cache))
            runs[name].append(run)
            if "rates" not in locals():
                rates = update_rates(Path(cache))
        print(json.dumps(run["phases_s"]), run["total_s"], "s", flush=True)
    step_s = mj_step_s()
    for run in (*runs["serial"], *runs["parallel"]):
        run["limits_s"] = limits(run, step_s, rates["1_thread"])
    total = {name: sum(r["total_s"] for r in rows) for name, rows in runs.items()}
    phases = {name: {p: round(sum(r["phases_s"][p] for r in rows) / len(rows), 1) for p in rows[0]["phases_s"]}
              for name, rows in runs.items()}
    outcomes = {run["outcomes"]["per_task"] == runs["serial"][0]["outcomes"]["per_task"]
                for run in (*runs["serial"], *runs["parallel"])}
    return {"order": args.order, "runs": runs, "mean_phases_s": phases,
            "parallel_over_serial": round(total["parallel"] / total["serial"] * len(runs["serial"]) / len(runs["parallel"]), 3),
            "same_outcomes_task_by_task": outcomes == {True},
            "mj_step_ms": round(step_s * 1e3, 4), "pretrain_updates_per_s": rates,
            "load_average_after": [round(x, 2) for x in os.getloadavg()]}


def learning(args: argparse.Namespace, document: dict[str, Any]) -> dict[str, Any]:
    """Per seed, a parallel first run from an empty cache, then a serial run from the play and the
    pretrained policy it cached (both the serial ones bit for bit: tests/test_sim_demos.py,
    tests/test_split_update.py), so the serial run's own part is practice and evaluation; paired task by
    task, with the timing's first serial and parallel runs where its seed is not among `--seeds`."""
    from app.reproduce.report import paired_difference, pooled_success

    parallel, serial = [], []
    timed = document.get("timing", {}).get("runs")
    if timed and timed["serial"][0]["seed"] not in {int(s) for s in args.seeds.split(",") if s.strip()}:
        parallel.append(timed["parallel"][0])
        serial.append(timed["serial"][0])
    for seed in (int(s) for s in args.seeds.split(",") if s.strip()):
        with tempfile.TemporaryDirectory(prefix="dbap-first-cache-") as cache:
            print(f"seed {seed}: a parallel first run, then a serial one from its cache ...", flush=True)
            parallel.append(run_in_process_of_its_own(2, seed, Path(cache)))
            serial.append(run_in_process_of_its_own(1, seed, Path(cache)))
        print(seed, parallel[-1]["success_rate"], serial[-1]["success_rate"], flush=True)
    return {"parallel": parallel, "serial": serial, "parallel_pooled": pooled_success(parallel),
            "serial_pooled": pooled_success(serial), "parallel_minus_serial": paired_difference(parallel, serial),
            "same_outcomes_task_by_task": all(p["outcomes"]["per_task"] == s["outcomes"]["per_task"]
                                              for p, s in zip(parallel, serial))}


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
    timed = sub.add_parser("timing", help="serial and parallel first runs, in the order given")
    timed.add_argument("--seed", type=int, default=0)
    timed.add_argument("--order", default="SPPS", help="S: a serial run, P: a parallel one, in this order")
    learn = sub.add_parser("learning", help="parallel first runs and serial runs from their caches, paired")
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
