"""Dependency-order dispatch against phases, on the job graph of sim2's four practising baselines at
seeds 0-2 with nothing cached.

    .venv/bin/python bench/bench_dispatch.py [--workers 2] [--seconds-per-minute 0.1]

Each job sleeps for its measured duration, scaled (a minute of the real run = `--seconds-per-minute`):
play 10 min a seed, IQL pretraining 25 / 26 / 23 min (seeds 0 / 1 / 2), and each unit its own
`wall_s` from results/sim2/units. `no_pretrain` waits on its seed's play only; the other units wait
on their seed's pretraining too. "phases" dispatches all play, then all pretraining, then all units,
each phase in a pool of its own (the runner's earlier layout); "dependency order" dispatches the one
job list (app.reproduce.dispatch). Each schedule is timed at the scale and at twice it, and the
difference is its time: a pool's spawned workers take seconds to start (three pools for phases, one
for dependency order), which a real run's minutes-long jobs make negligible but a scaled one would
not. Both run in the same invocation on the same worker count; sleeping jobs need no CPU, so it
measures the schedule only, not contention between real units.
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


def schedule_minutes(jobs: list[Job], scale: float, workers: int, phased: bool) -> float:
    """Minutes of the real run the schedule takes: timed at `scale` and at twice it, so the fixed cost
    of starting each pool's spawned workers (seconds, against minutes in a real run) drops out."""
    times = []
    for factor in (1, 2):
        scaled = [Job(j.name, j.fn, (j.args[0] * factor,), () if phased else j.after) for j in jobs]
        # in phases a job's dependencies are all in earlier phases, so it waits on none within its own
        phases = [[j for j in scaled if j.name[0] == kind] for kind in ("play", "pretraining", "unit")]
        times.append(timed(phases if phased else [scaled], workers))
    return (times[1] - times[0]) / scale


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seconds-per-minute", type=float, default=0.1)
    args = parser.parse_args()
    jobs = job_graph(args.seconds_per_minute)
    phased = schedule_minutes(jobs, args.seconds_per_minute, args.workers, phased=True)
    ordered = schedule_minutes(jobs, args.seconds_per_minute, args.workers, phased=False)
    print(f"{len(jobs)} jobs on {args.workers} workers: phases {phased:.0f} min of the real run, dependency "
          f"order {ordered:.0f} min; dependency order / phases = {ordered / phased:.2f}")


if __name__ == "__main__":
    main()
