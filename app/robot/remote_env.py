"""A robot behind the robot server as the practice loop's env (core.interfaces.ReconnectingEnv).

The loop, the learners, the recorder and the console see the same `PracticeEnv` as in simulation;
what differs is declared, not assumed: the env has no RESET_TO (evaluation start states are set by a
human, app/runs/worker.py's setup gate) and it has RECONNECT (a robot that stops answering raises
`EnvFault` and is waited for). The robot only reports its state vector: the supervisor's task space
discretizes it and computes the reward and `reached` here, so a simulated kitchen served on loopback
gives the same episodes as the kitchen in process (tests/test_robot_practice.py).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

from app.robot.client import RobotClient, RobotRestarted, RobotUnavailable
from app.robot.interface import RobotSpec
from core.interfaces import RECONNECT, EnvFault, Reconnected
from sim.goals import GoalCommands
from sim.layout import ROBOT_QPOS
from sim.scene import KitchenScene
from sim.task_space import KitchenTaskSpace

ACTION_DIMS = {"joint": 9, "ee": 7}  # sim/env.py's action modes
VALUE_TOL = 1e-6  # a robot's closed/open values must be the task space's (same units, same thresholds)


class RobotMismatch(ValueError):
    """The robot is not the one the run asks for (elements, layout, action size)."""


def check_spec(spec: RobotSpec, task_space: KitchenTaskSpace, action_mode: str) -> None:
    """The run's elements, state layout and action size must be the robot's, in the same order and
    units; a RobotMismatch says which differs."""
    if spec.state_layout != "kitchen":
        raise RobotMismatch(f"robot {spec.robot_id} reports the {spec.state_layout!r} state layout; the kitchen "
                            "task space reads the 'kitchen' layout (sim/task_space.py)")
    names = tuple(e.name for e in spec.elements)
    if names != task_space.elements:
        raise RobotMismatch(f"robot {spec.robot_id} has elements {list(names)}, the run asks for "
                            f"{list(task_space.elements)} (same order: bit i is element i)")
    if spec.observation_dim != task_space.dim:
        raise RobotMismatch(f"robot {spec.robot_id} observes {spec.observation_dim} floats, the kitchen layout "
                            f"of {len(names)} elements has {task_space.dim}")
    for i, (ours, theirs) in enumerate(zip(task_space.element_specs, spec.elements)):
        if theirs.index != task_space.theta.start + i or abs(theirs.closed - ours.closed) > VALUE_TOL \
                or abs(theirs.open - ours.open) > VALUE_TOL:
            raise RobotMismatch(f"robot {spec.robot_id} reads {theirs.name} at index {theirs.index} from "
                                f"{theirs.closed} (closed) to {theirs.open} (open); the task space reads it at "
                                f"{task_space.theta.start + i} from {ours.closed} to {ours.open}")
    if len(spec.action_low) != ACTION_DIMS[action_mode]:
        raise RobotMismatch(f"robot {spec.robot_id} takes {len(spec.action_low)}-D actions; action_mode "
                            f"{action_mode!r} sends {ACTION_DIMS[action_mode]}-D ones")


class RemotePracticeEnv(GoalCommands):
    """core.interfaces.ReconnectingEnv over a RobotClient. Reward, `reached` and goal states come from
    the task space, as in sim/env.py; the robot's calls become EnvFault when it cannot be reached."""

    capabilities = frozenset({RECONNECT})

    def __init__(self, client: RobotClient, task_space: KitchenTaskSpace, action_mode: str = "joint") -> None:
        self.client, self.task_space = client, task_space
        spec = self._call(client.connect).spec
        check_spec(spec, task_space, action_mode)
        self.spec = spec
        self.simulated = spec.simulated
        self.action_space = spaces.Box(np.asarray(spec.action_low, np.float32), np.asarray(spec.action_high, np.float32))
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, shape=(task_space.dim,), dtype=np.float32),
            "desired_goal": spaces.Box(-np.inf, np.inf, shape=(task_space.goal_dim,), dtype=np.float32),
        })
        self.goal = 0
        self.start_state = 0
        self._state = self._call(client.observe)
        self._mirror: KitchenScene | None = None

    # --- core.interfaces.PracticeEnv -------------------------------------------------------------
    def observe(self) -> dict[str, np.ndarray]:
        self._state = self._call(self.client.observe)
        return self._obs()

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        self._state = self._call(self.client.act, np.asarray(action, dtype=np.float64))
        return self._stepped()

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """The human reset, once the human has done their part: a simulated robot's own hand closes
        every element (reseeded with `seed`, as sim/env.py's reset); a real robot drives its arm home
        and is read as the human left it."""
        if self.simulated:
            self._state = self._call(self.client.arrange, 0, seed)
        else:
            self._state = self._call(self.client.home)[0]
        self.set_goal((options or {}).get("goal", self.goal))
        return self._obs(), self._info()

    def home_arm(self) -> tuple[dict[str, np.ndarray], int]:
        self._state, ticks = self._call(self.client.home)
        return self._obs(), ticks

    # --- core.interfaces.ReconnectingEnv ---------------------------------------------------------
    def reconnect(self, should_stop: Callable[[], bool]) -> Reconnected:
        session = self.client.info.session_id if self.client.info else None
        try:
            if not self.client.reconnect(should_stop):
                return "stopped"
        except RobotRestarted:  # back, as a new session
            pass
        self._state = self._call(self.client.observe)
        return "back" if self.client.info.session_id == session else "restarted"

    # --- what the setup gate and the 3D view use -------------------------------------------------
    def arrange(self, goal: int) -> dict[str, np.ndarray]:
        """A simulated robot puts its elements in goal state `goal` (what a human would do by hand)."""
        if not self.simulated:
            raise ValueError(f"robot {self.spec.robot_id} is real: only a human can arrange its scene")
        self._state = self._call(self.client.arrange, goal, None)
        return self._obs()

    @property
    def data(self) -> mujoco.MjData:
        """A kitchen posed as the robot last reported (its joints and elements), for the 3D view, which
        draws this MjData as it draws the simulator's."""
        if self._mirror is None:
            self._mirror = KitchenScene(self.task_space.element_specs)
        state = self._state
        self._mirror.set_qpos(self._mirror.qpos_with(state[self.task_space.theta], state[ROBOT_QPOS]))
        return self._mirror.data

    def close(self) -> None:
        self.client.close()

    # --- helpers -----------------------------------------------------------------------------------
    def _call(self, method: Callable[..., Any], *args: Any) -> Any:
        try:
            return method(*args)
        except RobotRestarted as e:
            raise EnvFault(e.reason, restarted=True) from e
        except RobotUnavailable as e:
            raise EnvFault(e.reason) from e



def robot_report(env: RemotePracticeEnv) -> dict[str, Any]:
    """What the console shows of a robot run: the robot, its session, the link (state, round trips),
    and the robot's own reading of each element now (a read-only call, so it stays live while a
    human sets the scene and the loop waits)."""
    client, space = env.client, env.task_space
    report: dict[str, Any] = {"robot_id": env.spec.robot_id, "session_id": client.info.session_id if client.info else None,
                              "simulated": env.simulated, "control_rate_hz": env.spec.control_rate_hz, **client.link}
    try:
        state = client.observe()
    except RobotUnavailable:
        return {**report, "reading": None, "reads": None}
    theta = state[space.theta]
    reads = space.discretize(state)
    report["reading"] = [{"element": name, "value": round(float(t), 4), "open": bool((reads >> i) & 1)}
                         for i, (name, t) in enumerate(zip(space.elements, theta))]
    report["reads"] = reads
    return report
