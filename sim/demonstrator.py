"""Scripted stand-in for the paper's teleoperated play demonstrator (paper §IV-A: ~500 "play"
demonstrations, one toggle after another).

One toggle = hand off the previously held handle (finish its push, open the fingers, back off,
return home) → joint-space transit to a posture in front of the element's handle → approach →
close the fingers → drive the handle along its own path (slide, hinge arc, knob rotation) to the
target θ. The hand is steered by damped-least-squares differential IK (λ = 0.05) on the
`end_effector` site, position and orientation, with a null-space pull to the home posture.

Imitable by design (what the low-level policy learns from this data): every action is a function of
the current observation and of a phase that the scene shows (finger aperture, where the hand is
relative to a handle, θ), never of a hidden integrator. The action sets the kitchen's position
target to q + k·Δq_IK + g(q)/kp (sim/env.py: target = q_observed + 2·a·dt), a P step plus the
gravity offset the position servos need to hold the arm still; k = `drive_gain`. Gaussian action
noise (`action_noise`) perturbs every step, and since the demonstrator reacts to the state it lands
in, the data also shows how to recover from small deviations (the DART idea, Laskey et al. 2017).

The handle path is followed closed-loop: each tick the hand is sent to where the handle would be at
θ_now + (a step toward the target), with the hand turned with the handle's body, computed by the
model's own kinematics on a scratch MjData (so the hinge arc and the knob's rotation need no
hand-written geometry).

Physical constraint (measured): with the right door open past ≈1.1 rad its handle sits in
front of the slide handle, and reaching the slider pushes the door shut. `allowed_toggles` therefore
never toggles the slider while the cabinet is open; the task graph lacks those edges.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.arm import ARM_STILL, ArmKinematics, arrived, dls_step, home_step, joint_action
from sim.elements import joint_range
from sim.env import KitchenPracticeEnv
from sim.scene import HOME_ARM
from sim.task_space import KitchenTaskSpace


@dataclass(frozen=True)
class DemonstratorConfig:
    damping: float = 0.05  # λ of the damped least squares
    max_speed: float = 0.6  # m/s, hand translation limit in transit
    rot_gain: float = 0.5  # fraction of the orientation error corrected per tick
    drive_gain: float = 4.0  # IK joint step → position-target offset (a P gain, no integrator; 1: 60%, 2: 90%, 4: 100% of 40 toggles)
    null_gain: float = 0.05  # pull toward the home posture in the null space
    action_noise: float = 0.05  # std of the Gaussian noise on every action (action units); 0.1 cost 3-element success (93%)
    transit_noise: float = 0.15  # the same during joint-space transits, where no contact is at stake: wider coverage
    pregrasp: float = 0.11  # m, distance in front of the handle before the approach
    retreat: float = 0.18  # m, back-off distance after release
    max_toggle_steps: int = 200  # the practice episode limit T: a toggle must fit in it
    rehome_prob: float = 0.5  # play: chance that reversing the element in hand first hands off to home and re-approaches


@dataclass(frozen=True)
class Grasp:
    """How the hand takes a handle: it approaches from `outward` (world frame, from the robot's
    side) and closes its fingers across x. With `turn` the hand turns with the handle's body (the
    knob is turned by the wrist); without it the hand keeps its home orientation, so the finger
    pads push the handle across x instead of dragging it by friction — a door grasp that turns with
    the door pulls along the fingers and slips (measured), one that keeps its orientation pushes the
    bar sideways, which opens and closes the door along its arc."""

    rate: float  # θ units/s the handle is driven at
    outward: tuple[float, float, float] = (0.0, -1.0, 0.0)
    turn: bool = False
    depth: float = 0.015  # m the end-effector site stays out from the handle axis when grasping
    sweep: float = 0.0  # m the hand also moves along the handle's last x-travel while backing off
    overshoot: float = 0.0  # θ units driven past the open value (the knob's coupled burner springs back)
    close_overshoot: float = 0.0  # θ units driven past the closed value (the light switch's last push)
    # The fingers open where the hand pushed the handle to (its target, past the joint's stop), not where
    # the handle is: opened at the light lever itself, they sprang it back 0.1 rad, out of ε.
    let_go_past: bool = False


# The cabinet bar is taken deep, against the finger roots, so the last push that shuts the door
# (almost straight into the cabinet) is made by the hand, not by pad friction.
# Backing off the cabinet also sweeps the way the bar last moved, so a fingertip still touching it
# pushes the door further (against its stop) instead of pulling it back.
# The slider is opened 4 cm past its open value (0.37 of a 0.44 range; still within ε): letting go
# lets it slide back ≈ 3.5 cm and the swinging cabinet door knocks it ≈ 4 cm more, which left it short of
# "open" in 7 % of the cabinet toggles that followed (v2: 1→3 and 3→1 at 92.7 %, 1500 toggles).
# The light switch (frictional, coupled to its lamp) follows the hand only well behind it, so it is driven
# with a long lead, the hand on the lever's axis, and past both of its ends: without the pushes past
# them it stalled at 0.54 of its 0.69 open travel and at 0.13 short of closed (ε is 0.10).
GRASPS: dict[str, Grasp] = {
    "slider": Grasp(rate=0.25, overshoot=0.04),
    "cabinet": Grasp(rate=0.9, depth=-0.008, sweep=0.06),
    "knob": Grasp(rate=0.8, turn=True, overshoot=0.06),
    "light": Grasp(rate=8.0, depth=0.0, sweep=0.1, overshoot=0.1, close_overshoot=0.25, let_go_past=True),
}


# Finger joint thresholds (m, m/s) of the observable grasp and release phases (see _fingers): each
# finger travels 0–0.04 m and opens or closes at ≈ 0.1 m/s; closed on a handle it stops short of 0.
FINGER_OPEN = 0.036
FINGER_STILL = 0.01


def repair_toggles(task_space: KitchenTaskSpace, state: np.ndarray) -> list[int]:
    """Elements left between their goal values (by a failed toggle): play toggles one of these next,
    as a person would tidy up, since no goal state can be reached while one is astray."""
    return [int(i) for i in np.flatnonzero(~task_space.element_reached(state, task_space.discretize(state)))]


def allowed_toggles(elements: tuple[str, ...], state: int) -> list[int]:
    """Indices of the elements the demonstrator toggles from goal state `state`: all, except, while the
    cabinet door is open, the slider (the door blocks the slide handle) and switching the light off
    (measured: 37 of 55 such toggles in T against 100 % with the door shut; after the open door's
    hand-off the lever's slow last push, about 50 steps from −0.3 to 0, ran out of the 200 steps)."""
    allowed = list(range(len(elements)))
    if "cabinet" in elements and (state >> elements.index("cabinet")) & 1:
        if "slider" in elements:
            allowed.remove(elements.index("slider"))
        if "light" in elements and (state >> elements.index("light")) & 1:
            allowed.remove(elements.index("light"))
    return allowed


class ScriptedDemonstrator:
    """Yields kitchen actions for one toggle at a time; reads the privileged simulator state of
    `env` (a scripted expert, as a teleoperator sees the scene)."""

    def __init__(self, env: KitchenPracticeEnv, rng: np.random.Generator,
                 config: DemonstratorConfig = DemonstratorConfig()) -> None:
        self.env = env
        self.cfg = config
        self.rng = rng
        self.m = env.model
        self.kin = ArmKinematics(self.m)
        self.scratch = self.kin.scratch  # also where handle frames are computed
        self.ee = self.kin.site
        self.home_rot = env.scene.home_rotation
        self.holding: str | None = None  # element whose handle is currently grasped
        self._travel_x = 0.0  # sign of the held handle's last x-travel

    # --- kinematics on the scratch data ------------------------------------------------------------
    def _kin(self, qpos: np.ndarray) -> None:
        self.scratch.qpos[:] = qpos
        mujoco.mj_kinematics(self.m, self.scratch)

    def handle_frame(self, element: int, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """Handle position and the handle body's rotation (relative to θ = closed) at `theta`."""
        spec = self.env.task_space.element_specs[element]
        qpos = self.env.data.qpos.copy()
        body = self.m.body(spec.handle_body).id
        qpos[spec.qpos] = spec.closed
        self._kin(qpos)
        r0 = self.scratch.xmat[body].reshape(3, 3).copy()
        qpos[spec.qpos] = theta
        self._kin(qpos)
        pos = self.scratch.site_xpos[self.m.site(spec.handle_site).id].copy()
        return pos, self.scratch.xmat[body].reshape(3, 3) @ r0.T

    def grasp_pose(self, element: int, theta: float, standoff: float) -> tuple[np.ndarray, np.ndarray]:
        """End-effector target `standoff` m out in front of the handle (see Grasp)."""
        grasp = GRASPS[self.env.task_space.elements[element]]
        pos, rot = self.handle_frame(element, theta)
        if not grasp.turn:
            rot = np.eye(3)
        return pos + standoff * (rot @ np.array(grasp.outward)), rot @ self.home_rot

    # --- control -----------------------------------------------------------------------------------
    def _action(self, target_pos: np.ndarray, target_rot: np.ndarray, grip: float, max_step: float) -> np.ndarray:
        """One DLS-IK tick toward the target pose; `grip` +1 opens, -1 closes the fingers."""
        d = self.env.data
        self.kin.set(d.qpos)
        err_p = target_pos - self.kin.site_pos
        norm = np.linalg.norm(err_p)
        if norm > max_step:
            err_p *= max_step / norm
        err_r = self.cfg.rot_gain * _rotation_vector(target_rot @ self.kin.site_rot.T)
        dq = dls_step(self.kin.jacobian(), np.concatenate([err_p, err_r]), self.cfg.damping, d.qpos, self.cfg.null_gain)
        return self._emit(self.cfg.drive_gain * dq, self.kin.gravity_offset(), grip)  # kin is at d.qpos already

    def _gravity_offset(self) -> np.ndarray:
        """The gravity offset at the current joints (sim.arm): a function of q alone, where an
        integrator (what this demonstrator used before) winds up hidden state."""
        self.kin.set(self.env.data.qpos)
        return self.kin.gravity_offset()

    def _emit(self, dq: np.ndarray, gravity: np.ndarray, grip: float, noise: float | None = None) -> np.ndarray:
        """The kitchen action whose position target is q_observed + dq + `gravity` (the gravity offset at
        the current joints, sim/env.py), plus action noise: a function of the current observation and the
        demonstrator's phase only, so a policy can imitate it."""
        a = joint_action(dq, gravity, grip, self.env.dt)
        a += (self.cfg.action_noise if noise is None else noise) * self.rng.standard_normal(9)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def _move(self, pose_fn, grip: float, tol: float, max_ticks: int, max_step: float | None = None,
              settle: float = 0.0) -> Iterator[np.ndarray]:
        """Track pose_fn() until the end effector is within tol of it (or max_ticks pass). With
        `settle`, also stop once the hand is within `settle` m and the arm stands still (every joint
        slower than ARM_STILL): when the open door's bar blocks the last centimetres (v3: 30 % of
        the approaches), the next phase then starts when the joint velocities show it, not after a
        hidden wait out to max_ticks."""
        step = max_step if max_step is not None else self.cfg.max_speed * self.env.dt
        d = self.env.data
        yield from self._track(pose_fn, grip, step, max_ticks,
                               lambda dist: dist < tol or (dist < settle and np.abs(d.qvel[:7]).max() < ARM_STILL))

    def _fingers(self, pose_fn, grip: float, done: Callable[[np.ndarray, np.ndarray, float], bool],
                 max_ticks: int = 12) -> Iterator[np.ndarray]:
        """Hold the hand at pose_fn() (slowly, so it also centres) while the fingers open (grip +1)
        or close (−1), until `done(finger q, finger q̇, hand distance)` holds. The switch to the next
        phase is a function of what the observation shows (the fingers' positions and velocities),
        not of a tick count: with fixed 4-tick holds the policy saw the same still, open-fingered
        hand both hold and leave, averaged the two, and froze there after a cabinet close (v3)."""
        d = self.env.data
        yield from self._track(pose_fn, grip, 0.1 * self.env.dt, max_ticks,
                               lambda dist: done(d.qpos[7:9], d.qvel[7:9], dist))

    def _track(self, pose_fn, grip: float, max_step: float, max_ticks: int,
               done: Callable[[float], bool]) -> Iterator[np.ndarray]:
        """IK ticks toward pose_fn() until done(hand distance to it) holds, or max_ticks pass: the one
        loop behind _move and _fingers, which differ only in when they stop."""
        for _ in range(max_ticks):
            pos, rot = pose_fn()
            if done(np.linalg.norm(self.env.data.site_xpos[self.ee] - pos)):
                return
            yield self._action(pos, rot, grip, max_step)

    def release(self) -> Iterator[np.ndarray]:
        """Let go of the held handle, back off in front of it and return to the home posture."""
        if self.holding is None:
            return
        ts = self.env.task_space
        i = ts.elements.index(self.holding)
        spec = ts.element_specs[i]
        theta, near = float(self.env.data.qpos[spec.qpos]), 0.015
        if GRASPS[spec.name].let_go_past:  # a pose past the stop, which the hand gets within 5 cm of
            theta, near = self._target(i, ts.bit(ts.discretize(self.env.state), i)), 0.05
        grasp = lambda: self.grasp_pose(i, theta, GRASPS[spec.name].depth)  # noqa: E731
        # Open the fingers and centre them on the handle before backing off: the inward-curved
        # fingertips hook a handle that sits off-centre and drag it back (measured on the cabinet bar).
        # Within 1.5 cm: the cabinet bar stops the hand ≈ 1 cm off centre.
        yield from self._fingers(grasp, 1.0, lambda q, v, dist: q.min() >= FINGER_OPEN and dist < near)
        self.holding = None
        pos, rot = self.grasp_pose(i, theta, self.cfg.retreat)
        pos = pos + np.array([GRASPS[spec.name].sweep * self._travel_x, 0.0, 0.0])
        yield from self._move(lambda: (pos, rot), 1.0, 0.03, 25, max_step=0.3 * self.env.dt)
        # Home between toggles: every approach then starts where a human reset (and the evaluation)
        # puts the arm, and a transit never crosses to another IK branch. The slider's posture is
        # ≈ 3 rad from home in joint 3, so the move gets up to 120 ticks: with 45 it stopped 0.5–0.7 rad
        # short and the next approach started from a posture the evaluation never shows.
        # v5: the move ends at rest (within 0.03 rad, every joint slower than ARM_STILL), because every
        # evaluation task and every practice episode after a human reset starts there; in v4 play, which
        # left at 0.1 rad and moving, 88 of 155,464 states lay within 0.05 rad of home.
        yield from self.joint_move(HOME_ARM[:7], tol=0.03, max_ticks=150, still=True)

    def solve_ik(self, pos: np.ndarray, rot: np.ndarray, iters: int = 150) -> np.ndarray:
        """Arm joint positions reaching the pose, by DLS iterations from the home posture on the
        scratch data (no dynamics): transits go there in joint space, so the arm never wanders
        onto a flipped IK branch on the way."""
        qpos = self.env.data.qpos.copy()
        q = HOME_ARM[:7].copy()
        lo, hi = self.m.jnt_range[:7, 0], self.m.jnt_range[:7, 1]
        for _ in range(iters):
            qpos[:7] = q
            self.kin.set(qpos)
            err = np.concatenate([pos - self.kin.site_pos, _rotation_vector(rot @ self.kin.site_rot.T)])
            if np.linalg.norm(err) < 1e-3:
                break
            dq = dls_step(self.kin.jacobian(), err, self.cfg.damping, q, 0.1)
            q = np.clip(q + np.clip(dq, -0.2, 0.2), lo + 0.02, hi - 0.02)
        return q

    def joint_move(self, q_goal: np.ndarray, tol: float = 0.05, max_ticks: int = 45,
                   still: bool = False) -> Iterator[np.ndarray]:
        """Joint-space move (fingers open) until every arm joint is within tol of q_goal (and, with
        `still`, slower than ARM_STILL)."""
        d = self.env.data
        for _ in range(max_ticks):
            if arrived(d.qpos, d.qvel, q_goal, tol, still):
                return
            yield self._emit(home_step(d.qpos, q_goal), self._gravity_offset(), 1.0,
                             self.cfg.transit_noise)

    def _target(self, element: int, bit: int) -> float:
        spec = self.env.task_space.element_specs[element]
        grasp = GRASPS[spec.name]
        past = grasp.overshoot if bit else -grasp.close_overshoot
        return spec.value(bit) + past * np.sign(spec.open - spec.closed)

    def _drive(self, element: int, target: float) -> Iterator[np.ndarray]:
        """Push the grasped handle along its own path until θ is within 2% of the span of `target`, or of
        the joint's stop where `target` lies past it (the light's pushes past its ends: ending there, not
        80 ticks later, since the next toggle's hand-off drives the held element again, in its T)."""
        spec = self.env.task_space.element_specs[element]
        grasp = GRASPS[spec.name]
        depth, lead = grasp.depth, grasp.rate * self.env.dt
        low, high = joint_range(spec)
        stop = min(max(target, low), high)
        for _ in range(80):
            theta = float(self.env.data.qpos[spec.qpos])
            gap = target - theta
            if abs(stop - theta) < 0.02 * spec.span:
                return
            pose = self.grasp_pose(element, theta + np.clip(gap, -lead, lead), depth)
            self._travel_x = float(np.sign(pose[0][0] - self.env.data.site_xpos[self.ee][0]))
            yield self._action(*pose, -1.0, self.cfg.max_speed * self.env.dt)

    def hand_off(self) -> Iterator[np.ndarray]:
        """Finish the held element's push to the value it is nearest (the previous toggle's target,
        which it was within ε of when that toggle's segment ended), let go and go home (nothing if
        the hand is empty)."""
        if self.holding is None:
            return
        i = self.env.task_space.elements.index(self.holding)
        bit = self.env.task_space.bit(self.env.task_space.discretize(self.env.state), i)
        yield from self._drive(i, self._target(i, bit))
        yield from self.release()

    def toggle(self, element: int, target_bit: int) -> Iterator[np.ndarray]:
        """Actions that move `element` to its open (1) or closed (0) value, then let go.

        What the hand does next depends only on what the scene shows, so a policy can imitate it
        (no integrator, no detour): holding this element's handle, it drives it straight back;
        holding another, it finishes that push and lets go; then it goes in joint space to a
        posture well in front of the handle (so the hand never sweeps across the open cabinet door),
        head-on to the handle, closes the fingers and drives. A caller may abandon the generator once
        the goal is reached (play does: that is the changepoint); the next toggle hands off."""
        cfg = self.cfg
        spec = self.env.task_space.element_specs[element]
        if self.holding != spec.name:
            yield from self.hand_off()
            th0 = float(self.env.data.qpos[spec.qpos])
            depth = GRASPS[spec.name].depth
            yield from self.joint_move(self.solve_ik(*self.grasp_pose(element, th0, cfg.pregrasp + 0.12)), tol=0.08)
            yield from self._move(lambda: self.grasp_pose(element, th0, cfg.pregrasp), 1.0, 0.03, 25)
            yield from self._move(lambda: self.grasp_pose(element, th0, depth), 1.0, 0.008, 30,
                                  max_step=0.3 * self.env.dt, settle=0.07)
            pose = self.grasp_pose(element, th0, depth)
            yield from self._fingers(lambda: pose, -1.0,
                                     lambda q, v, dist: q.max() < FINGER_OPEN and np.abs(v).max() < FINGER_STILL)
            self.holding = spec.name
        yield from self._drive(element, self._target(element, target_bit))
        yield from self.release()


def _rotation_vector(rot: np.ndarray) -> np.ndarray:
    """Axis·angle of a rotation matrix (the orientation error fed to the IK)."""
    cos = np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    s = np.sin(angle)
    return axis * (0.5 * angle / s) if s > 1e-6 else 0.5 * axis
