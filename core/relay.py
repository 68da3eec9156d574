"""Full goal relabelling of the play data, for the relay-policy-learning baseline (paper, Experimental
Evaluation, baseline vi: "RPL with fully relabeled goals, as opposed to just using labeled
changepoints"; Gupta et al. 2019).

DBAP labels every demo transition with the one goal state its toggle ends in (core.relabel). Relay
policy learning instead relabels every transition with every goal the play went on to reach within a
window, so π(a | s, g) also learns "head for the next toggle" for goals several toggles away — and
inherits the play's detours and cycles, which is the bias the paper attributes to it.

Choices (the paper leaves them open):
- window: counted in changepoints (successful toggles), not in steps, since goals are discrete goal
  states; a transition of segment i is labelled with the goal states reached at the ends of the next
  `window` successful segments from i on (segment i itself included when it succeeded).
- each goal state is used once per transition, with its first arrival in the window (a goal reached,
  left and reached again is one label, done at its first arrival); the state the segment starts in is
  skipped (its goal is reached before the first step), as core.highlevel_bc skips it.
- reward: `task_space.reward(next state, goal, segment's start state)`, the appendix reward for that
  goal commanded from where the toggle began; done = 1 only at the step the goal is first reached.
"""
from __future__ import annotations

import numpy as np

from core.interfaces import TaskSpace
from sim.dataset import Demonstrations


def relay_labels(demos: Demonstrations, window: int) -> list[list[tuple[int, int]]]:
    """Per segment: [(goal state, step at which it is first reached), ...] within the window."""
    if window < 1:
        raise ValueError(f"window must be at least 1, got {window}")
    successful = np.flatnonzero(np.asarray(demos.seg_success, bool))
    arrive = np.asarray(demos.seg_end, np.int64)[successful] - 1
    reached = np.asarray(demos.seg_target, np.int64)[successful]
    labels = []
    for i, start_state in enumerate(np.asarray(demos.seg_from, np.int64)):
        first = int(np.searchsorted(successful, i))
        seen: dict[int, int] = {}
        for goal, step in zip(reached[first:first + window], arrive[first:first + window]):
            if int(goal) != int(start_state) and int(goal) not in seen:
                seen[int(goal)] = int(step)
        labels.append(list(seen.items()))
    return labels


def relabel_relay(demos: Demonstrations, task_space: TaskSpace, window: int) -> dict[str, np.ndarray]:
    """Goal-conditioned transitions for `ReplayBuffer.add(**out)`, one row per (transition, goal)."""
    obs = np.asarray(demos.observations, np.float32)
    next_obs = np.asarray(demos.next_observations, np.float32)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "action", "reward", "next_obs", "done")}
    for i, goals in enumerate(relay_labels(demos, window)):
        steps = np.arange(int(demos.seg_start[i]), int(demos.seg_end[i]))
        start_state = int(demos.seg_from[i])
        for goal, arrival in goals:
            code = np.tile(np.asarray(task_space.encode_goal(goal), np.float32).ravel(), (len(steps), 1))
            rows["obs"].append(np.concatenate([obs[steps], code], axis=1))
            rows["next_obs"].append(np.concatenate([next_obs[steps], code], axis=1))
            rows["action"].append(np.asarray(demos.actions, np.float32)[steps])
            rows["reward"].append(np.array([task_space.reward(next_obs[t], goal, start_state) for t in steps],
                                           np.float32))
            rows["done"].append((steps == arrival).astype(np.float32))
    if not rows["obs"]:
        raise ValueError("demonstrations hold no successful toggle to relabel goals from")
    return {k: np.concatenate(v) for k, v in rows.items()}
