"""Goal-conditioned behaviour cloning, the paper's imitation baseline (appendix table: (256, 256),
30,000 training steps): maximum likelihood of the demonstrated action under the same Gaussian policy
AWAC uses, i.e. AWAC's actor update with every advantage weight equal to 1 and no critic.

The paper gives only the sizes and steps; learning rate, weight decay and σ bounds are AWAC's so the
two low levels differ only in the weighting.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from core.agents.common import (Seeded, act_with, adam, check_shape, obs_statistics, proximity_of, require,
                                resolve_device)
from core.agents.networks import GaussianActor


@dataclass
class BCConfig:
    hidden: tuple[int, ...] = (256, 256)  # policy MLP, ReLU (appendix)
    lr: float = 3e-4  # as AWAC's policy
    weight_decay: float = 1e-4  # as AWAC's policy
    std_min: float = 1e-5  # standard deviation lower bound, as AWAC's policy
    std_max: float = 1.0
    proximity_scale: float = 0.0  # hand-to-handle features, as core.agents.actor_critic.ActorCriticConfig's

    def __post_init__(self) -> None:
        self.hidden = tuple(self.hidden)
        require(self, {"lr": self.lr > 0, "weight_decay": self.weight_decay >= 0,
                       "proximity_scale": self.proximity_scale >= 0,
                       "std_min": 0 < self.std_min < self.std_max,
                       "hidden": all(h >= 1 for h in self.hidden)})


class BC(Seeded):
    """Same interface as AWAC: update(batch) -> losses, act(obs, deterministic), state_dict(), `device`."""

    def __init__(self, obs_dim: int, act_dim: int, config: BCConfig | None = None,
                 device: str | torch.device = "cpu", hand_handles: tuple[int, ...] = ()) -> None:
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.config = c = config or BCConfig()
        self.device = resolve_device(device)
        self.hand_handles = tuple(hand_handles)
        self.actor = GaussianActor(obs_dim, act_dim, c.hidden, c.std_min, c.std_max,
                                   proximity_of(c.proximity_scale, self.hand_handles, obs_dim)).to(self.device)
        self.optim = adam(self.actor.parameters(), c.lr, c.weight_decay)
        self.updates = 0
        self.reseed(0)

    def update(self, batch: dict[str, torch.Tensor], online: bool = False) -> dict[str, float]:
        """One step of -mean log π(a | s, g); only obs and action of the batch are used (the same step
        offline and online; the practice loop makes no BC updates in practice)."""
        log_prob = self.actor.log_prob(batch["obs"], batch["action"])
        loss = -log_prob.mean()
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        self.optim.step()
        self.updates += 1
        return {"bc_loss": loss.item()}

    def set_obs_normalization(self, obs: np.ndarray) -> None:
        """As AWAC.set_obs_normalization: the policy input normalized by the statistics of `obs`."""
        self.actor.normalizer.set(*obs_statistics(obs))

    @property
    def acting_actor(self) -> GaussianActor:
        """The network that acts (an RL learner's may be its actor's weight average)."""
        return self.actor

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions in [-1, 1] for one observation (obs_dim,) or a batch (N, obs_dim)."""
        return act_with(self.actor, obs, deterministic, self.generator)

    def state_dict(self) -> dict:
        return {"kind": "bc", "obs_dim": self.obs_dim, "act_dim": self.act_dim, "config": asdict(self.config),
                "hand_handles": list(self.hand_handles),
                "actor": self.actor.state_dict(), "optim": self.optim.state_dict(), "updates": self.updates,
                **self._generator_state()}

    def load_state_dict(self, state: dict) -> None:
        check_shape(state, "bc", self.obs_dim, self.act_dim)
        self.actor.load_state_dict(state["actor"])
        self.optim.load_state_dict(state["optim"])
        self.updates = int(state["updates"])
        self._load_generator(state)

    @classmethod
    def from_state_dict(cls, state: dict, device: str | torch.device = "cpu") -> "BC":
        agent = cls(state["obs_dim"], state["act_dim"], BCConfig(**state["config"]), device,
                    tuple(state.get("hand_handles", ())))
        agent.load_state_dict(state)
        return agent
