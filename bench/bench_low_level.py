"""Does the low level learn the demonstrated skills? Offline BC / AWAC on scripted demos, with the
single-toggle edge check (core.evaluation.evaluate_edges) over training.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_low_level.py --agent awac --steps 4000 --batch 256 \
        [--demos var/cache/demos-slider-cabinet-seed0-n300.npz | --elements slider,cabinet --toggles 300] \
        [--no-normalize] [--proximity-scale M] [--evals 4] [--preset quick] [--json]

For every demonstrated edge i → j of the task graph, --trials times: the sim is reset to goal state i
(arm at home, its reset noise differs per try), goal j is commanded once, and the deterministic policy runs for at most T = 200 steps (stopping when
j is reached). Printed every steps/evals updates: updates, wall seconds, losses, edges reached (mean over tries) /
total, the long-horizon success rate and path length (core.evaluation.evaluate_long_horizon, --trials
times over the 2^k inverted-goal tasks on the demos' task graph), and per edge the number of tries that reached it.
Sizes, learning rates and β come from the preset (core.presets); --batch and --steps override it.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from core.agents import AWAC, BC
from core.evaluation import evaluate_edges, evaluate_long_horizon, summarize
from core.graph import TaskGraph
from core.presets import PRESETS
from core.relabel import relabel_demonstrations
from core.replay import ReplayBuffer
from sim.dataset import Demonstrations
from sim.demos import generate_demos
from sim.env import make_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", choices=("bc", "awac"), default="awac")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="quick")
    ap.add_argument("--demos", type=Path, help="a demos .npz; else generated from --elements/--toggles/--seed")
    ap.add_argument("--elements", default="slider,cabinet")
    ap.add_argument("--toggles", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, help="updates (default: the preset's pretraining steps)")
    ap.add_argument("--batch", type=int, help="batch size (default: the preset's)")
    ap.add_argument("--evals", type=int, default=4, help="edge checks spread over training")
    ap.add_argument("--trials", type=int, default=2, help="tries per edge per check (the arm's reset noise differs)")
    ap.add_argument("--no-normalize", action="store_true", help="skip the input normalization (the old behaviour)")
    ap.add_argument("--proximity-scale", type=float,
                    help="hand-to-handle features at this length scale, m (default: the preset's; 0: off)")
    ap.add_argument("--json", action="store_true", help="print one JSON line per check")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    preset = PRESETS[args.preset]
    steps = args.steps or (preset.bc_steps if args.agent == "bc" else preset.pretrain_steps)
    batch = args.batch or preset.batch_size

    demos = (Demonstrations.load(args.demos) if args.demos
             else generate_demos(args.elements, args.toggles, args.seed))
    env = make_env(tuple(demos.elements), seed=args.seed + 1)
    ts = env.task_space
    graph = TaskGraph.from_demos(demos, ts.n_goals)
    edges = [(e["source"], e["target"]) for e in graph.edges() if e["demo_count"]]
    obs_dim, act_dim = ts.dim + ts.goal_dim, env.action_space.shape[0]
    config = preset.bc if args.agent == "bc" else preset.awac
    if args.proximity_scale is not None:
        config = replace(config, proximity_scale=args.proximity_scale)
    agent = (BC if args.agent == "bc" else AWAC)(obs_dim, act_dim, config, hand_handles=ts.hand_handles)
    data = relabel_demonstrations(demos, ts.encode_goal, keep_failed=args.agent == "awac")
    replay = ReplayBuffer(obs_dim, act_dim, max(len(data["obs"]), 1))
    replay.add(**data)
    if not args.no_normalize:
        agent.set_obs_normalization(data["obs"])

    rng = np.random.default_rng(args.seed)
    every = max(1, steps // args.evals)
    t0 = time.monotonic()
    for i in range(1, steps + 1):
        losses = agent.update(replay.sample(batch, rng))
        if i % every == 0 or i == steps:
            policy = lambda x: agent.act(x, deterministic=True)  # noqa: E731
            tries = [evaluate_edges(env, policy, edges, preset.max_episode_steps) for _ in range(args.trials)]
            res = {e: sum(t[e] for t in tries) for e in edges}
            success, path_length = summarize([task for _ in range(args.trials) for task in evaluate_long_horizon(
                env, policy, graph, preset.max_episode_steps, preset.max_high_level_steps)])
            row = {"agent": args.agent, "normalize": not args.no_normalize, "batch": batch, "updates": i,
                   "proximity_scale": config.proximity_scale,
                   "wall_s": round(time.monotonic() - t0), "losses": {k: round(v, 3) for k, v in losses.items()},
                   "edges_ok": round(sum(res.values()) / args.trials, 2), "edges": len(res), "trials": args.trials,
                   "long_horizon_success": round(success, 3), "path_length": round(path_length, 2),
                   "per_edge": {f"{a}->{b}": n for (a, b), n in res.items()}}
            print(json.dumps(row) if args.json else
                  f"{args.agent} updates {i:6d} {row['wall_s']:5d}s edges {row['edges_ok']}/{row['edges']} "
                  f"long-horizon {success:.2f} / {path_length:.2f} {row['per_edge']} {row['losses']}", flush=True)


if __name__ == "__main__":
    main()
