"""The goal-conditioned low level π(a | s, g): AWAC (the paper's method) and BC (its imitation baseline).

Both take obs = concat(state, goal encoding) of size obs_dim and actions in [-1, 1]^act_dim, and share
one interface, so the practice loop holds either as an `Agent`.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np
import torch

from core.agents.awac import AWAC, AWACConfig
from core.agents.bc import BC, BCConfig


class Agent(Protocol):
    device: torch.device  # where its networks are; the batches it updates on must be there too

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]: ...

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray: ...

    def set_obs_normalization(self, obs: np.ndarray) -> None: ...

    def reseed(self, seed: int) -> None: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


def agent_from_state_dict(state: dict, device: str | torch.device = "cpu") -> AWAC | BC:
    """Rebuild whichever agent a checkpoint holds (its kind, sizes and config are stored in it), on
    `device` whichever device it was saved from."""
    kinds = {"awac": AWAC, "bc": BC}
    if state.get("kind") not in kinds:
        raise ValueError(f"not an agent checkpoint: kind={state.get('kind')!r}, expected one of {sorted(kinds)}")
    return kinds[state["kind"]].from_state_dict(state, device)


__all__ = ["AWAC", "AWACConfig", "BC", "BCConfig", "Agent", "agent_from_state_dict"]
