"""Long-horizon evaluation, the paper's protocol (Experimental Evaluation, "Evaluation metrics").

For every goal state s, the sim is put in s and the inverted goal (every element flipped) is
commanded. The high level (a Planner) proposes a sub-goal path; one sub-goal is commanded per
episode of at most T steps, and the plan is recomputed from the goal state actually reached, for at
most `max_high_level_steps` sub-goals (appendix: 6). Path length = sub-goals commanded, so a failed
task counts the full budget — that is how the paper's no-pretraining row reads 6.0.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core.config import ArmHome
from core.events import TaskResult
from core.graph import Unreachable
from core.interfaces import EnvFault, Planner, PracticeEnv

Act = Callable[[np.ndarray], np.ndarray]
# Puts the scene in a goal state and returns the observation there: the env's own reset_to in a
# simulator, a human's setup on a robot (core.practice.PracticeLoop.place).
Place = Callable[[int], dict[str, np.ndarray]]


def placed_by_env(env: PracticeEnv) -> Place:
    """The simulator's shortcut: the env puts the elements in the goal state (RESET_TO)."""
    return lambda goal: env.reset_to(goal)[0]


def policy_input(obs: dict[str, np.ndarray]) -> np.ndarray:
    """What every network sees: the state with the commanded goal's encoding appended."""
    return np.concatenate([obs["observation"], obs["desired_goal"]]).astype(np.float32)


@dataclass
class Rollout:
    """One episode toward one commanded goal."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    dones: np.ndarray
    reached: bool
    end_state: int
    last_obs: dict[str, np.ndarray]

    @property
    def steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def ret(self) -> float:
        return float(self.rewards.sum())

    def states(self) -> np.ndarray:
        """The state observations the episode went through, its start first ((steps + 1, D) float32):
        the policy inputs without the commanded goal's encoding appended (policy_input)."""
        dim = self.last_obs["observation"].shape[0]
        return np.concatenate([self.observations[:1, :dim], self.next_observations[:, :dim]]).astype(np.float32)


def rollout(env: PracticeEnv, obs: dict[str, np.ndarray], goal: int, act: Act, max_steps: int,
            stop_on_reach: bool) -> Rollout:
    """Command `goal` and run the low level for at most `max_steps` steps.

    `done` is 1 only at the step the commanded goal is reached: reaching it is a terminal success
    for the goal-conditioned value function, running out of steps is a time limit, not a terminal.
    """
    env.set_goal(goal)
    obs = {**obs, "desired_goal": env.task_space.encode_goal(goal)}
    xs, acts, rews, nxs, dones = [], [], [], [], []
    reached = False
    info: dict = {}
    for _ in range(max_steps):
        x = policy_input(obs)
        a = act(x)
        try:
            obs, r, _, _, info = env.step(a)
        except EnvFault as fault:
            fault.steps = len(acts)
            raise
        reached = bool(info["reached"])
        xs.append(x)
        acts.append(a)
        rews.append(r)
        nxs.append(policy_input(obs))
        dones.append(float(reached))
        if reached and stop_on_reach:
            break
    return Rollout(np.asarray(xs, np.float32), np.asarray(acts, np.float32), np.asarray(rews, np.float32),
                   np.asarray(nxs, np.float32), np.asarray(dones, np.float32), reached,
                   int(info.get("state", env.task_space.discretize(obs["observation"]))), obs)


def homes_after(arm_home: ArmHome | str, reached: bool) -> bool:
    """Whether the robot drives its arm home (PracticeEnv.home_arm) after an episode that did or did
    not reach its commanded goal: the same rule in practice and between test-time sub-goals, so the
    low level is evaluated from the postures it practised from."""
    return arm_home == "always" or (arm_home == "after_failure" and not reached)


def inverted(goal: int, n_goals: int) -> int:
    """The goal state with every element flipped."""
    return goal ^ (n_goals - 1)


def is_retry(path: list[int], subgoals: list[int], k: int) -> bool:
    """Whether sub-goal command k of a task repeats command k - 1 from the goal state where that one
    failed (the scene unchanged; the arm perhaps driven home)."""
    return k > 0 and subgoals[k] == subgoals[k - 1] and path[k] == path[k - 1]


