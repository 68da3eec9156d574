"""The simulated kitchen: elements, task space, reset-free env, scripted play demonstrations.

`sim.make_env(elements, goal_encoding="onehot", seed=0)` is the factory; it is imported lazily so
that `sim.dataset` stays importable without MuJoCo being loaded.
"""
from __future__ import annotations

from typing import Any

__all__ = ["make_env"]


def __getattr__(name: str) -> Any:
    if name == "make_env":
        from sim.env import make_env

        return make_env
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
