"""What the goal-conditioned RL learners share (AWAC, IQL, SAC): a Gaussian actor, a Q ensemble with its
target copy, an optional weight average of the actor that acts, their optimizers, and checkpoints.

Each learner is one `update(batch, online)` on top of this: `online` is False for pretraining and the
offline-RL control (the demonstrations alone) and True for practice updates, so a learner may fine-tune
with another rule than it pretrained with (SAC pretrains with AWAC's rule, core/agents/sac.py).
"""
from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from core.agents.common import (Seeded, act_with, adam, check_shape, obs_statistics, proximity_of, require,
                                resolve_device)
from core.agents.networks import EnsembleQ, GaussianActor


# One half of an update split in two (IQL.update_halves): from a batch, the losses' gradients and the
# writes to make once both halves have read the networks, with the half's statistics.
HalfResult = tuple[Callable[[], None], dict[str, torch.Tensor]]
Half = Callable[[dict[str, torch.Tensor]], HalfResult]


@dataclass
class ActorCriticConfig:
    """Fields every learner has. Defaults are the paper's appendix table (the `paper` preset)."""

    actor_hidden: tuple[int, ...] = (256, 256)  # policy MLP, ReLU
    critic_hidden: tuple[int, ...] = (512, 512)  # each Q MLP, ReLU
    n_critics: int = 2  # twin Q with target copies
    actor_lr: float = 3e-4  # policy learning rate
    critic_lr: float = 3e-4  # Q learning rate
    actor_weight_decay: float = 1e-4  # policy weight decay (Q weight decay is 0)
    gamma: float = 0.99  # discount
    tau: float = 5e-3  # target network Polyak rate
    reward_scale: float = 1.0  # reward scaling
    std_min: float = 1e-5  # standard deviation lower bound of the Gaussian policy
    std_max: float = 1.0  # upper bound: actions span [-1, 1], a wider σ only clips
    # Not in the paper (0 = off, its algorithm exactly): the decay of an exponential moving average of
    # the actor's weights, which then acts (practice and evaluation) in place of the last iterate.
    # Why: the last iterate's long-horizon success swings between checkpoints 3,000 updates apart
    # (0.0 → 0.5 → 0.0 on one seed, docs/design.md, "The actor's weight average"); the average damps that SGD noise.
    actor_ema: float = 0.0
    critic_layer_norm: bool = False  # LayerNorm in the critics (core.agents.networks.EnsembleQ)
    # Not in the paper (0 = off): the length scale, m, of the hand-to-handle features every network also
    # takes (core.agents.networks.HandleProximity); the agent is then built with the observation's
    # `hand_handles` indices.
    proximity_scale: float = 0.0
    # The fields only practice updates (`update(online=True)`) read, and no checkpoint holds: the
    # pretrained policy does not depend on them, so its cache key leaves them out
    # (app.assembly.pretrained_cache) and a sweep of them starts every run from one pretrained policy.
    ONLINE_FIELDS: ClassVar[tuple[str, ...]] = ()

    def pretraining_fields(self) -> dict:
        """The config as plain values, less ONLINE_FIELDS: what a pretrained policy depends on."""
        return {k: v for k, v in asdict(self).items() if k not in self.ONLINE_FIELDS}

    def __post_init__(self) -> None:
        self.actor_hidden, self.critic_hidden = tuple(self.actor_hidden), tuple(self.critic_hidden)
        require(self, self.checks())

    def checks(self) -> dict[str, bool]:
        """Field name -> whether its value is valid; learners add their own."""
        return {
            "actor_lr": self.actor_lr > 0, "critic_lr": self.critic_lr > 0, "reward_scale": self.reward_scale > 0,
            "gamma": 0 <= self.gamma <= 1, "tau": 0 < self.tau <= 1, "n_critics": self.n_critics >= 1,
            "std_min": 0 < self.std_min < self.std_max, "actor_ema": 0 <= self.actor_ema < 1,
            "actor_weight_decay": self.actor_weight_decay >= 0, "proximity_scale": self.proximity_scale >= 0,
            "critic_hidden": len(self.critic_hidden) >= 1 and min(self.critic_hidden) >= 1,
            "actor_hidden": all(h >= 1 for h in self.actor_hidden),
        }


