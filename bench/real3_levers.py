"""One lever of the three-element kitchen, measured: the `quick` preset with other play or pretraining
sizes, on slider, cabinet and knob with a human reset every 50 episodes, 3 passes over the 8 tasks per
evaluation. Prints and appends one JSON line per phase to OUT/log.jsonl: the play's size, the
evaluation after pretraining (with the tasks that failed and how often), practice progress every 25
episodes, every evaluation and the per-task practice counts.

    OMP_NUM_THREADS=1 python bench/real3_levers.py --seed 0 --toggles 4500 --pretrain 60000 \\
        --episodes 150 --out var/exp/r3-s0

It goes through `app.assembly.build_loop` like `dbap practice`; the variant preset is registered under
the name `quick`, so its play and pretrained policy are cached under their own keys (toggles and
updates are part of them) and a later run of the same variant reuses them.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import torch

import core.presets as presets
from app.assembly import build_loop
from core.config import RunConfig
from core.events import EpisodeEnded, Evaluated


class AutoReset:
    """Acknowledges every reset at once (the simulation resets itself)."""

    def wait(self, request) -> bool:
        return True


def failed_tasks(event: Evaluated) -> dict[str, int]:
    fails: dict[str, int] = {}
    for task in event.tasks:
        if not task.success:
            fails[f"{task.start}->{task.goal}"] = fails.get(f"{task.start}->{task.goal}", 0) + 1
    return fails


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--toggles", type=int, default=presets.QUICK.demo_toggles, help="scripted play toggles")
    parser.add_argument("--pretrain", type=int, default=presets.QUICK.pretrain_steps, help="AWAC pretraining updates")
    parser.add_argument("--episodes", type=int, default=150, help="practice episodes (a reset every 50)")
    parser.add_argument("--eval-every", type=int, default=50)
    parser.add_argument("--capacity", type=int, default=1_000_000, help="replay capacity (4,500 toggles are ≈ 510k steps)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    presets.PRESETS["quick"] = replace(presets.QUICK, demo_toggles=args.toggles, pretrain_steps=args.pretrain,
                                       eval_every=args.eval_every, checkpoint_every=0, replay_capacity=args.capacity)
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    with (args.out / "log.jsonl").open("a") as log:
        def emit(record: dict) -> None:
            record["t"] = round(time.monotonic() - started, 1)
            log.write(json.dumps(record) + "\n")
            log.flush()
            print(record, flush=True)

        config = RunConfig(elements=["slider", "cabinet", "knob"], reset_every=50, episodes=args.episodes,
                           seed=args.seed, preset="quick", eval_trials=3, checkpoint_every=0)
        def progress(phase: str, done: int, total: int) -> None:  # every 5 % of play and pretraining
            if done % max(1, total // 20) == 0:
                emit({"phase": phase, "done": done, "total": total})

        loop = build_loop(config, args.out / "work", AutoReset(), on_progress=progress)
        emit({"demos_transitions": len(loop.replay), "edges": int((loop.graph.adjacency > 0).sum())})
        reached = 0
        for event in loop.run():
            if isinstance(event, EpisodeEnded):
                reached += event.reached
                if event.episode % 25 == 0:
                    emit({"episode": event.episode, "reached": reached, "entropy": event.entropy})
            elif isinstance(event, Evaluated):
                emit({"eval": event.episode, "success": event.success_rate, "path": event.path_length,
                      "fails": failed_tasks(event)})
        emit({"done": True, "practice_tasks": loop.practice_tasks()})


if __name__ == "__main__":
    main()
