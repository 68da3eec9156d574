"""The kitchen's MuJoCo model and data, and how a state observation is read off them.

Shared by the environment (sim/env.py), the task space's goal observations and the demonstrator, so
the observation layout documented in sim/task_space.py is produced in exactly one place.
"""
from __future__ import annotations

import mujoco
import numpy as np

from sim.elements import Element, kitchen_model
from sim.layout import EE_EULER, EE_POS, ROBOT_QPOS, ROBOT_QVEL, THETA_START, euler_xyz, state_dim

# The kitchen env's initial qpos (gymnasium_robotics KitchenEnv.__init__): arm "home" posture, every
# element closed, the kettle on the bottom-left burner.
INIT_QPOS = np.array([
    1.48388023e-01, -1.76848573e00, 1.84390296e00, -2.47685760e00, 2.60252026e-01, 7.12533105e-01,
    1.59515394e00, 4.79267505e-02, 3.71350919e-02, -2.66279850e-04, -5.18043486e-05, 3.12877220e-05,
    -4.51199853e-05, -3.90842156e-06, -4.22629655e-05, 6.28065475e-05, 4.04984708e-05, 4.62730939e-04,
    -2.26906415e-04, -4.65501369e-04, -6.44129196e-03, -1.77048263e-03, 1.08009684e-03, -2.69397440e-01,
    3.50383255e-01, 1.61944683e00, 1.00618764e00, 4.06395120e-03, -6.62095997e-03, -2.68278933e-04,
])
HOME_ARM = INIT_QPOS[:9]


class KitchenScene:
    """MjModel + MjData of the kitchen with the ids needed to observe `elements`."""

    def __init__(self, elements: tuple[Element, ...]) -> None:
        self.elements = elements
        self.model = kitchen_model()
        self.data = mujoco.MjData(self.model)
        self.ee_site = self.model.site("end_effector").id
        self.handle_sites = np.array([self.model.site(e.handle_site).id for e in elements])
        self.theta_qpos = np.array([e.qpos for e in elements])
        self.set_qpos(INIT_QPOS)
        self.home_rotation = self.data.site_xmat[self.ee_site].reshape(3, 3).copy()
        self.dim = state_dim(len(elements))

    def set_qpos(self, qpos: np.ndarray) -> None:
        """Set positions by hand (zero velocity) and recompute kinematics."""
        self.data.qpos[:] = qpos
        self.data.qvel[:] = 0.0
        self.data.act[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def qpos_with(self, thetas: np.ndarray, arm: np.ndarray = HOME_ARM) -> np.ndarray:
        """INIT_QPOS with the arm at `arm` and the elements at `thetas` (coupled joints following)."""
        qpos = INIT_QPOS.copy()
        qpos[:9] = arm
        for e, th in zip(self.elements, thetas):
            qpos[e.qpos] = th
            if e.coupled is not None:
                qpos[e.coupled[0]] = th * e.coupled[1]
        return qpos

    def observe(self, robot_qpos: np.ndarray) -> np.ndarray:
        """The state observation (layout in sim/task_space.py) from the current kinematics;
        `robot_qpos` is the robot's observed (noisy) joint positions."""
        d = self.data
        k = len(self.elements)
        s = np.empty(self.dim)
        s[ROBOT_QPOS] = robot_qpos
        s[ROBOT_QVEL] = d.qvel[:9]
        s[EE_POS] = d.site_xpos[self.ee_site]
        s[EE_EULER] = euler_xyz(d.site_xmat[self.ee_site].reshape(3, 3) @ self.home_rotation.T)
        s[THETA_START:THETA_START + k] = d.qpos[self.theta_qpos]
        s[THETA_START + k:] = d.site_xpos[self.handle_sites].ravel()
        return s

    def goal_observations(self, goal_thetas: np.ndarray) -> np.ndarray:
        """State observations of each goal configuration with the arm at home (restores the data after)."""
        saved = self.data.qpos.copy()
        out = []
        for thetas in goal_thetas:
            self.set_qpos(self.qpos_with(thetas))
            out.append(self.observe(HOME_ARM))
        self.set_qpos(saved)
        return np.array(out)