def run_task(env: PracticeEnv, act: Act, planner: Planner, start: int, goal: int, max_steps: int,
             max_high_level_steps: int, arm_home: ArmHome = "never", place: Place | None = None,
             retry_act: Act | None = None) -> TaskResult:
    """Reach `goal` from the goal state `start` by chaining sub-goals, re-planning after each; with
    `arm_home` the arm goes home between sub-goals as it does between practice episodes. `place` puts
    the scene in `start` (default: the env's reset_to). `retry_act` acts instead of `act` on a retry
    (`is_retry`): a deterministic policy commanded again from the same posture repeats its miss."""
    obs = (place or placed_by_env(env))(start)
    state, path, subgoals = start, [start], []
    while state != goal and len(subgoals) < max_high_level_steps:
        try:
            sub = planner.plan(state, goal)[0]
        except Unreachable:
            break
        subgoals.append(sub)
        retrying = retry_act is not None and is_retry(path, subgoals, len(subgoals) - 1)  # path[-1] is state
        ep = rollout(env, obs, sub, retry_act if retrying else act, max_steps, stop_on_reach=True)
        obs, state = ep.last_obs, ep.end_state
        if homes_after(arm_home, ep.reached):
            obs, _ = env.home_arm()
            state = env.task_space.discretize(obs["observation"])
        path.append(state)
    success = state == goal
    return TaskResult(start=start, goal=goal, success=success, path=path, subgoals=subgoals,
                      path_length=len(subgoals) if success else max_high_level_steps)


def evaluate_long_horizon(env: PracticeEnv, act: Act, planner: Planner, max_steps: int,
                          max_high_level_steps: int, arm_home: ArmHome = "never",
                          place: Place | None = None, retry_act: Act | None = None) -> list[TaskResult]:
    """Every goal state → its inverted goal: the paper's 2^k long-horizon tasks."""
    n = env.task_space.n_goals
    return [run_task(env, act, planner, s, inverted(s, n), max_steps, max_high_level_steps, arm_home, place,
                     retry_act) for s in range(n)]


def summarize(tasks: list[TaskResult]) -> tuple[float, float]:
    """(success rate, mean path length) over tasks."""
    if not tasks:
        return 0.0, 0.0
    return (float(np.mean([t.success for t in tasks])), float(np.mean([t.path_length for t in tasks])))


def first_tries(tasks: list[TaskResult]) -> tuple[int, int]:
    """(first commands of a sub-goal that reached it, first commands): every sub-goal command but the
    retries (`is_retry`). A task's path exceeds its shortest by the retries and detours it took, so the
    path length follows first-try success."""
    made = total = 0
    for task in tasks:
        for k, sub in enumerate(task.subgoals):
            if not is_retry(task.path, task.subgoals, k):
                total += 1
                made += task.path[k + 1] == sub
    return made, total


def evaluate_edges(env: PracticeEnv, act: Act, edges: list[tuple[int, int]], max_steps: int) -> dict[tuple[int, int], bool]:
    """Single-step skill check: for every edge i → j, put the sim in i and command j once.
    Tells which low-level skills a policy has, apart from the high level's sequencing."""
    results = {}
    for i, j in edges:
        obs, _ = env.reset_to(i)
        results[(i, j)] = rollout(env, obs, j, act, max_steps, stop_on_reach=True).reached
    return results


def evaluate_handoffs(env: PracticeEnv, act: Act, edges: list[tuple[int, int]],
                      max_steps: int) -> dict[tuple[int, int, int], bool | None]:
    """Hand-off check: for every two demonstrated edges k → i → j, put the sim in k, command i, and on
    success command j from where that left the hand (on the handle it just moved, as in play and in a
    long-horizon task); None where k → i itself failed. The single toggles from home
    (`evaluate_edges`) do not show the hand-offs, which are where three-element tasks fail."""
    results: dict[tuple[int, int, int], bool | None] = {}
    for k, i in edges:
        for i2, j in edges:
            if i2 != i:
                continue
            obs, _ = env.reset_to(k)
            first = rollout(env, obs, i, act, max_steps, stop_on_reach=True)
            results[(k, i, j)] = (rollout(env, first.last_obs, j, act, max_steps, stop_on_reach=True).reached
                                  if first.reached else None)
    return results
