"""The low level learns: the `quick` preset's learner (IQL), pretrained on a little scripted play of one
element (the slider), toggles it from a reset, which the same network untrained does not. Fails if a
change to the agents, the replay buffer, the relabelling or the demonstrator stops the policy from
learning — the TD loss alone cannot show that. Sizes: the smallest at which all of seeds 0, 1 and 2
cleared the bound with margin (docs/agents.md, "Learning test"): 40 play toggles, (128, 128) networks,
batch 256, 6,000 updates (4,500 left two seeds exactly at the bound)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from core.agents import make_learner
from core.agents.actor_critic import ActorCritic
from core.evaluation import evaluate_edges
from core.presets import PRESETS
from core.relabel import relabel_demonstrations
from core.replay import ReplayBuffer
from sim.demos import generate_demos
from sim.env import make_env

SEED, TOGGLES, UPDATES, BATCH, TRIALS = 2, 40, 6_000, 256, 3
QUICK = PRESETS["quick"]
# the default learner with its rule and inputs (the hand-to-handle features) as quick has them, at test sizes
CONFIG = replace(getattr(QUICK, QUICK.learner), actor_hidden=(128, 128), critic_hidden=(128, 128), actor_ema=0.99)
T = 200  # the practice episode limit


def single_toggle_success(env, agent: ActorCritic) -> float:
    """Share of TRIALS × {open, close} tries, each from a reset into the start state (its own arm
    noise), in which the deterministic policy reaches the commanded state within T steps."""
    act = lambda x: agent.act(x, deterministic=True)  # noqa: E731
    tries = [evaluate_edges(env, act, [(0, 1), (1, 0)], T) for _ in range(TRIALS)]
    return float(np.mean([ok for t in tries for ok in t.values()]))


def test_the_default_learners_pretraining_learns_to_toggle_the_slider():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        demos = generate_demos(("slider",), TOGGLES, SEED)
        env = make_env(("slider",), seed=SEED + 1)
        ts = env.task_space
        torch.manual_seed(SEED)
        agent = make_learner(QUICK.learner, ts.dim + ts.goal_dim, env.action_space.shape[0], CONFIG,
                             hand_handles=ts.hand_handles)
        agent.reseed(SEED)
        data = relabel_demonstrations(demos, ts.encode_goal)
        agent.set_obs_normalization(data["obs"])
        replay = ReplayBuffer(ts.dim + ts.goal_dim, env.action_space.shape[0], len(data["obs"]))
        replay.add(**data)
        untrained = single_toggle_success(env, agent)
        rng = np.random.default_rng(SEED)
        for _ in range(UPDATES):
            agent.update(replay.sample(BATCH, rng))
        trained = single_toggle_success(env, agent)
    finally:
        torch.set_num_threads(threads)
    # measured (seeds 0, 1, 2): untrained 0.0, 0.0, 0.0; trained 0.50, 0.50, 1.00 (of 6 tries each); at 4,500
    # updates 0.33, 0.33, 1.00
    assert untrained <= 1 / 6 and trained >= 1 / 3, (untrained, trained)
