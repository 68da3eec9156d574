"""One lever of the three-element kitchen, measured: the `quick` preset with other play or pretraining
sizes, on slider, cabinet and knob (`--elements`) with a human reset every 50 episodes (`--reset-every`),
3 passes over the 8 tasks per evaluation. Prints and appends one JSON line per phase to OUT/log.jsonl:
the play's size, the evaluation after pretraining (with the tasks that failed and how often), practice
progress every 25 episodes, every evaluation and the per-task practice counts.

    OMP_NUM_THREADS=1 python bench/real3_levers.py --seed 0 --toggles 4500 --pretrain 60000 \\
        --episodes 150 --arm-home after_failure --out var/exp/r3-s0

`--offline-updates N` runs the offline-RL control instead of practice: the same pretrained policy, N
more updates on the play alone (150 episodes × T × updates per step = 15,000 for the line above).

A lever screen (the first-try levers of docs/design.md) adds `--layer-norm` (LayerNorm in the learner's
critics), `--anchor λ` (IQL's pull toward the pretrained policy in practice, RunConfig.anchor_weight),
`--practice-beta β` (IQL's β in practice, IQLConfig.online_temperature), `--skills` (every toggle from
home and every hand-off, app.reproduce.units.skill_check, after pretraining and at the end) and
`--final-passes N`: the final policy evaluated N passes with the mean action on every retry and N passes
with a sampled one (RunConfig.retry_action), each with its first-try success (core.evaluation.first_tries)
and its outcomes task by task, to pair. `--play-shards 1` plays one stream
(the cache of the suites' earlier play):

    OMP_NUM_THREADS=1 python bench/real3_levers.py --seed 2 --episodes 200 --arm-home after_failure \
        --play-shards 1 --eval-trials 4 --skills --final-passes 12 [--layer-norm] --out var/exp/ln-s2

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
from typing import get_args

import numpy as np
import torch

import core.presets as presets
from app.assembly import build_loop
from core.config import PracticeDensity, RunConfig
from app.reproduce.units import skill_check
from core.evaluation import first_tries
from core.events import EpisodeEnded, Evaluated, Pretrained
from core.practice import PracticeLoop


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


def evaluation_record(event: Evaluated) -> dict:
    made, tries = first_tries(event.tasks)
    return {"success": event.success_rate, "path": event.path_length, "first_try": round(made / max(tries, 1), 4),
            "first_tries": tries, "fails": failed_tasks(event)}


def final_passes(loop, passes: int) -> dict:
    """The final policy, `passes` passes with each retry action, its outcomes in task order to pair."""
    records = {}
    for retry in ("mean", "sampled"):
        loop.settings = replace(loop.settings, eval_trials=passes, retry_action=retry)
        event = loop.evaluate()
        records[retry] = {**evaluation_record(event), "outcomes": [int(t.success) for t in event.tasks]}
    return records


def reseed_practice(loop: PracticeLoop, seed: int, replicate: int) -> None:
    """Give practice other random streams than the run's seed gives it (PracticeLoop.pretrain reseeds
    them for practice alone, so the pretrained policy is the same one)."""
    loop.rng = np.random.default_rng([seed, 1, replicate])
    loop.agent.reseed(seed + 1 + 1_000 * replicate)
    if hasattr(loop.selector, "rng"):
        loop.selector.rng = np.random.default_rng([seed, replicate])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--toggles", type=int, default=None, help="scripted play toggles (default: the preset's for "
                                                                   "the elements, Preset.play_toggles)")
    parser.add_argument("--pretrain", type=int, default=presets.QUICK.pretrain_steps, help="AWAC pretraining updates")
    parser.add_argument("--episodes", type=int, default=150, help="practice episodes")
    parser.add_argument("--reset-every", type=int, default=50, help="episodes between human resets")
    parser.add_argument("--eval-every", type=int, default=50)
    parser.add_argument("--capacity", type=int, default=1_000_000, help="replay capacity (4,500 toggles are ≈ 510k steps)")
    parser.add_argument("--arm-home", choices=["never", "after_failure", "always"], default="never",
                        help="RunConfig.arm_home: after which episodes and sub-goals the arm is driven home")
    parser.add_argument("--offline-updates", type=int, default=0, help="the offline-RL control instead of practice")
    parser.add_argument("--elements", default="slider,cabinet,knob", help="the kitchen's elements, in bit order")
    parser.add_argument("--cores", type=int, default=1, help="play on this many processes, updates split over two "
                                                             "(app.assembly.build_loop)")
    parser.add_argument("--play-shards", type=int, default=presets.QUICK.play_shards, help="play streams (1: one)")
    parser.add_argument("--layer-norm", action="store_true", help="LayerNorm in the learner's critics")
    parser.add_argument("--anchor", type=float, default=0.0, help="RunConfig.anchor_weight: the practice actor's "
                                                                     "pull toward the pretrained policy")
    parser.add_argument("--practice-beta", type=float, default=None, help="IQLConfig.online_temperature: β of "
                                                                           "practice updates (0.5: pretraining's)")
    parser.add_argument("--practice-density", choices=get_args(PracticeDensity), default="goals",
                        help="RunConfig.practice_density: what graph search makes uniform")
    parser.add_argument("--patience", type=int, default=0, help="RunConfig.patience: failed commands in a row of "
                                                                "one first step before graph search tries another")
    parser.add_argument("--eval-trials", type=int, default=3, help="passes over the 8 tasks per evaluation")
    parser.add_argument("--skills", action="store_true", help="toggles from home and hand-offs after pretraining "
                                                              "and at the end")
    parser.add_argument("--final-passes", type=int, default=0, help="evaluate the final policy this many passes "
                                                                    "with a mean and with a sampled retry")
    parser.add_argument("--practice-seed", type=int, default=0,
                        help="K > 0: practice from the same pretrained policy with other draws (replay batches, "
                             "sampled actions, the selector's ties), a replicate of the run K = 0 makes; the run-to-"
                             "run spread a lever's per-seed difference has to clear")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    learner = presets.QUICK.learner
    elements = args.elements.split(",")
    scale = presets.QUICK.play_toggles(len(elements)) // presets.QUICK.demo_toggles
    if args.toggles is not None and args.toggles % scale:
        parser.error(f"--toggles: {len(elements)} elements play a multiple of {scale} toggles (Preset.play_toggles)")
    toggles = presets.QUICK.demo_toggles if args.toggles is None else args.toggles // scale
    presets.PRESETS["quick"] = replace(presets.QUICK, demo_toggles=toggles, pretrain_steps=args.pretrain,
                                       eval_every=args.eval_every, checkpoint_every=0, replay_capacity=args.capacity,
                                       play_shards=args.play_shards,
                                       **{learner: replace(getattr(presets.QUICK, learner),
                                                           critic_layer_norm=args.layer_norm,
                                                           **({"online_temperature": args.practice_beta}
                                                              if args.practice_beta is not None else {}))})
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    with (args.out / "log.jsonl").open("a") as log:
        def emit(record: dict) -> None:
            record["t"] = round(time.monotonic() - started, 1)
            log.write(json.dumps(record) + "\n")
            log.flush()
            print(record, flush=True)

        config = RunConfig(elements=elements, reset_every=args.reset_every, episodes=args.episodes,
                           seed=args.seed, preset="quick", eval_trials=args.eval_trials, checkpoint_every=0,
                           arm_home=args.arm_home, practice=not args.offline_updates,
                           anchor_weight=args.anchor or None, practice_density=args.practice_density,
                           patience=args.patience,
                           offline_updates=args.offline_updates)
        def progress(phase: str, done: int, total: int) -> None:  # every 5 % of play and pretraining
            if done % max(1, total // 20) == 0:
                emit({"phase": phase, "done": done, "total": total})

        loop = build_loop(config, args.out / "work", AutoReset(), on_progress=progress, cores=args.cores)
        emit({"demos_transitions": len(loop.replay), "edges": int((loop.graph.adjacency > 0).sum())})
        reached = 0
        for event in loop.run():
            if isinstance(event, Pretrained):
                if args.practice_seed:
                    reseed_practice(loop, args.seed, args.practice_seed)
                if args.skills:
                    emit({"skills": "pretrained", **skill_check(loop, config)})
            elif isinstance(event, EpisodeEnded):
                reached += event.reached
                if event.episode % 25 == 0:
                    emit({"episode": event.episode, "reached": reached, "entropy": event.entropy})
            elif isinstance(event, Evaluated):
                emit({"eval": event.episode, **evaluation_record(event)})
        if args.skills:
            emit({"skills": "final", **skill_check(loop, config)})
        if args.final_passes:
            emit({"final": final_passes(loop, args.final_passes)})
        emit({"done": True, "practice_tasks": loop.practice_tasks()})


if __name__ == "__main__":
    main()
