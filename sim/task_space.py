"""Goal states over k kitchen elements: state layout, discretization, `reached`, and the reward.

State observation layout (D = 24 + 4k floats, k = number of elements, in the order given):

    [0:9]            robot joint positions (7 arm joints, 2 fingers), as the kitchen observes them
    [9:18]           robot joint velocities
    [18:21]          end-effector position (MJCF site `end_effector`, between the finger pads), world m
    [21:24]          end-effector orientation: xyz-Euler angles (rad, about the world axes) of the hand's
                     rotation away from its home orientation (home = 0, so the angles stay far from
                     gimbal lock, which the raw world orientation of this hand sits on)
    [24:24+k]        element positions θ (one joint coordinate each, see sim/elements.py)
    [24+k:24+4k]     handle positions x_element (3 per element, world m)

Discretization (paper appendix "Details on Task Thresholding"): element i is open (bit 1) when θ_i is
past halfway from its closed to its open value; goal id = Σ bit_i · 2^i (element 0 = least bit).
`reached(s, g)`: every element within ε·|open − closed| of goal g's value (ε = 0.15 by default:
slider 5.6 cm, cabinet 0.22 rad, knob 0.13 rad).

Reward (appendix "Reward Functions"): r = −20‖x_ee − x_element‖ − 20‖θ_M − θ_goal,M‖ where M is the
set of elements the goal changes relative to `start_state`. When several differ, θ_M is the vector of
all of them and x_element is the handle of the first element of M (in element order) not yet within ε
of its goal, so the reach term leads from one handle to the next; once all of M is within ε the reach
term is dropped. When none differ (goal == start), M is every element and there is no reach term:
the task is to keep the scene where it is. The reward is ≤ 0 and exactly 0 at the goal configuration.

`scene_problem` (core.interfaces.TaskSpace) is what the state can tell a human-reset policy
(core/resets.py): a state that is not finite, an element θ outside its joint's MJCF range by more
than `JOINT_SLACK` of its travel (no joint goes there: the simulation or the sensor is broken), or a
hand outside `WORKSPACE`. Anywhere inside the range the threshold labels the element, and the robot
can move it back: a knob turned to its stop (-1.57, past "turned" at -0.88) is "turned", not a reset.
"""
from __future__ import annotations

import numpy as np

from sim.elements import Element, joint_range, parse_elements
from sim.layout import EE_POS, handles_slice, state_dim, theta_slice
from sim.scene import KitchenScene

REWARD_SCALE = 20.0
# The hand's workspace, world m (x, y, z rows: low, high): the box around every hand position of the
# scripted demonstrator's play on slider, cabinet and knob (30 toggles, seed 0: x -0.73..0.37, y
# -0.47..0.61, z 1.92..2.79) and every handle of the five elements (the microwave's lowest, z 1.79),
# widened by 0.1 m. A flailing untrained policy leaves it (its hand went down to z 1.40).
WORKSPACE = np.array([[-0.85, 0.47], [-0.58, 0.75], [1.69, 2.90]])
# How far past its joint range, as a fraction of its travel, an element θ may read before the scene
# is called broken: MuJoCo's joint limits are soft, so a pushed joint overshoots its range a little.
JOINT_SLACK = 0.1


