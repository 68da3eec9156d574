"""Where each quantity sits in the state observation vector (documented in sim/task_space.py)."""
from __future__ import annotations

import numpy as np

ROBOT_QPOS = slice(0, 9)
ROBOT_QVEL = slice(9, 18)
EE_POS = slice(18, 21)
EE_EULER = slice(21, 24)
THETA_START = 24


def state_dim(k: int) -> int:
    """24 robot/hand floats, then θ (k) and handle positions (3k) of the k elements."""
    return THETA_START + 4 * k


def theta_slice(k: int) -> slice:
    return slice(THETA_START, THETA_START + k)


def handles_slice(k: int) -> slice:
    return slice(THETA_START + k, THETA_START + 4 * k)


def euler_xyz(rot: np.ndarray) -> np.ndarray:
    """xyz-Euler angles (R = Rz·Ry·Rx) of a 3×3 rotation matrix."""
    return np.array([
        np.arctan2(rot[2, 1], rot[2, 2]),
        np.arcsin(np.clip(-rot[2, 0], -1.0, 1.0)),
        np.arctan2(rot[1, 0], rot[0, 0]),
    ])
