"""Dependency-order dispatch against phases, on the job graph of sim2's four practising baselines at
seeds 0-2 with nothing cached.

    .venv/bin/python bench/bench_dispatch.py [--workers 2] [--seconds-per-minute 0.2]

Each job sleeps for its measured duration, scaled (a minute of the real run = `--seconds-per-minute`):
play 10 min a seed, IQL pretraining 25 / 26 / 23 min (seeds 0 / 1 / 2), and each unit its own
`wall_s` from results/sim2/units. `no_pretrain` waits on its seed's play only; the other units wait
on their seed's pretraining too. "phases" dispatches all play, then all pretraining, then all units,
each phase in a pool of its own (the runner's earlier layout); "dependency order" dispatches the one
job list (app.reproduce.dispatch). Both run in the same invocation, on the same worker count, so the
ratio does not depend on the machine's load; sleeping jobs need no CPU, so it measures the schedule
only, not contention between real units.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from app.reproduce.dispatch import Job, dispatch

UNITS = Path(__file__).resolve().parent.parent / "results" / "sim2" / "units"
PLAY_MIN = 10.0
PRETRAINING_MIN = {0: 25.0, 1: 26.0, 2: 23.0}
BASELINES = ("no_pretrain", "random", "bc_task_selection", "reset_controller")


def sleep(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def job_graph(scale: float) -> list[Job]:
    """Play, pretraining and units in the runner's order, with their dependencies."""
    play = [Job(("play", s), sleep, (PLAY_MIN * scale,)) for s in PRETRAINING_MIN]
    pretraining = [Job(("pretraining", s), sleep, (m * scale,), after=(("play", s),))
                   for s, m in PRETRAINING_MIN.items()]
    units = []
    for method in BASELINES:
        for seed in PRETRAINING_MIN:
            wall_min = json.loads((UNITS / f"quick-{method}-seed{seed}.json").read_text())["wall_s"] / 60
            after = (("play", seed),) + (() if method == "no_pretrain" else (("pretraining", seed),))
            units.append(Job(("unit", method, seed), sleep, (wall_min * scale,), after=after))
    return play + pretraining + units


def timed(phases: list[list[Job]], workers: int) -> float:
    t0 = time.monotonic()
    for jobs in phases:
        for _ in dispatch(jobs, workers):
            pass
    return time.monotonic() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seconds-per-minute", type=float, default=0.2)
    args = parser.parse_args()
    jobs = job_graph(args.seconds_per_minute)
    # in phases a job's dependencies are all in earlier phases, so it waits on none within its own
    by_phase = [[Job(j.name, j.fn, j.args) for j in jobs if j.name[0] == kind]
                for kind in ("play", "pretraining", "unit")]
    phased = timed(by_phase, args.workers)
    ordered = timed([jobs], args.workers)
    real = 1 / args.seconds_per_minute  # minutes of the real run per second here
    print(f"{len(jobs)} jobs on {args.workers} workers: phases {phased:.1f} s (≈ {phased * real:.0f} min of the "
          f"real run), dependency order {ordered:.1f} s (≈ {ordered * real:.0f} min); "
f"dependency order / phases = {ordered / phased:.2f}")


if __name__ == "__main__":
    main()
