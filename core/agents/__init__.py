"""The goal-conditioned low level π(a | s, g): the RL learners AWAC (the paper's method), IQL and SAC
(fine-tuning learners, docs/agents.md), and BC (the paper's imitation baseline).

All take obs = concat(state, goal encoding) of size obs_dim and actions in [-1, 1]^act_dim, and share
one interface, so the practice loop holds any of them as an `Agent`.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np
import torch

from core.agents.actor_critic import ActorCritic, ActorCriticConfig
from core.agents.awac import AWAC, AWACConfig
from core.agents.bc import BC, BCConfig
from core.agents.iql import IQL, IQLConfig
from core.agents.sac import SAC, SACConfig

# The RL learners by name (core.config.LearnerName, RunConfig.learner)
LEARNERS: dict[str, type[ActorCritic]] = {"awac": AWAC, "iql": IQL, "sac": SAC}


class Agent(Protocol):
    device: torch.device  # where its networks are; the batches it updates on must be there too

    def update(self, batch: dict[str, torch.Tensor], online: bool = False) -> dict[str, float]:
        """One gradient step; `online`: a practice update (else pretraining or the offline control)."""

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray: ...

    def set_obs_normalization(self, obs: np.ndarray) -> None: ...

    def reseed(self, seed: int) -> None: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


def make_learner(name: str, obs_dim: int, act_dim: int, config: ActorCriticConfig,
                 device: str | torch.device = "cpu", hand_handles: tuple[int, ...] = ()) -> ActorCritic:
    """The RL learner `name` with `config` (of its own config type); `hand_handles` as ActorCritic's."""
    cls = LEARNERS[name]
    if not isinstance(config, cls.config_type):
        raise ValueError(f"learner {name!r} takes a {cls.config_type.__name__}, got {type(config).__name__}")
    return cls(obs_dim, act_dim, config, device, hand_handles)


def agent_from_state_dict(state: dict, device: str | torch.device = "cpu") -> ActorCritic | BC:
    """Rebuild whichever agent a checkpoint holds (its kind, sizes and config are stored in it), on
    `device` whichever device it was saved from."""
    kinds: dict[str, type] = {**LEARNERS, "bc": BC}
    if state.get("kind") not in kinds:
        raise ValueError(f"not an agent checkpoint: kind={state.get('kind')!r}, expected one of {sorted(kinds)}")
    return kinds[state["kind"]].from_state_dict(state, device)


__all__ = ["AWAC", "AWACConfig", "IQL", "IQLConfig", "SAC", "SACConfig", "BC", "BCConfig", "ActorCritic",
           "ActorCriticConfig", "LEARNERS", "Agent", "agent_from_state_dict", "make_learner"]
