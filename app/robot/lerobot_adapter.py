"""Any LeRobot-style robot as a served `Robot`, duck-typed (lerobot itself is not imported).

LeRobot names a robot's whole contract in `connect()`, `get_observation() -> dict`,
`send_action(dict) -> dict`, `disconnect()` and two feature dicts (`observation_features`,
`action_features`). This adapter maps the observation dict to our state vector (the given keys in
order, each flattened) and an action vector to the action dict (`action_features`' keys in order).
Like LeRobot's own control loop, it sends a command and reads the robot back at once; the client
keeps the control rate (the spec is `paced`).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from app.robot.interface import ElementSpec, RobotSpec


class LeRobotAdapter:
    """`robot`: an object with LeRobot's Robot methods (connected here). `state_keys`: the observation
    features that make the state vector, in order. `home_pose`: where home is (joint positions by
    action key); the move home sends `home_action(observation)` every control period (default: the pose
    itself, for arms that take a position target) until every joint of the pose is within
    `home_tolerance` of it, or for `max_home_ticks`. hold sends the last observed joint positions as
    the action, so every action key must be an observation key too (LeRobot's position-controlled
    arms: "shoulder_pan.pos", ...)."""

    def __init__(self, robot: Any, *, robot_id: str, state_keys: Sequence[str], action_low: Sequence[float],
                 action_high: Sequence[float], control_rate_hz: float, home_pose: Mapping[str, float],
                 home_action: Callable[[dict[str, Any]], Mapping[str, float]] | None = None,
                 elements: Sequence[ElementSpec] = (), state_layout: str = "custom", home_tolerance: float = 0.02,
                 max_home_ticks: int = 200) -> None:
        self.robot = robot
        self.action_keys = tuple(robot.action_features)
        missing = [k for k in (*state_keys, *self.action_keys) if k not in robot.observation_features]
        if missing:
            raise ValueError(f"{robot_id}: {', '.join(missing)} not among the robot's observation features "
                             f"({', '.join(robot.observation_features)})")
        strays = [k for k in home_pose if k not in self.action_keys]
        if strays:
            raise ValueError(f"{robot_id}: home_pose names {', '.join(strays)}, not action features")
        self.state_keys = tuple(state_keys)
        self.home_pose, self.home_action = dict(home_pose), home_action or (lambda _: self.home_pose)
        self.home_tolerance, self.max_home_ticks = home_tolerance, max_home_ticks
        self.robot.connect()
        self._last = self.robot.get_observation()
        self._spec = RobotSpec(robot_id, self._vector(self._last).size, tuple(map(float, action_low)),
                               tuple(map(float, action_high)), tuple(elements), control_rate_hz, paced=True,
                               simulated=False, state_layout=state_layout)
        if self._spec.action_dim != len(self.action_keys):
            raise ValueError(f"{robot_id}: {self._spec.action_dim} action bounds for {len(self.action_keys)} "
                             f"action features ({', '.join(self.action_keys)})")

    def _vector(self, observation: dict[str, Any]) -> np.ndarray:
        return np.concatenate([np.ravel(np.asarray(observation[k], dtype=np.float64)) for k in self.state_keys])

    def spec(self) -> RobotSpec:
        return self._spec

    def observe(self) -> np.ndarray:
        self._last = self.robot.get_observation()
        return self._vector(self._last)

    def act(self, action: np.ndarray) -> np.ndarray:
        self.robot.send_action({k: float(v) for k, v in zip(self.action_keys, action)})
        return self.observe()

    def hold(self) -> None:
        self.robot.send_action({k: float(self._last[k]) for k in self.action_keys})

    def home(self) -> tuple[np.ndarray, int]:
        """Send the home action every control period until the joints are there (at most max_home_ticks)."""
        period = 1.0 / self._spec.control_rate_hz
        for tick in range(1, self.max_home_ticks + 1):
            start = time.monotonic()
            self.robot.send_action(dict(self.home_action(self._last)))
            time.sleep(max(period - (time.monotonic() - start), 0.0))
            state = self.observe()
            if all(abs(float(self._last[k]) - v) <= self.home_tolerance for k, v in self.home_pose.items()):
                break
        return state, tick

    def stop(self) -> None:
        self.robot.disconnect()
