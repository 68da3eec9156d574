"""The reset-free, goal-conditioned kitchen the agent practices in (core.interfaces.PracticeEnv).

Built on the FrankaKitchen-v1 MJCF model and driven with MuJoCo directly, keeping the stock env's
action meaning exactly (gymnasium_robotics FrankaRobot.step / _ctrl_velocity_limits):
the 9-D action a ∈ [-1, 1] is a joint "velocity" turned into a position target
    q_target = clip(q_observed + 2·a·dt, joint bounds),   dt = 40 × 2 ms = 0.08 s,
where q_observed is the last (noisy) observed robot joint position. The stock velocity bound (±10)
never binds for |2a| ≤ 2, so it is omitted. Skipping the stock env's per-step dictionaries, object
observation noise and render hook is what keeps the step close to raw `mj_step × 40`
(bench/bench_env.py measures it).

`action_mode="ee"` commands the hand instead (7-D: displacement, rotation, gripper; `position_target`
and sim/arm.py), as the paper's robot is commanded.

`step` never resets the world and never terminates (the practice loop owns episode length T);
`reset()` is the paper's human reset, `reset_to(g)` places the elements in goal state g.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from sim.arm import (EE_DAMPING, EE_NULL_GAIN, EE_POS_SCALE, EE_ROT_SCALE, ArmKinematics, arrived, dls_step,
                     ee_action_from_joint, home_step, joint_action)
from sim.goals import GoalCommands
from sim.scene import HOME_ARM, KitchenScene
from sim.task_space import KitchenTaskSpace

FRAME_SKIP = 40
# franka_config.xml pos_bound of qpos0..qpos8 (arm joints, then the two fingers).
ROBOT_POS_BOUNDS = np.array([
    [-2.9, 2.9], [-1.8, 1.8], [-2.9, 2.9], [-3.1, 0.0], [-2.9, 2.9], [0.0, 3.8], [-2.9, 2.9], [0.0, 0.04], [0.0, 0.04],
])
# franka_config.xml pos_noise_amp (0.1) × the kitchen's default robot_noise_ratio (0.01).
ROBOT_OBS_NOISE = 0.001
ACTION_MODES = ("joint", "ee")
# The arm's move home (KitchenPracticeEnv.home_arm): the fingers open in ≈ 5 ticks (0.04 m at 0.1 m/s, 80 ms a
# tick); the demonstrator's longest move home (from the slider, ≈ 3 rad in joint 3) needs up to 150.
FINGER_OPEN_TICKS = 8
HOME_TICKS = 160


class KitchenPracticeEnv(GoalCommands, gym.Env):
    """Dict observation {"observation": state (sim/task_space.py layout), "desired_goal":
    task_space.encode_goal(commanded goal)}; reward = task_space.reward(state, goal, start state),
    where the start state is the goal state the world was in when the goal was commanded."""

    metadata = {"render_modes": [], "render_fps": 12}
    # core.interfaces.RESET_TO: a simulator puts its scene in any goal state itself.
    capabilities = frozenset({"reset_to"})

    def __init__(
        self,
        task_space: KitchenTaskSpace,
        reset_noise: float = 0.02,
        obs_noise: float = ROBOT_OBS_NOISE,
        action_mode: str = "joint",
    ) -> None:
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, not {action_mode!r}")
        self.action_mode = action_mode
        self.task_space = task_space
        self.scene = KitchenScene(task_space.element_specs)
        self.model: mujoco.MjModel = self.scene.model
        self.data: mujoco.MjData = self.scene.data
        self.dt = self.model.opt.timestep * FRAME_SKIP
        self.reset_noise = reset_noise
        self.obs_noise = obs_noise
        self.arm = ArmKinematics(self.model)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(9 if action_mode == "joint" else 7,), dtype=np.float32)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, shape=(task_space.dim,), dtype=np.float32),
            "desired_goal": spaces.Box(-np.inf, np.inf, shape=(task_space.goal_dim,), dtype=np.float32),
        })
        self.goal = 0
        self.start_state = 0
        self._q_obs = HOME_ARM.copy()
        self._state = np.zeros(task_space.dim)
        self._place(self.task_space.goal_theta(0), HOME_ARM)

    # --- core.interfaces.PracticeEnv -------------------------------------------------------------
    def observe(self) -> dict[str, np.ndarray]:
        return self._obs()

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        self.data.ctrl[:] = np.clip(self.position_target(action), ROBOT_POS_BOUNDS[:, 0], ROBOT_POS_BOUNDS[:, 1])
        mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        # mj_step leaves positions one substep ahead of the kinematics; refresh them for the observation.
        mujoco.mj_kinematics(self.model, self.data)
        self._observe()
        return self._stepped()

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """The human reset: every element closed, arm at home with uniform ±reset_noise rad per arm joint.
        options={"goal": g} also commands goal g (default: keep the commanded goal)."""
        super().reset(seed=seed)
        return self._reset_elements(0, (options or {}).get("goal", self.goal))

    def reset_to(self, goal: int) -> tuple[dict[str, np.ndarray], dict]:
        """Elements placed in goal state `goal`, arm at home (with noise); the commanded goal is kept."""
        return self._reset_elements(goal, self.goal)

    def home_arm(self) -> tuple[dict[str, np.ndarray], int]:
        """The robot's own way back to its home posture, no human and no change to the scene: open the
        fingers for FINGER_OPEN_TICKS ticks holding the arm, then a joint-space move until every arm
        joint is within HOME_TOL of home and at rest (at most HOME_TICKS) — the scripted demonstrator's
        move home between toggles, without its noise. Elements stay where they are unless the arm drags
        one on its way. Returns the last observation and the ticks it took.

        Why: a failed practice episode leaves the arm anywhere (hooked on a handle, pushed past one),
        a posture neither play nor evaluation shows, and every later command fails from there; from
        home, where play leaves the arm between toggles, they succeed (docs/design.md, "Arm home")."""
        obs, ticks = self._obs(), 0
        for _ in range(FINGER_OPEN_TICKS):
            obs = self._home_tick(np.zeros(7))
            ticks += 1
        while ticks < HOME_TICKS and not arrived(self.data.qpos, self.data.qvel):
            obs = self._home_tick(home_step(self.data.qpos))
            ticks += 1
        return obs, ticks

    def _home_tick(self, dq: np.ndarray) -> dict[str, np.ndarray]:
        self.arm.set(self.data.qpos)
        action = joint_action(dq, self.arm.gravity_offset(), 1.0, self.dt)
        if self.action_mode == "ee":
            action = ee_action_from_joint(self.arm, self.data.qpos[:9], action, self.dt)
        return self.step(np.clip(action, -1.0, 1.0))[0]

    def position_target(self, action: np.ndarray) -> np.ndarray:
        """The servos' position target for `action`, relative to the observed joints.
        joint: q + 2·a·dt (the stock kitchen). ee: the arm moves by the damped-least-squares joint step
        of the hand displacement (a[:3]·EE_POS_SCALE m, a[3:6]·EE_ROT_SCALE rad) with a null-space pull
        home, plus the gravity offset, so a zero action holds the arm still; the fingers take a[6]
        as in joint mode. See sim/arm.py."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if self.action_mode == "joint":
            return self._q_obs + 2.0 * a * self.dt
        self.arm.set(self._q_obs)
        twist = np.concatenate([a[:3] * EE_POS_SCALE, a[3:6] * EE_ROT_SCALE])
        target = np.empty(9)
        target[:7] = (self._q_obs[:7] + dls_step(self.arm.jacobian(), twist, EE_DAMPING, self._q_obs, EE_NULL_GAIN)
                      + self.arm.gravity_offset())
        target[7:] = self._q_obs[7:] + 2.0 * a[6] * self.dt
        return target

    # --- helpers -----------------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """The current state observation (float64 copy)."""
        return self._state.copy()

    @property
    def observed_qpos(self) -> np.ndarray:
        """The robot joint positions the next action is relative to."""
        return self._q_obs.copy()

    def _reset_elements(self, element_state: int, goal: int) -> tuple[dict[str, np.ndarray], dict]:
        if not 0 <= element_state < self.task_space.n_goals:
            raise ValueError(f"goal state must be in [0, {self.task_space.n_goals}), not {element_state}")
        arm = HOME_ARM.copy()
        arm[:7] += self.np_random.uniform(-self.reset_noise, self.reset_noise, size=7)
        self._place(self.task_space.goal_theta(element_state), arm)
        self.set_goal(goal)
        return self._obs(), self._info()

    def _place(self, thetas: np.ndarray, arm: np.ndarray) -> None:
        """Set the simulator state by hand, hold the arm there, and refresh the cached observation
        (the next action is relative to it; a stale one would jump the arm)."""
        self.scene.set_qpos(self.scene.qpos_with(thetas, arm))
        self.data.ctrl[:] = arm
        self._observe()

    def _observe(self) -> None:
        noise = self.np_random.uniform(-self.obs_noise, self.obs_noise, size=9) if self.obs_noise else 0.0
        self._q_obs = self.data.qpos[:9] + noise
        self._state = self.scene.observe(self._q_obs)



def make_env(elements: str | tuple[str, ...] | list[str] = "slider,cabinet", goal_encoding: str = "onehot",
             seed: int = 0, epsilon: float = 0.15, action_mode: str = "joint") -> KitchenPracticeEnv:
    """A practice env over `elements`, already human-reset with `seed`."""
    env = KitchenPracticeEnv(KitchenTaskSpace(elements, goal_encoding=goal_encoding, epsilon=epsilon),
                             action_mode=action_mode)
    env.reset(seed=seed)
    return env
