"""Demonstration relabelling (paper, "Bootstrapping the low level"): the play data is one stream of
toggles; every transition is labelled with the goal state its segment ends in — the changepoint the
demonstrator marked — so the stream becomes goal-conditioned data π(a | s, g) can learn from.

Choices (the paper leaves them open):
- goal: `seg_target` of the transition's segment. For a successful segment that is the changepoint
  state marked at `seg_end - 1`; for a failed one it is the goal the demonstrator was aiming for.
- reward: `Demonstrations.rewards`, which the sim already computed for that segment's target goal.
- done: 1 only at the step the goal is reached, i.e. the last step of a successful segment (where the
  changepoint is marked). This is the same terminal the practice loop stores when an episode reaches
  its commanded goal, so demo and practice data mean the same thing by `done`.
- failed segments (the demonstrator aimed for a goal and missed): kept by default with their target
  goal, its reward and done = 0 everywhere. The reward labels are correct for that goal, so they are
  valid off-policy data for the critic, and AWAC's advantage weighting discounts the poor actions.
  `keep_failed=False` drops them — what behaviour cloning wants, since it copies every action it sees.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim.dataset import Demonstrations


def step_goals(demos: Demonstrations) -> np.ndarray:
    """Goal id per demo step: the target of the segment the step belongs to, shape (N,)."""
    n, s = len(demos), len(demos.seg_target)
    seg = np.asarray(demos.segment)
    if seg.shape != (n,) or (n and (seg.min() < 0 or seg.max() >= s)):
        raise ValueError(f"demonstrations: segment must be (N,) = ({n},) with indices in [0, {s}); "
                         f"got shape {seg.shape}" + (f", range [{seg.min()}, {seg.max()}]" if seg.size else ""))
    return np.asarray(demos.seg_target, np.int64)[seg]


def step_done(demos: Demonstrations) -> np.ndarray:
    """1.0 at the last step of every successful segment (its changepoint), else 0.0, shape (N,)."""
    done = np.zeros(len(demos), np.float32)
    ends = np.asarray(demos.seg_end, np.int64)[np.asarray(demos.seg_success, bool)] - 1
    if ends.size and (ends.min() < 0 or ends.max() >= len(demos)):
        raise ValueError(f"demonstrations: a successful segment ends outside the {len(demos)} steps")
    done[ends] = 1.0
    return done


def relabel_demonstrations(demos: Demonstrations, encode_goal: Callable[[int], np.ndarray],
                           keep_failed: bool = True) -> dict[str, np.ndarray]:
    """Goal-conditioned transitions, ready for `ReplayBuffer.add(**out)`:
    obs = concat(state, encode_goal(goal)), action, reward, next_obs (same goal), done.

    `encode_goal` comes from the TaskSpace (one-hot id or goal observation vector), so core never
    touches the simulator. It is called once per distinct goal, not per step."""
    goals = step_goals(demos)
    done = step_done(demos)
    keep = np.ones(len(demos), bool) if keep_failed else np.asarray(demos.seg_success, bool)[demos.segment]
    if not keep.any():
        raise ValueError("demonstrations hold no " + ("" if keep_failed else "successful ") + "transitions to relabel")
    distinct, inverse = np.unique(goals[keep], return_inverse=True)
    goal_code = np.stack([np.asarray(encode_goal(int(g)), np.float32).ravel() for g in distinct])[inverse]
    return {
        "obs": np.concatenate([np.asarray(demos.observations, np.float32)[keep], goal_code], axis=1),
        "action": np.asarray(demos.actions, np.float32)[keep],
        "reward": np.asarray(demos.rewards, np.float32)[keep],
        "next_obs": np.concatenate([np.asarray(demos.next_observations, np.float32)[keep], goal_code], axis=1),
        "done": done[keep],
    }
