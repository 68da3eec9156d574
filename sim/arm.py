"""The Franka arm's differential kinematics, shared by the end-effector action mode (sim/env.py) and the
scripted demonstrator (sim/demonstrator.py), so both steer the hand with one Jacobian, one damped
pseudo-inverse and one gravity offset.

Everything is computed on a scratch MjData at given joint positions, so callers can ask about the
observed (noisy) joints without disturbing the simulation.
"""
from __future__ import annotations

import mujoco
import numpy as np

from sim.scene import HOME_ARM

ARM = slice(0, 7)


class ArmKinematics:
    """Jacobian, damped least-squares inverse and gravity offset of the 7 arm joints at `end_effector`."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.m = model
        self.scratch = mujoco.MjData(model)
        self.site = model.site("end_effector").id
        self.kp = model.actuator_gainprm[ARM, 0].copy()
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._bias = np.zeros(model.nv)

    def set(self, qpos: np.ndarray) -> None:
        """Put the scratch data at `qpos` (the whole model's, or just its first joints) with kinematics."""
        qpos = np.asarray(qpos)
        self.scratch.qpos[:len(qpos)] = qpos
        mujoco.mj_kinematics(self.m, self.scratch)
        mujoco.mj_comPos(self.m, self.scratch)

    @property
    def site_pos(self) -> np.ndarray:
        return self.scratch.site_xpos[self.site]

    @property
    def site_rot(self) -> np.ndarray:
        return self.scratch.site_xmat[self.site].reshape(3, 3)

    def jacobian(self) -> np.ndarray:
        """(6, 7): end-effector linear (rows 0–2) and angular (3–5) velocity per arm joint velocity."""
        mujoco.mj_jacSite(self.m, self.scratch, self._jacp, self._jacr, self.site)
        return np.vstack([self._jacp[:, ARM], self._jacr[:, ARM]])

    def gravity_offset(self) -> np.ndarray:
        """Position-target offset that holds the arm still against gravity: the kitchen's joint servos
        push kp·(target − q), so target = q + g(q)/kp cancels the gravity torque g(q). A function of
        q alone (no integrator, no hidden state)."""
        self.scratch.qvel[:] = 0.0
        mujoco.mj_comVel(self.m, self.scratch)
        mujoco.mj_rne(self.m, self.scratch, 0, self._bias)
        return self._bias[ARM] / self.kp


# rad/s: an approaching arm moves its fastest joint at 0.7–1.0, a blocked one at 0.03–0.3
ARM_STILL = 0.2
HOME_TOL = 0.03  # rad: a move home ends within this of HOME_ARM in every arm joint (and at rest)


def joint_action(dq: np.ndarray, gravity: np.ndarray, grip: float, dt: float) -> np.ndarray:
    """The joint-mode kitchen action whose position target is q_observed + dq + `gravity` (sim/env.py:
    target = q + 2·a·dt), the fingers at `grip`; not yet clipped to [-1, 1], so a caller can add noise first."""
    a = np.empty(9)
    a[:7] = np.clip(dq + gravity, -0.15, 0.15) / (2.0 * dt)
    a[7:] = grip
    return a


def home_step(qpos: np.ndarray, q_goal: np.ndarray = HOME_ARM[ARM]) -> np.ndarray:
    """One tick's joint offset of a joint-space move toward `q_goal`: at most 0.1 rad per joint."""
    return np.clip(q_goal - np.asarray(qpos)[ARM], -0.1, 0.1)


def arrived(qpos: np.ndarray, qvel: np.ndarray, q_goal: np.ndarray = HOME_ARM[ARM], tol: float = HOME_TOL,
            still: bool = True) -> bool:
    """Where a joint-space move ends: every arm joint within `tol` of `q_goal` and, with `still`,
    slower than ARM_STILL."""
    near = np.abs(np.asarray(qpos)[ARM] - q_goal).max() < tol
    return bool(near and not (still and np.abs(np.asarray(qvel)[ARM]).max() >= ARM_STILL))


def dls_step(jac: np.ndarray, twist: np.ndarray, damping: float, q: np.ndarray, null_gain: float) -> np.ndarray:
    """Joint step for an end-effector displacement `twist` (3 m, 3 rad) by damped least squares, plus a
    pull toward the home posture in the Jacobian's null space (keeps the redundant 7th DoF from drifting)."""
    pinv = jac.T @ np.linalg.inv(jac @ jac.T + damping ** 2 * np.eye(6))
    return pinv @ twist + (np.eye(7) - pinv @ jac) @ (null_gain * (HOME_ARM[ARM] - q[ARM]))


# The end-effector action (sim/env.py, action_mode="ee"): a ∈ [-1, 1]^7 is a hand displacement of
# a[:3]·EE_POS_SCALE m and a rotation vector a[3:6]·EE_ROT_SCALE rad per step, plus the finger
# "velocity" a[6] of both fingers. The scales bound 99.9 % of the scripted demonstrator's commands
# (v4 play, seed 0, 20,000 steps: 0.11–0.15 m and 0.24–0.34 rad), so converting its data clips little.
EE_POS_SCALE = 0.15
EE_ROT_SCALE = 0.3
EE_DAMPING = 0.02  # small: J·pinv(J) stays ≈ I, so a commanded displacement is what the servos get
EE_NULL_GAIN = 0.2  # the demonstrator's (0.05 inside its IK step, times its drive gain 4)


def ee_action_from_joint(kin: ArmKinematics, qpos: np.ndarray, action: np.ndarray, dt: float) -> np.ndarray:
    """The end-effector action whose hand displacement equals that of a joint-mode action at `qpos`
    (the observed robot joints): the joint offset the action asks of the servos, less the gravity
    offset that only holds the arm, mapped through the Jacobian. Only its null-space part is lost,
    which the end-effector mode replaces by its own pull toward home."""
    kin.set(qpos)
    offset = np.asarray(action[:7], np.float64) * 2.0 * dt - kin.gravity_offset()
    twist = kin.jacobian() @ offset
    out = np.concatenate([twist[:3] / EE_POS_SCALE, twist[3:] / EE_ROT_SCALE, [np.mean(action[7:9])]])
    return np.clip(out, -1.0, 1.0).astype(np.float32)
