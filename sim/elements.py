"""The articulated elements of the Relay-Policy-Learning kitchen that goal states are made of.

Joint indices and open values come from gymnasium-robotics 1.4.2
(`envs/franka_kitchen/kitchen_env.py`: OBS_ELEMENT_INDICES / OBS_ELEMENT_GOALS) and its MJCF
(`assets/kitchen_franka/kitchen_assets/*`). Each element is described by ONE joint coordinate θ
(the paper's θ_element, appendix "Reward Functions"): the knob's coupled burner slide (qpos 12) and
the light's coupled lamp slide (qpos 18) follow their primary joint through equality constraints
(`polycoef="0 174"` / `"0 14"` in oven_asset.xml), so they carry no extra information. `handle_site` is the MJCF site the hand grasps — its position is the
reward's x_element.
"""
from __future__ import annotations

from dataclasses import dataclass
import importlib.util
from functools import lru_cache
from pathlib import Path

import mujoco

# Located without importing gymnasium_robotics (its import registers every env and prints warnings).
KITCHEN_XML = (Path(importlib.util.find_spec("gymnasium_robotics").submodule_search_locations[0])
               / "envs/assets/kitchen_franka/kitchen_assets/kitchen_env_model.xml")


@dataclass(frozen=True)
class Element:
    name: str
    qpos: int  # index of the element's joint coordinate θ in MjData.qpos
    closed: float  # θ when closed / off
    open: float  # θ when open / on (the kitchen env's task goal)
    handle_site: str  # MJCF site grasped by the demonstrator; x_element of the reward
    handle_body: str  # body that carries the handle (moves with θ)
    coupled: tuple[int, float] | None = None  # (qpos index, ratio) of a joint tied to θ by an MJCF equality

    @property
    def span(self) -> float:
        """|open - closed|: the unit in which thresholds and ε are expressed."""
        return abs(self.open - self.closed)

    def value(self, bit: int) -> float:
        return self.open if bit else self.closed

    def is_open(self, theta: float) -> bool:
        """The appendix threshold: open when past halfway from closed to open."""
        return (theta - self.closed) / (self.open - self.closed) > 0.5


ELEMENTS: dict[str, Element] = {
    # slide cabinet: qpos 19, slides +x, range [0, 0.44]
    "slider": Element("slider", 19, 0.0, 0.37, "slide_site", "slidelink"),
    # right hinge-cabinet door (the only hinge the env's "hinge cabinet" task scores): qpos 21, range [0, 1.57]
    "cabinet": Element("cabinet", 21, 0.0, 1.45, "hinge_site2", "hingerightdoor"),
    # bottom burner knob (knob_Joint_2, qpos 11; qpos 12 is its coupled burner), range [-1.57, 0]
    "knob": Element("knob", 11, 0.0, -0.88, "knob2_site", "knob 2", (12, 1 / 174)),
    # microwave door: qpos 22, range [-2.094, 0]
    "microwave": Element("microwave", 22, 0.0, -0.75, "microhandle_site", "microdoorroot"),
    # overhead light switch: qpos 17 (qpos 18 is the coupled lamp), range [-0.7, 0]
    "light": Element("light", 17, 0.0, -0.69, "light_site", "lightswitchroot", (18, 1 / 14)),
}

DEFAULT_ELEMENTS: tuple[str, ...] = ("slider", "cabinet")


def parse_elements(names: str | tuple[str, ...] | list[str]) -> tuple[Element, ...]:
    """'slider,cabinet' or a sequence of names -> Element records (order kept: it fixes the goal bits)."""
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    names = list(names)
    if not names:
        raise ValueError("no elements given")
    unknown = [n for n in names if n not in ELEMENTS]
    if unknown:
        raise ValueError(f"unknown element(s) {', '.join(unknown)}; choose from {', '.join(ELEMENTS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"elements repeat: {', '.join(names)}")
    return tuple(ELEMENTS[n] for n in names)


@lru_cache(maxsize=1)
def _compiled_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(KITCHEN_XML))


@lru_cache(maxsize=None)
def joint_range(element: Element) -> tuple[float, float]:
    """The MJCF range of the element's joint θ (every element's joint is limited): where the scene can
    physically put it. The knob turns to -1.57 and the microwave opens to -2.09, past their open values."""
    model = _compiled_model()
    joint = next(j for j in range(model.njnt) if model.jnt_qposadr[j] == element.qpos)
    low, high = model.jnt_range[joint]
    return float(low), float(high)


def kitchen_model() -> mujoco.MjModel:
    """A fresh copy of the kitchen MjModel (compiled once per process: compiling takes ~0.3 s)."""
    return _compiled_model().__copy__()
