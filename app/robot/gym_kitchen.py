"""The stock gymnasium-robotics FrankaKitchen-v1 as a served robot: `dbap robot serve --sim gym-kitchen`.

The example of connecting a robot of your own (docs: "Connect your robot"): a class with the methods
of app/robot/interface.py's `Robot` around whatever drives the arm, here another team's simulator.
Its observation is put in our "kitchen" state layout (sim/task_space.py) with sim/scene.py's reading
of the same MJCF, so a policy practised on our kitchen reads it unchanged.
"""
from __future__ import annotations

import gymnasium
import mujoco
import numpy as np

from app.robot.interface import RobotSpec
from app.robot.kitchen_robot import element_specs
from sim.arm import ArmKinematics, arrived, home_step, joint_action
from sim.elements import parse_elements
from sim.env import FINGER_OPEN_TICKS, HOME_TICKS
from sim.layout import ROBOT_QVEL
from sim.scene import HOME_ARM, KitchenScene

# The stock env's task names of the elements we model (sim/elements.py).
TASK_ELEMENTS = {"slide cabinet": "slider", "hinge cabinet": "cabinet", "bottom burner": "knob",
                 "microwave": "microwave", "light switch": "light"}


class GymKitchenRobot:
    """FrankaKitchen-v1's 9-D joint-velocity action in [-1, 1], its robot joints observed with its own
    noise; the unwrapped env, so its 280-step time limit never resets a reset-free practice."""

    def __init__(self, tasks: tuple[str, ...] = ("slide cabinet", "hinge cabinet"), seed: int = 0) -> None:
        import gymnasium_robotics

        unknown = [t for t in tasks if t not in TASK_ELEMENTS]
        if unknown:
            raise ValueError(f"unknown task(s) {', '.join(unknown)}; choose from {', '.join(TASK_ELEMENTS)}")
        gymnasium.register_envs(gymnasium_robotics)
        self.env = gymnasium.make("FrankaKitchen-v1", tasks_to_complete=list(tasks),
                                  terminate_on_tasks_completed=False).unwrapped
        self.elements = parse_elements([TASK_ELEMENTS[t] for t in tasks])
        # Our observation of the same MJCF, reading the stock env's data instead of a model of its own.
        self.scene = KitchenScene(self.elements)
        self.scene.model, self.scene.data = self.env.model, self.env.data
        self.arm = ArmKinematics(self.env.model)
        self.dt = self.env.robot_env.dt
        self._robot_obs = self.env.reset(seed=seed)[0]["observation"][:18]
        self._spec = RobotSpec("gym-franka-kitchen", self.scene.dim, (-1.0,) * 9, (1.0,) * 9,
                               element_specs(self.elements), 1.0 / self.dt, paced=False, simulated=True)

    def spec(self) -> RobotSpec:
        return self._spec

    def observe(self) -> np.ndarray:
        """Our layout: the stock env's noisy joint positions and velocities, then hand, θ and handles
        from its MuJoCo data (kinematics refreshed: mj_step leaves them one substep behind)."""
        mujoco.mj_kinematics(self.env.model, self.env.data)
        state = self.scene.observe(self._robot_obs[:9])
        state[ROBOT_QVEL] = self._robot_obs[9:18]
        return state

    def act(self, action: np.ndarray) -> np.ndarray:
        self._robot_obs = self.env.step(action)[0]["observation"][:18]
        return self.observe()

    def hold(self) -> None:
        """A zero action does not hold this arm: its servo target is the observed joints, which gravity
        pulls the arm away from, so it sags a little every tick. Between steps time stands still, so we
        only set the target that would hold it (the joints plus the gravity offset, sim/arm.py); the
        next step replaces it."""
        self.arm.set(self.env.data.qpos)
        self.env.data.ctrl[:7] = self.env.data.qpos[:7] + self.arm.gravity_offset()

    def home(self) -> tuple[np.ndarray, int]:
        """Fingers open, then a joint-space P move to the stock env's initial posture (sim/arm.py's, as
        our kitchen's home_arm does)."""
        ticks = 0
        while ticks < HOME_TICKS and (ticks < FINGER_OPEN_TICKS or not arrived(self.env.data.qpos, self.env.data.qvel)):
            dq = np.zeros(7) if ticks < FINGER_OPEN_TICKS else home_step(self.env.data.qpos)
            self.arm.set(self.env.data.qpos)
            self.act(np.clip(joint_action(dq, self.arm.gravity_offset(), 1.0, self.dt), -1.0, 1.0))
            ticks += 1
        return self.observe(), ticks

    def arrange(self, goal_state: int, seed: int | None) -> np.ndarray:
        """The elements' joints set to goal state `goal_state`, the arm at home, everything at rest."""
        if seed is not None:
            self.env.reset(seed=seed)
        thetas = [e.value((goal_state >> i) & 1) for i, e in enumerate(self.elements)]
        self.env.robot_env.set_state(self.scene.qpos_with(thetas, HOME_ARM), np.zeros(self.env.model.nv))
        self._robot_obs = self.env.robot_env._get_obs()  # refresh the observed joints the next action is relative to
        return self.observe()

    def stop(self) -> None:
        """A simulator stops between steps by itself."""