class KitchenTaskSpace:
    """core.interfaces.TaskSpace over kitchen elements. Goal observations (the state observation of
    each goal configuration, arm at home) are computed once with the kitchen model's kinematics."""

    def __init__(
        self,
        elements: str | tuple[str, ...] | list[str],
        goal_encoding: str = "onehot",
        epsilon: float = 0.15,
    ) -> None:
        if goal_encoding not in ("onehot", "vector"):
            raise ValueError(f"goal_encoding must be 'onehot' or 'vector', not {goal_encoding!r}")
        if not 0.0 < epsilon < 0.5:
            raise ValueError(f"epsilon must be in (0, 0.5) (a fraction of each element's travel), not {epsilon}")
        self.element_specs: tuple[Element, ...] = parse_elements(elements)
        self.elements = tuple(e.name for e in self.element_specs)
        self.k = len(self.elements)
        self.n_goals = 2 ** self.k
        self.dim = state_dim(self.k)
        self.goal_encoding = goal_encoding
        self.epsilon = epsilon
        self.theta = theta_slice(self.k)
        self.handles = handles_slice(self.k)
        self.hand_handles = (*range(EE_POS.start, EE_POS.stop), *range(self.handles.start, self.handles.stop))
        self._closed = np.array([e.closed for e in self.element_specs])
        self._open = np.array([e.open for e in self.element_specs])
        self._tol = epsilon * np.abs(self._open - self._closed)
        self._labelled_range = [(lo - JOINT_SLACK * e.span, hi + JOINT_SLACK * e.span)
                                for e in self.element_specs for lo, hi in [joint_range(e)]]
        self._goal_theta = np.array([[e.value(self.bit(g, i)) for i, e in enumerate(self.element_specs)]
                                     for g in range(self.n_goals)])
        self._goal_obs = KitchenScene(self.element_specs).goal_observations(self._goal_theta).astype(np.float32)
        self._onehot = np.eye(self.n_goals, dtype=np.float32)
        self._powers = 1 << np.arange(self.k)
        # Per (goal, start): the changed elements and the moved set M (see the module docstring).
        self._changed = {(g, s): np.flatnonzero(((g ^ s) >> np.arange(self.k)) & 1)
                         for g in range(self.n_goals) for s in range(self.n_goals)}

    @staticmethod
    def bit(goal: int, i: int) -> int:
        return (goal >> i) & 1

    def goal_theta(self, goal: int) -> np.ndarray:
        """θ of every element in goal state `goal`."""
        return self._goal_theta[goal]

    def discretize(self, state: np.ndarray) -> int:
        frac = (np.asarray(state)[self.theta] - self._closed) / (self._open - self._closed)
        return int((frac > 0.5) @ self._powers)

    def element_reached(self, state: np.ndarray, goal: int) -> np.ndarray:
        """Per element: within ε of goal `goal`'s value."""
        return np.abs(np.asarray(state)[self.theta] - self._goal_theta[goal]) <= self._tol

    def reached(self, state: np.ndarray, goal: int) -> bool:
        return bool(self.element_reached(state, goal).all())

    def encode_goal(self, goal: int) -> np.ndarray:
        return self._onehot[goal] if self.goal_encoding == "onehot" else self._goal_obs[goal]

    @property
    def goal_dim(self) -> int:
        return self.n_goals if self.goal_encoding == "onehot" else self.dim

    def goal_observation(self, goal: int) -> np.ndarray:
        return self._goal_obs[goal].copy()

    def reward(self, state: np.ndarray, goal: int, start_state: int) -> float:
        state = np.asarray(state)
        changed = self._changed[goal, start_state]
        moved = changed if changed.size else np.arange(self.k)
        theta = state[self.theta]
        r = -REWARD_SCALE * float(np.linalg.norm(theta[moved] - self._goal_theta[goal][moved]))
        pending = changed[~self.element_reached(state, goal)[changed]]
        if pending.size:
            i = pending[0]
            handle = state[self.handles][3 * i: 3 * i + 3]
            r -= REWARD_SCALE * float(np.linalg.norm(state[EE_POS] - handle))
        return r

    def scene_problem(self, state: np.ndarray) -> str | None:
        state = np.asarray(state, dtype=np.float64)
        if not np.isfinite(state).all():
            return "the scene cannot be labelled: the state observation holds non-finite values"
        for name, t, (lo, hi) in zip(self.elements, state[self.theta], self._labelled_range):
            if not lo <= t <= hi:
                return f"the scene cannot be labelled: {name} at {t:.3f}, outside {lo:.3f}..{hi:.3f}"
        hand = state[EE_POS]
        for axis, v, (lo, hi) in zip("xyz", hand, WORKSPACE):
            if not lo <= v <= hi:
                return f"the hand left its workspace: {axis} = {v:.2f} m, outside {lo:.2f}..{hi:.2f} m"
        return None

    def label(self, goal: int) -> str:
        names = {"knob": ("off", "turned"), "light": ("off", "on")}
        return " · ".join(f"{e} {names.get(e, ('closed', 'open'))[self.bit(goal, i)]}"
                          for i, e in enumerate(self.elements))
