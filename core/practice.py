"""Autonomous practicing, Algorithm 2 of the paper ("Overview of DBAP"), as a generator of events.

    pretrain π(a | s, g) with AWAC on the relabelled demonstrations
    ρ = 0
    per episode: g ← selector.next_goal(s, ρ); roll π toward g for ≤ T steps; add the data to the
                 replay buffer; update AWAC; ρ[goal state reached] += 1
                 a human reset when the reset policy says so (ResetDue → ResetGate.wait → env.reset):
                 every `reset_every` episodes (the paper), or only when practice is stuck (core/resets.py)
                 every `eval_every` episodes the long-horizon evaluation, every `checkpoint_every` a checkpoint

The loop owns no I/O beyond its checkpoints: whoever iterates `run()` decides what to do with the
events (the CLI writes JSONL, the server stores them in SQLite). The selector, the planner and the
reset gate are passed in, so the loop does not know which baseline it runs.

On a robot (an env without the RESET_TO capability) an evaluation task's start state is set by a
human through the setup gate, unless the robot already reads it; the one robot is practice's and
evaluation's, so practice goes on from where evaluation left the scene. A robot that stops answering
(core.interfaces.EnvFault) costs the episode under way (EpisodeAborted: kept out of the replay, the
density and the graph, its index taken by the next) and the run waits (RobotLost) until it is back
(RobotBack); a restarted robot is then reset by a human, since only a human knows the scene.
"""
from __future__ import annotations

import copy
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.checkpoint import CheckpointError, load_agent, read_checkpoint, save_agent, save_checkpoint
from core.config import ArmHome, RetryAction
from core.density import entropy_bits
from core.evaluation import Act, evaluate_long_horizon, homes_after, rollout, run_task, summarize
from core.events import (Checkpointed, EpisodeAborted, EpisodeEnded, Evaluated, Event, Finished, Pretrained,
                         ResetDone, ResetDue, RobotBack, RobotLost, SetupDue, TaskResult)
from core.graph import TaskGraph
from core.learner import BackgroundLearner, PublishedPolicy
from core.interfaces import (RECONNECT, RESET_TO, EnvFault, GoalSelector, Planner, PracticeEnv, Reconnected, ResetGate,
                             SetupGate)
from core.replay import ReplayBuffer, n_step_returns
from core.resets import make_reset_policy
from core.selection import NoReachableGoal
from core.split_update import SplitUpdate


@dataclass
class PracticeSettings:
    """The loop's knobs. Defaults follow the paper's appendix where it gives one."""

    episodes: int = 200  # practice episodes after pretraining
    reset_every: int = 10  # the paper's n: one human reset every n episodes (reset_policy "every")
    # core.config.ResetPolicyName and its knobs (core/resets.py)
    reset_policy: str = "every"
    stuck_after: int = 5
    max_episodes_without_reset: int = 200
    max_episode_steps: int = 200  # T, the appendix "Path Length"
    # End an episode as soon as the commanded goal is reached (default on): the next goal is chosen
    # from where the robot is, instead of letting the policy drift away from a reached goal for the
    # rest of T steps; the reached step is the terminal the critic learns from.
    stop_on_reach: bool = True
    pretrain_steps: int = 30_000  # offline AWAC updates on the demonstrations
    batch_size: int = 1024
    updates_per_step: float = 1.0  # gradient updates per environment step during practice
    # Practice episodes enter the replay buffer as n-step transitions (core.replay.n_step_returns;
    # 1 = one-step, the paper; the demonstrations stay one-step). `gamma` is the agent's discount.
    n_step: int = 1
    gamma: float = 0.99
    practice_updates: bool = True  # False: the low level is frozen (offline-only baselines)
    # WSRL's warm-up: no practice update until practice has run this many environment steps with the
    # pretrained policy (its arm-home moves included), so the first updates see its own data.
    warmup_steps: int = 0
    # Share of every practice update's batch drawn from the demonstrations, the rest from practice
    # (ReplayBuffer.sample; RLPD's 0.5); 0: uniform over the buffer, the paper.
    demo_fraction: float = 0.0
    # After which practice episodes, and test-time sub-goals, the robot drives its arm home by itself
    # (PracticeEnv.home_arm; no human, the scene stays): "never" (the paper), "after_failure" or
    # "always" (docs/design.md, "Arm home").
    arm_home: ArmHome = "never"
    # The offline-RL control (RunConfig.offline_updates): this many more updates on the replay buffer
    # after pretraining, with no environment interaction (`episodes` is then 0, so the buffer holds the
    # demonstrations alone), made in chunks of `max_updates_per_episode` and evaluated where practice
    # would be, so its curve has the same x axis as a practising run's.
    offline_updates: int = 0
    # How a test-time retry acts (core.evaluation.run_task's retry_act): "mean" as every first try (the
    # paper), or "sampled" from the policy.
    retry_action: RetryAction = "mean"
    eval_every: int = 50  # episodes between long-horizon evaluations (0: only at the end)
    # Each evaluation runs the 2^k tasks this many times, each with its own reset noise: one pass
    # moves in steps of 1/2^k and gave 0.50 and 0.25 for one policy (docs/design.md).
    eval_trials: int = 1
    checkpoint_every: int = 50  # episodes between checkpoints (0: only at the end)
    max_high_level_steps: int = 6  # appendix "Max High Level Steps"
    seed: int = 0
    # Practice's updates on a learner thread beside the actor that steps the env (core/learner.py), the
    # same updates per step, the policy at most an episode old; False: the serial loop, the paper's.
    actor_learner: bool = False
    # Every update (pretraining, practice, the offline control) made on two processes, the learner's
    # update split in two halves (core/split_update.py), the same arithmetic bit for bit; learners whose
    # update does not split (AWAC, SAC, BC) update on one, as with False.
    split_updates: bool = False

    @property
    def max_updates_per_episode(self) -> int:
        """The most updates one practice episode makes (it runs all T steps): an episode's worth of
        offline updates, and the honest upper bound of the updates practice makes."""
        return max(1, int(round(self.max_episode_steps * self.updates_per_step)))