class ActorCritic(Seeded):
    """Actor, Q ensemble, target ensemble and their optimizers; `update` is the learner's. Batches are
    dicts (obs, action, reward, next_obs, done and optionally horizon, as ReplayBuffer.sample returns)
    on `device` (networks are built on the CPU and moved there, so a seed gives the same initial
    weights on every device). `hand_handles`: the observation indices of the hand's position and of each
    handle's (TaskSpace.hand_handles), needed when config.proximity_scale > 0."""

    kind: ClassVar[str]
    config_type: ClassVar[type[ActorCriticConfig]]

    def __init__(self, obs_dim: int, act_dim: int, config: ActorCriticConfig | None = None,
                 device: str | torch.device = "cpu", hand_handles: tuple[int, ...] = ()) -> None:
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.config = c = config or self.config_type()
        self.device = resolve_device(device)
        self.hand_handles = tuple(hand_handles)
        self.proximity = proximity_of(c.proximity_scale, self.hand_handles, obs_dim)
        self.actor = GaussianActor(obs_dim, act_dim, c.actor_hidden, c.std_min, c.std_max,
                                   self.proximity).to(self.device)
        self.critic = EnsembleQ(obs_dim, act_dim, c.critic_hidden, c.n_critics,
                                layer_norm=c.critic_layer_norm, proximity=self.proximity).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        # The policy that acts: the actor itself, or its weight average (ActorCriticConfig.actor_ema).
        self.acting_actor = copy.deepcopy(self.actor).requires_grad_(False) if c.actor_ema else self.actor
        self.actor_optim = adam(self.actor.parameters(), c.actor_lr, c.actor_weight_decay)
        self.critic_optim = adam(self.critic.parameters(), c.critic_lr)
        self.updates = 0
        self.reseed(0)

    def update(self, batch: dict[str, torch.Tensor], online: bool = False) -> dict[str, float]:
        raise NotImplementedError

    # -- pieces of an update -------------------------------------------------------------------------
    def discount(self, batch: dict[str, torch.Tensor]) -> torch.Tensor | float:
        """γ^h: h is the batch's `horizon` (n-step practice transitions, core.replay.n_step_returns), else 1."""
        return self.config.gamma ** batch["horizon"] if "horizon" in batch else self.config.gamma

    @staticmethod
    def backward(optim: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        """The gradients of `loss` for `optim`'s parameters, none left from before."""
        optim.zero_grad(set_to_none=True)
        loss.backward()

    @classmethod
    def step(cls, optim: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        cls.backward(optim, loss)
        optim.step()

    def follow_critic(self) -> None:
        """The target critic follows the critic (Polyak)."""
        soft_update(self.critic_target, self.critic, self.config.tau)

    def follow_actor(self) -> None:
        """The acting weight average follows the actor, where there is one."""
        if self.acting_actor is not self.actor:
            soft_update(self.acting_actor, self.actor, 1.0 - self.config.actor_ema)

    def finish_update(self) -> None:
        """After every update: the target critic and the acting average follow, the count goes up."""
        self.follow_critic()
        self.follow_actor()
        self.updates += 1

    @staticmethod
    def stats(values: dict[str, torch.Tensor]) -> dict[str, float]:
        """Loss tensors as floats in one device sync, not one per value."""
        return dict(zip(values, torch.stack([v.detach().float() for v in values.values()]).tolist()))

    # -- acting and state ----------------------------------------------------------------------------
    def networks(self) -> list[nn.Module]:
        """Every network with an input normalizer."""
        return [self.actor, self.acting_actor, self.critic, self.critic_target]

    def set_obs_normalization(self, obs: np.ndarray) -> None:
        """Normalize every network's input by the statistics of `obs` (N, obs_dim), e.g. the relabelled
        demonstrations, once before training; the statistics travel in the state_dict."""
        mean, std = obs_statistics(obs)
        for net in {id(n): n for n in self.networks()}.values():
            net.normalizer.set(mean, std)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions in [-1, 1] for one observation (obs_dim,) or a batch (N, obs_dim); same leading shape."""
        return act_with(self.acting_actor, obs, deterministic, self.generator)

    def parts(self) -> dict[str, nn.Module | torch.optim.Optimizer]:
        """What a checkpoint holds, by key; learners add theirs."""
        return {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target,
                "actor_optim": self.actor_optim, "critic_optim": self.critic_optim}

    def state_dict(self) -> dict:
        """Everything needed to resume training exactly: weights, target weights, optimizer moments."""
        return {"kind": self.kind, "obs_dim": self.obs_dim, "act_dim": self.act_dim, "config": asdict(self.config),
                "hand_handles": list(self.hand_handles),
                **{k: part.state_dict() for k, part in self.parts().items()}, "updates": self.updates,
                **self._generator_state(),
                **({"actor_ema": self.acting_actor.state_dict()} if self.acting_actor is not self.actor else {})}

    def load_state_dict(self, state: dict) -> None:
        check_shape(state, self.kind, self.obs_dim, self.act_dim)
        for key, part in self.parts().items():
            part.load_state_dict(state[key])
        if self.acting_actor is not self.actor:
            self.acting_actor.load_state_dict(state.get("actor_ema", state["actor"]))
        self.updates = int(state["updates"])
        self._load_generator(state)

    @classmethod
    def from_state_dict(cls, state: dict, device: str | torch.device = "cpu") -> "ActorCritic":
        agent = cls(state["obs_dim"], state["act_dim"], cls.config_type(**state["config"]), device,
                    tuple(state.get("hand_handles", ())))
        agent.load_state_dict(state)
        return agent


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging θ̄ ← (1 - τ) θ̄ + τ θ."""
    for t, s in zip(target.parameters(), source.parameters()):
        t.lerp_(s, tau)
