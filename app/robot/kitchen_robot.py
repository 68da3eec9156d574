"""The MuJoCo kitchen (sim/env.py) as a served robot: what `dbap robot serve --sim kitchen` serves.

It is the in-process practice env behind the link, step for step: stepping it through the server gives
bit-identical states to stepping `make_env(...)` with the same seed and actions
(tests/test_robot_link.py), so a run practised over the link can be compared with one in process.
"""
from __future__ import annotations

import time

import gymnasium
import numpy as np

from app.robot.interface import ElementSpec, RobotSpec
from sim.elements import Element
from sim.env import make_env
from sim.layout import theta_slice

ROBOT_ID = "kitchen-sim"


def element_specs(elements: tuple[Element, ...]) -> tuple[ElementSpec, ...]:
    """The link's description of kitchen elements in the kitchen state layout (θ_i at 24 + i)."""
    theta = theta_slice(len(elements))
    return tuple(ElementSpec(e.name, theta.start + i, e.closed, e.open) for i, e in enumerate(elements))


class KitchenRobot:
    """app.robot.interface.Robot (and ArrangeableRobot) over the reset-free kitchen env. With `realtime`
    each action waits for the previous one's control period to end in real time, as an arm taking one
    command a period would (the timing table's paced kitchen); otherwise it steps as fast as asked."""

    def __init__(self, elements: str | tuple[str, ...] = "slider,cabinet", seed: int = 0, action_mode: str = "joint",
                 realtime: bool = False) -> None:
        self.env = make_env(elements, seed=seed, action_mode=action_mode)
        space = self.env.action_space
        self._spec = RobotSpec(
            robot_id=ROBOT_ID, observation_dim=self.env.task_space.dim,
            action_low=tuple(float(v) for v in space.low), action_high=tuple(float(v) for v in space.high),
            elements=element_specs(self.env.task_space.element_specs), control_rate_hz=1.0 / self.env.dt,
            paced=realtime, simulated=True)
        self._next_act = 0.0  # time.monotonic() before which a realtime action waits

    def spec(self) -> RobotSpec:
        return self._spec

    def observe(self) -> np.ndarray:
        return self.env.state

    def act(self, action: np.ndarray) -> np.ndarray:
        if self._spec.paced:
            time.sleep(max(self._next_act - time.monotonic(), 0.0))
            self._next_act = time.monotonic() + self.env.dt
        self.env.step(action)
        return self.env.state

    def hold(self) -> None:
        """Time stands still in a simulator between steps, so there is nothing to hold; the servos' target
        is set to the observed joints as a real arm's would be, and the next step replaces it (what it
        computes does not change)."""
        self.env.data.ctrl[:] = self.env.observed_qpos

    def home(self) -> tuple[np.ndarray, int]:
        _, ticks = self.env.home_arm()
        return self.env.state, ticks

    def arrange(self, goal_state: int, seed: int | None) -> np.ndarray:
        """With `seed`, reseed the env's random stream first (as `env.reset(seed=seed)` does, so
        arrange(0, seed) is that reset); then the elements in `goal_state`, arm home (`env.reset_to`)."""
        if seed is not None:
            gymnasium.Env.reset(self.env, seed=seed)
        self.env.reset_to(goal_state)
        return self.env.state

    def stop(self) -> None:
        """A simulator stops between steps by itself."""
