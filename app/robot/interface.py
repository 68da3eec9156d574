"""What a robot is to the link: the few methods a lab writes for its arm, and the spec it declares.

A `Robot` owns its hardware (or simulator) and nothing else: the server (app/robot/server.py) clips
every action to the spec's bounds, keeps the control lease and the watchdog, so a robot object only
moves. What a simulator can do by magic (put the scene in a goal state) is a capability the spec
declares (`simulated`), never something the practice loop assumes.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class ElementSpec:
    """An articulated element the robot reads (a drawer, a door, a knob)."""

    name: str  # e.g. "slider"
    index: int  # where its position θ sits in the observation vector
    closed: float  # θ when closed / off
    open: float  # θ when open / on


@dataclass(frozen=True)
class RobotSpec:
    """What the robot tells a client at the handshake."""

    robot_id: str  # stable name of this robot ("kitchen-sim", "franka-lab2")
    observation_dim: int  # length of the state vector observe() returns
    action_low: tuple[float, ...]  # the robot's own action bounds (the server clips to them)
    action_high: tuple[float, ...]
    elements: tuple[ElementSpec, ...]
    control_rate_hz: float  # how often it takes an action (the kitchen: 12.5 Hz = 40 × 2 ms)
    paced: bool  # a real robot: each action lasts one control period in real time, the client keeps the rate;
    #              False: a simulator that steps as fast as it is asked
    simulated: bool  # it can arrange its own scene (the simulated human's hand, `arrange`)
    state_layout: str = "kitchen"  # the observation's layout ("kitchen": sim/task_space.py's, 24 + 4k floats)

    def __post_init__(self) -> None:
        if len(self.action_low) != len(self.action_high) or not self.action_low:
            raise ValueError(f"action bounds of {self.robot_id!r}: {len(self.action_low)} low and "
                             f"{len(self.action_high)} high values (need the same number, at least one)")
        if any(lo > hi for lo, hi in zip(self.action_low, self.action_high)):
            raise ValueError(f"action bounds of {self.robot_id!r}: a low bound is above its high bound")
        if self.control_rate_hz <= 0:
            raise ValueError(f"control_rate_hz of {self.robot_id!r} must be > 0, not {self.control_rate_hz}")
        outside = [e.name for e in self.elements if not 0 <= e.index < self.observation_dim]
        if outside:
            raise ValueError(f"elements {', '.join(outside)} of {self.robot_id!r}: θ index outside the "
                             f"{self.observation_dim}-long observation")

    @property
    def action_dim(self) -> int:
        return len(self.action_low)

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.control_rate_hz


@runtime_checkable
class Robot(Protocol):
    """A robot the server can serve. Its methods are called from one thread at a time (the server
    holds a lock around them), so an implementation needs no locking of its own."""

    def spec(self) -> RobotSpec: ...

    def observe(self) -> np.ndarray:
        """The current state vector (float64, `spec().observation_dim` long)."""
        ...

    def act(self, action: np.ndarray) -> np.ndarray:
        """Apply one action (already clipped by the server) for one control period; the state after it."""
        ...

    def hold(self) -> None:
        """Hold the arm still where it is (the watchdog calls it when actions stop coming)."""
        ...

    def home(self) -> tuple[np.ndarray, int]:
        """Drive the arm home by itself; (the last state, the control ticks it took)."""
        ...

    def stop(self) -> None:
        """Stop moving now (a stop call, the server's shutdown)."""
        ...


@runtime_checkable
class ArrangeableRobot(Robot, Protocol):
    """A simulated robot that can also put its scene in a goal state (`spec().simulated` is True);
    a real robot does not implement `arrange`: a human puts its scene back."""

    def arrange(self, goal_state: int, seed: int | None) -> np.ndarray:
        """Put the elements in goal state `goal_state` (bit i = elements[i] open), arm home; `seed`,
        when given, reseeds the simulator first. The state after it."""
        ...