class RunStopping(Exception):
    """The run is being stopped while a human was asked to set up the scene: the evaluation ends."""


class PracticeLoop:
    """One practice run: an env, a goal-conditioned agent with its replay buffer, a task graph, a
    practice-goal selector, a test-time planner, a reset gate and, for an env that cannot place its
    scene (a robot), a setup gate.

    `pretrained_cache`: a file for the agent right after pretraining. When it exists the offline
    phase loads it instead of training again; otherwise the phase trains and writes it. The caller
    names the file after everything the pretraining depends on (app.assembly.pretrained_cache), so
    the baselines that share DBAP's pretrained low level, and reruns, pay for it once."""

    def __init__(self, env: PracticeEnv, agent: Any, replay: ReplayBuffer, graph: TaskGraph,
                 selector: GoalSelector, planner: Planner, reset_gate: ResetGate, settings: PracticeSettings,
                 work_dir: Path, eval_env_factory: Callable[[], PracticeEnv],
                 on_progress: Callable[[str, int, int], None] | None = None,
                 pretrained_cache: Path | None = None, setup_gate: SetupGate | None = None) -> None:
        self.env, self.agent, self.replay, self.graph = env, agent, replay, graph
        self.selector, self.planner, self.reset_gate, self.settings = selector, planner, reset_gate, settings
        self.setup_gate = setup_gate
        if RESET_TO not in env.capabilities and setup_gate is None:
            raise ValueError("an env that cannot place its scene (no reset_to: a robot) needs a setup gate")
        self.work_dir = Path(work_dir)
        self.task_space = env.task_space
        self._eval_env_factory = eval_env_factory
        # (stage, done, total) for progress bars: "pretrain", "offline" (the offline-RL control's updates), "evaluate"
        self._on_progress = on_progress
        self.pretrained_cache = pretrained_cache
        self._eval_env: PracticeEnv | None = None
        self._eval_lock = threading.Lock()
        self._agent_lock = threading.Lock()
        self._replay_lock = threading.Lock()  # the actor adds episodes while the learner samples
        self._learner: BackgroundLearner | None = None
        self._split: SplitUpdate | None = None  # the updates' helper process (split_updates)
        self.actor_waited_s = 0.0  # how long the actor waited on the learner thread, over the run
        self._published: PublishedPolicy | None = None
        self._stop = threading.Event()
        self.rng = np.random.default_rng(settings.seed)
        self.density = np.zeros(self.task_space.n_goals, dtype=np.int64)
        # Practice per task (how often goal j was commanded from goal state i, how often reached) is
        # counted in the task graph: ρ says where practice went, these say which tasks it neglected or
        # kept failing at (docs/design.md), and learned edge weights are made of them (core/graph.py).
        self.resets = make_reset_policy(settings.reset_policy, self.task_space.n_goals, self.task_space.label,
                                        reset_every=settings.reset_every, stuck_after=settings.stuck_after,
                                        max_episodes_without_reset=settings.max_episodes_without_reset)
        self.episode = 0
        self.human_resets = 0
        self.episodes_since_reset = 0
        self.env_steps = 0
        self.updates = 0
        self.pretrained = False
        self.commanded_goal: int | None = None
        self.last_evaluation: tuple[float, float] | None = None
        self._obs, _ = env.reset(seed=settings.seed)
        self.current_state = self.task_space.discretize(self._obs["observation"])
        self._started = time.monotonic()

    # -- the loop -------------------------------------------------------------------------------
    def run(self) -> Iterator[Event]:
        failed = True
        try:
            yield from self._run()
            failed = False
        finally:
            if self._learner is not None:
                self._learner.close()
                self.actor_waited_s += self._learner.waited_s
                self._learner = None
            self._end_split(failed)

    def _run(self) -> Iterator[Event]:
        s = self.settings
        if not self.pretrained:
            yield self.pretrain()
            if s.eval_every:  # the "after pretraining" point of the learning curve
                yield from self._evaluation()
        yield from self._offline_training()
        if s.actor_learner and s.practice_updates and self.episode < s.episodes:
            self._published = PublishedPolicy(self.agent, seed=s.seed + 2)
            self._learner = BackgroundLearner(lambda: self._update(online=True), self._published,
                                              max_lag=s.max_updates_per_episode)
        while self.episode < s.episodes and not self._stop.is_set():
            call = self.resets.due(self.episodes_since_reset, self.current_state,
                                   self.graph.successors(self.current_state),
                                   self.task_space.scene_problem(self._obs["observation"]))
            if call is not None and not (yield from self._human_reset(call.reason)):
                break
            try:
                goal = self.selector.next_goal(self.current_state, self.density)
            except NoReachableGoal:  # stuck where the graph leads nowhere: only a human can help
                reason = (f"no goal state is reachable from {self.task_space.label(self.current_state)} in the "
                          "task graph")
                if not (yield from self._human_reset(reason)):
                    break
                continue
            try:
                ended = self._practice_episode(goal)
            except EnvFault as fault:
                yield EpisodeAborted(episode=self.episode + 1, commanded_goal=goal, start_state=self.current_state,
                                     steps=fault.steps, reason=fault.reason)
                if not (yield from self._recover(fault)):
                    break
                continue
            yield ended
            if s.eval_every and self.episode % s.eval_every == 0:
                yield from self._evaluation()
            if s.checkpoint_every and self.episode % s.checkpoint_every == 0:
                yield self.checkpoint()
        # The final evaluation, unless the last episode was just evaluated or the run is being
        # stopped (an operator stopping a run wants it to stop, not to evaluate for minutes).
        if not self._stop.is_set() and (self.last_evaluation is None or (s.eval_every and self.episode % s.eval_every)):
            yield from self._evaluation()
        yield self.checkpoint()
        yield Finished(self.summary())

    def pretrain(self) -> Pretrained:
        """The offline phase (run() starts with it): AWAC or BC updates on the demonstrations, or the
        cached result of the same pretraining."""
        t0 = time.monotonic()
        losses: dict[str, float] = {}
        total = self.settings.pretrain_steps
        saved = self._cached_pretraining()
        if saved is not None:
            self.agent.load_state_dict(saved["agent"])
            losses = saved["losses"]
            self.updates += total
        else:
            every = max(1, total // 1000)  # progress is where a worker pauses or stops: every 0.1 %
            try:
                for i in range(1, total + 1):
                    losses = self._update()
                    if self._on_progress and (i % every == 0 or i == total):
                        self._on_progress("pretrain", i, total)
            except BaseException:
                self._end_split(failed=True)
                raise
            if self.pretrained_cache is not None:
                save_agent(self.pretrained_cache, {"agent": self._agent_state(), "losses": losses})
        # Practice draws from streams of its own from here on, so it goes the same way whether the
        # pretraining ran or came from the cache.
        self.rng = np.random.default_rng([self.settings.seed, 1])
        self.agent.reseed(self.settings.seed + 1)
        self.pretrained = True
        return Pretrained(updates=total, losses=losses, wall_s=time.monotonic() - t0, cached=saved is not None,
                          processes=2 if self._split is not None else 1)

    def _offline_training(self) -> Iterator[Event]:
        """The offline-RL control: `offline_updates` more updates on the buffer, one episode's worth
        (`max_updates_per_episode`) at a time, evaluated every `eval_every` episode equivalents and
        after the last. Counted from `updates`, so a loop restored after it does not train again."""
        s = self.settings
        chunk, done = s.max_updates_per_episode, self.updates - s.pretrain_steps
        while done < s.offline_updates and not self._stop.is_set():
            n = min(chunk, s.offline_updates - done)
            for _ in range(n):
                self._update()
            done += n
            if self._on_progress:
                self._on_progress("offline", done, s.offline_updates)
            equivalent = -(-done // chunk)
            if done == s.offline_updates or (s.eval_every and equivalent % s.eval_every == 0):
                yield self.evaluate(episode=equivalent)

    def _cached_pretraining(self) -> dict | None:
        """The cached pretrained agent, or None when there is none or it cannot be read (a cache is
        disposable: an unreadable one is trained again and overwritten)."""
        if self.pretrained_cache is None or not self.pretrained_cache.exists():
            return None
        try:
            return load_agent(self.pretrained_cache)
        except CheckpointError:
            return None

    def _practice_episode(self, goal: int) -> EpisodeEnded:
        """One episode toward `goal`, the arm's way home after it, then its data and updates. The env
        may fail (EnvFault) only before anything is learned from the episode or counted."""
        s = self.settings
        start = self.current_state
        self.commanded_goal = goal
        act = self._published.act if self._published is not None else self._explore
        ep = rollout(self.env, self._obs, goal, act, s.max_episode_steps, s.stop_on_reach)
        obs, state, home_ticks = ep.last_obs, ep.end_state, 0
        if homes_after(s.arm_home, ep.reached):
            obs, home_ticks = self.env.home_arm()
            state = self.task_space.discretize(obs["observation"])  # the arm may drag an element
        transitions = n_step_returns(ep.rewards, ep.next_observations, ep.dones, s.gamma, s.n_step)
        with self._replay_lock:
            self.replay.add(ep.observations, ep.actions, **transitions)
        learning_steps = min(ep.steps, max(0, self.env_steps + ep.steps - s.warmup_steps))  # after the warm-up
        self.env_steps += ep.steps + home_ticks
        owed = int(round(learning_steps * s.updates_per_step)) if s.practice_updates else 0
        if self._learner is not None:
            self._learner.owe(owed)
        else:
            for _ in range(owed):
                self._update(online=True)
        self._obs, self.current_state = obs, state
        self.density[ep.end_state] += 1
        self.graph.add_practice_command(start, goal, ep.reached, made=state == goal)  # state: after homing
        self.resets.observe(start, goal, ep.reached)
        if ep.end_state != start:
            self.graph.add_practice_transition(start, ep.end_state)
        self.episode += 1
        self.episodes_since_reset += 1
        return EpisodeEnded(episode=self.episode, commanded_goal=goal, start_state=start, end_state=ep.end_state,
                            reached=ep.reached, ret=ep.ret, steps=ep.steps, entropy=self.entropy,
                            density=self.density.tolist(), human_resets=self.human_resets,
                            env_steps=self.env_steps, updates=self.updates, wall_s=self.wall_s,
                            states=ep.states())

    def _human_reset(self, reason: str | None) -> Iterator[Event]:
        """Ask for a reset through the gate, saying why (None: the fixed schedule); returns (via
        StopIteration) whether it happened."""
        request = ResetDue(episode=self.episode, episodes_since_last=self.episodes_since_reset, reason=reason)
        yield request
        if not self.reset_gate.wait(request) or self._stop.is_set():
            return False
        while True:  # the human's part is done; the robot's (its arm home) is retried after a fault
            try:
                self._obs, _ = self.env.reset()
                break
            except EnvFault as fault:
                if (yield from self._reconnect(fault)) == "stopped":
                    return False
        self.current_state = self.task_space.discretize(self._obs["observation"])
        self.human_resets += 1
        self.episodes_since_reset = 0
        self.resets.reset_done()
        yield ResetDone(episode=self.episode, human_resets=self.human_resets)
        return True

    # -- a robot that stops answering ------------------------------------------------------------
    def _reconnect(self, fault: EnvFault) -> Iterator[Event]:
        """Announce the fault, wait for the robot (the env retries with backoff) and announce its
        return; returns (via StopIteration) how it came back. An env that cannot reconnect fails the run."""
        if RECONNECT not in self.env.capabilities:
            raise fault
        down = time.monotonic()
        yield RobotLost(episode=self.episode, reason=fault.reason, restarted=fault.restarted)
        outcome: Reconnected = self.env.reconnect(self._stop.is_set)
        if outcome == "stopped":
            return outcome
        restarted = fault.restarted or outcome == "restarted"
        yield RobotBack(episode=self.episode, restarted=restarted, down_s=time.monotonic() - down)
        return "restarted" if restarted else "back"

    def _recover(self, fault: EnvFault) -> Iterator[Event]:
        """After a fault in practice or evaluation: wait for the robot; a restarted one is reset by a
        human (its scene is unknown), one that held still goes on from where it is. Returns (via
        StopIteration) False when the run is stopped meanwhile."""
        while True:
            outcome = yield from self._reconnect(fault)
            if outcome == "stopped":
                return False
            if outcome == "restarted":
                return (yield from self._human_reset("the robot restarted while it was away: only a human knows "
                                                     "the scene now; put it back"))
            try:
                self._observe()
                return True
            except EnvFault as again:  # gone again before it could be read
                fault = again

    def _observe(self) -> None:
        """Take the world as the env reads it now (after an evaluation or a fault on the one robot)."""
        self._obs = self.env.observe()
        self.current_state = self.task_space.discretize(self._obs["observation"])

    def _update(self, online: bool = False) -> dict[str, float]:
        """One learner update; `online`: a practice update, on a batch with `demo_fraction` demos."""
        with self._replay_lock:
            batch = self.replay.sample(self.settings.batch_size, self.rng,
                                       self.settings.demo_fraction if online else 0.0)
        with self._agent_lock:
            split = self._splitter(online, batch)
            losses = split.update(batch) if split is not None else self.agent.update(batch, online=online)
        self.updates += 1
        return losses

    def _splitter(self, online: bool, batch: dict) -> SplitUpdate | None:
        """The updates' two processes (`split_updates`, core/split_update.py), started at the first update
        (its batch gives the shared batch's shapes) and again when updates turn from offline to practice
        ones; None where the settings do not ask, the learner's update does not split (AWAC, SAC, BC) or
        this process runs more than one torch thread (two processes of two threads on two cores made a
        pretraining 20x slower)."""
        if not (self.settings.split_updates and hasattr(self.agent, "update_halves") and torch.get_num_threads() == 1):
            return None
        if self._split is not None and self._split.online != online:
            self._end_split(failed=False)
        if self._split is None:
            self._split = SplitUpdate(self.agent, batch, online)
        return self._split

    def _agent_state(self) -> dict:
        """The agent's state_dict, whole: with the optimizer moments a split update's helper made."""
        with self._agent_lock:
            if self._split is not None:
                self._split.sync()
            return self.agent.state_dict()

    def _end_split(self, failed: bool) -> None:
        """End the helper process: with its optimizer state brought back, or after a failure without."""
        split, self._split = self._split, None
        if split is not None:
            split.abort() if failed else split.close()

    def _explore(self, x: np.ndarray) -> np.ndarray:
        with self._agent_lock:
            return self.agent.act(x, deterministic=False)

    # -- evaluation ------------------------------------------------------------------------------
    def policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """A frozen copy of the current policy, acting with its mean action (as evaluations do), so
        evaluation can run beside practice."""
        return self.test_policy()[0]

    def test_policy(self) -> tuple[Act, Act | None]:
        """A frozen copy of the current policy, as the test-time protocol acts: (its mean action, how a
        retry acts where that differs: an action sampled from the copy, with the copy's generator)."""
        with self._agent_lock:
            agent = copy.deepcopy(self.agent)
        retry = (lambda x: agent.act(x, deterministic=False)) if self.settings.retry_action == "sampled" else None
        return (lambda x: agent.act(x, deterministic=True)), retry

    def _evaluation_env(self) -> PracticeEnv:
        if self._eval_env is None:
            self._eval_env = self._eval_env_factory()
        return self._eval_env

    def _evaluation(self) -> Iterator[Event]:
        """An evaluation as run() makes it: started again from its first task after a fault once the
        robot is back; on the practice env itself (a robot), practice then goes on from where the
        evaluation left the scene. Nothing is yielded when the run is stopped during it."""
        while True:
            try:
                evaluated = self.evaluate()
                if self._eval_env is self.env:
                    self._observe()
                break
            except EnvFault as fault:
                if not (yield from self._recover(fault)):
                    return
            except RunStopping:
                return
        yield evaluated

    def place(self, env: PracticeEnv, goal: int) -> dict[str, np.ndarray]:
        """Put `env`'s scene in goal state `goal` for an evaluation task, arm at home. A simulator does
        it itself (RESET_TO); on a robot a human is asked through the setup gate, unless the robot
        already reads that state, and asked again while its reading disagrees; the robot then drives its
        arm home. RunStopping when the run is stopped meanwhile."""
        if RESET_TO in env.capabilities:
            return env.reset_to(goal)[0]
        space, attempt, reason = env.task_space, 0, None
        while (reading := space.discretize(env.observe()["observation"])) != goal:
            if attempt:
                reason = f"the robot reads {space.label(reading)}, not {space.label(goal)}: set it again"
            attempt += 1
            request = SetupDue(episode=self.episode, goal_state=goal, label=space.label(goal), attempt=attempt,
                               reading=reading, reason=reason)
            if not self.setup_gate.wait(request) or self._stop.is_set():
                raise RunStopping
        return env.home_arm()[0]

    def evaluate(self, episode: int | None = None) -> Evaluated:
        """The paper's long-horizon protocol over all 2^k inverted-goal tasks, `eval_trials` times, on a
        separate env; reported at `episode` (default: the practice episodes so far; the offline control
        passes its episode equivalents)."""
        self._catch_up()
        act, retry_act = self.test_policy()
        s = self.settings
        tasks: list[TaskResult] = []
        with self._eval_lock:
            for trial in range(s.eval_trials):
                if self._on_progress:  # ("evaluate", passes done, passes)
                    self._on_progress("evaluate", trial, s.eval_trials)
                env = self._evaluation_env()
                tasks += evaluate_long_horizon(env, act, self.planner, s.max_episode_steps, s.max_high_level_steps,
                                               s.arm_home, place=lambda g, env=env: self.place(env, g),
                                               retry_act=retry_act)
        if self._on_progress:
            self._on_progress("evaluate", s.eval_trials, s.eval_trials)
        self.last_evaluation = summarize(tasks)
        return Evaluated(episode=self.episode if episode is None else episode, success_rate=self.last_evaluation[0],
                         path_length=self.last_evaluation[1], tasks=tasks)

    def long_horizon(self, start: int, goal: int) -> TaskResult:
        """One long-horizon query with the current policy (thread-safe; does not disturb practice)."""
        n = self.task_space.n_goals
        if not (0 <= start < n and 0 <= goal < n):
            raise ValueError(f"goal states are 0..{n - 1}")
        if RESET_TO not in self.env.capabilities:
            raise ValueError("this run practises on a robot: a query would move it under practice (ask once the run "
                             "has ended, on the simulator)")
        act, retry_act = self.test_policy()
        with self._eval_lock:
            return run_task(self._evaluation_env(), act, self.planner, start, goal, self.settings.max_episode_steps,
                            self.settings.max_high_level_steps, self.settings.arm_home, retry_act=retry_act)

    # -- control and state ----------------------------------------------------------------------
    def request_stop(self) -> None:
        self._stop.set()

    @property
    def entropy(self) -> float:
        return entropy_bits(self.density)

    @property
    def wall_s(self) -> float:
        return time.monotonic() - self._started

    def practice_tasks(self) -> list[dict[str, Any]]:
        """Every (start goal state, commanded goal) practised so far: how often, how often reached."""
        return self.graph.practice_tasks()

    def summary(self) -> dict[str, Any]:
        success, path_length = self.last_evaluation or (0.0, 0.0)
        return {"success_rate": success, "path_length": path_length, "human_resets": self.human_resets,
                "episodes": self.episode, "env_steps": self.env_steps, "updates": self.updates,
                "final_entropy": self.entropy, "practice_tasks": self.practice_tasks(), "wall_s": self.wall_s,
                "actor_waited_s": self.actor_waited_s + (self._learner.waited_s if self._learner else 0.0),
                "settings": asdict(self.settings)}

    _COUNTERS = ("episode", "human_resets", "episodes_since_reset", "env_steps", "updates", "pretrained",
                 "current_state", "commanded_goal")

    def _catch_up(self) -> None:
        """The learner makes every update owed so far (an evaluation or checkpoint sees them all)."""
        if self._learner is not None:
            self._learner.drain()

    def checkpoint(self) -> Checkpointed:
        self._catch_up()
        state = {k: getattr(self, k) for k in self._COUNTERS}
        state.update(density=self.density.tolist(), graph=self.graph.to_dict(), reset_policy=self.resets.state_dict(),
                     last_evaluation=self.last_evaluation, rng=self.rng.bit_generator.state)
        agent_state = self._agent_state()
        path = save_checkpoint(self.work_dir / "checkpoints", f"ep_{self.episode:06d}", agent_state, self.replay, state)
        return Checkpointed(episode=self.episode, path=str(path))

    def restore(self, path: Path) -> None:
        """Continue from a checkpoint written by `checkpoint()`: policy, critic, optimizers, replay
        buffer, density, counters, the task graph's counts and the reset policy's streaks. In
        simulation the elements are put back in the checkpoint's goal state (arm at home); a robot is
        simply where it is."""
        agent_state, state = read_checkpoint(Path(path), self.replay)
        self.agent.load_state_dict(agent_state)
        for key in self._COUNTERS:
            setattr(self, key, state[key])
        self.density = np.asarray(state["density"], dtype=np.int64)
        graph = dict(state["graph"])
        # Checkpoints that keep the per-task counts beside the graph rather than in it; without either,
        # they start at zero.
        for key, name in (("commands", "commanded_counts"), ("commands_reached", "reached_counts")):
            if key in state:
                graph.setdefault(name, state[key])
        self.graph.load_counts(graph)
        self.resets.load_state_dict(state.get("reset_policy", {}))
        self.last_evaluation = tuple(state["last_evaluation"]) if state["last_evaluation"] else None
        self.rng.bit_generator.state = state["rng"]
        self._where_it_was(self.current_state)

    def continue_after(self, episodes: Sequence[Mapping[str, Any]], human_resets: int, episodes_since_reset: int,
                       current_state: int, last_evaluation: tuple[float, float] | None) -> None:
        """Go on after practice episodes whose learning is lost (a run ended before its first
        checkpoint), once `pretrain()` has given back the pretrained policy: the episodes' counts are
        taken — episode and env-step counters, goal density, per-task counts, practice edges, the reset
        policy's streaks since the last reset — so
        numbering goes on after them and task selection sees where practice went; their updates and
        replay data are not recovered. `episodes` are EpisodeEnded fields in practice order
        (start_state, commanded_goal, end_state, reached, env_steps); the elements are put back in
        `current_state`, where the last episode or reset left them."""
        for ep in episodes:
            start, goal, end = int(ep["start_state"]), int(ep["commanded_goal"]), int(ep["end_state"])
            self.density[end] += 1
            self.graph.add_practice_command(start, goal, bool(ep["reached"]))  # made: as reached (no homed state)
            if end != start:
                self.graph.add_practice_transition(start, end)
        for ep in episodes[len(episodes) - episodes_since_reset:] if episodes_since_reset else ():
            self.resets.observe(int(ep["start_state"]), int(ep["commanded_goal"]), bool(ep["reached"]))
        if episodes:
            self.episode, self.env_steps = int(episodes[-1]["index"]), int(episodes[-1]["env_steps"])
            self.commanded_goal = int(episodes[-1]["commanded_goal"])
        self.human_resets, self.episodes_since_reset = human_resets, episodes_since_reset
        self.last_evaluation = last_evaluation
        self._where_it_was(current_state)

    def _where_it_was(self, state: int) -> None:
        """A resumed run's scene: a simulator's elements put back in goal state `state`, a robot read as it is."""
        if RESET_TO in self.env.capabilities:
            self._obs, _ = self.env.reset_to(state)
            self.current_state = state
        else:
            self._observe()


class ImmediateResetGate:
    """The headless gate: the simulator is reset at once (the CLI and unattended runs)."""

    def wait(self, request: ResetDue) -> bool:
        return True
