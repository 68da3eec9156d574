"""Goal-conditioned AWAC (Nair et al. 2020), the low level of DBAP (paper, method section "AWAC" and
Algorithm 2: pretrain on the relabelled demonstrations, then keep updating during practice).

    critic:  y = scale·r + γ^h (1 - done) · min_e Q̄_e(s', g, a'),  a' ~ π(· | s', g)
             (h = the transition's horizon: 1, or k for an n-step transition, core.replay.n_step_returns)
             L_Q = Σ_e mean (Q_e(s, g, a) - y)²
    actor:   A = min_e Q_e(s, g, a) - min_e Q_e(s, g, a^π),      a^π ~ π(· | s, g)
             L_π = -mean_batch[ w · log π(a | s, g) ],  w = B · softmax_batch(A / β)
    targets: Q̄ ← (1 - τ) Q̄ + τ Q

Every network input is obs = concat(state, goal encoding) (see core.agents.networks).

The temperature: the paper writes the weight as exp(A / λ) and its appendix lists "Temperature (β) 30",
so β is the paper's λ and divides the advantage (as in rlkit's AWAC trainer, the AWAC authors' code).
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from core.agents.common import Seeded, act_with, adam, check_shape, obs_statistics, require, resolve_device
from core.agents.networks import EnsembleQ, GaussianActor, draw


@dataclass
class AWACConfig:
    """Defaults are the paper's appendix table (the `paper` preset). The RL batch size (1024) and the
    pretraining steps (30,000) belong to the loop that samples batches (core.practice.PracticeSettings)."""

    actor_hidden: tuple[int, ...] = (256, 256)  # policy MLP, ReLU
    critic_hidden: tuple[int, ...] = (512, 512)  # each Q MLP, ReLU
    n_critics: int = 2  # twin Q with target copies; min over them for targets and advantages
    actor_lr: float = 3e-4  # policy learning rate
    critic_lr: float = 3e-4  # Q learning rate
    actor_weight_decay: float = 1e-4  # policy weight decay (Q weight decay is 0)
    gamma: float = 0.99  # discount
    tau: float = 5e-3  # target network Polyak rate
    beta: float = 30.0  # temperature: weights ∝ exp(A / β)
    reward_scale: float = 1.0  # reward scaling
    std_min: float = 1e-5  # standard deviation lower bound of the Gaussian policy
    std_max: float = 1.0  # upper bound: actions span [-1, 1], a wider σ only clips
    # Not in the paper (0 = off, its algorithm exactly): the decay of an exponential moving average of
    # the actor's weights, which then acts (practice and evaluation) in place of the last iterate.
    # Why: the last iterate's long-horizon success swings between checkpoints 3,000 updates apart
    # (0.0 → 0.5 → 0.0 on one seed, docs/design.md, "The actor's weight average"); the average damps that SGD noise.
    actor_ema: float = 0.0

    def __post_init__(self) -> None:
        self.actor_hidden, self.critic_hidden = tuple(self.actor_hidden), tuple(self.critic_hidden)
        require(self, {
            "actor_lr": self.actor_lr > 0, "critic_lr": self.critic_lr > 0, "beta": self.beta > 0,
            "gamma": 0 <= self.gamma <= 1, "tau": 0 < self.tau <= 1, "n_critics": self.n_critics >= 1,
            "std_min": 0 < self.std_min < self.std_max, "actor_ema": 0 <= self.actor_ema < 1,
            "actor_weight_decay": self.actor_weight_decay >= 0,
            "critic_hidden": len(self.critic_hidden) >= 1 and min(self.critic_hidden) >= 1,
            "actor_hidden": all(h >= 1 for h in self.actor_hidden),
        })


def advantage_weights(adv: torch.Tensor, beta: float) -> torch.Tensor:
    """w = B · softmax(A / β) over the batch (rlkit's normalize_over_batch, d3rlpy's AWAC).

    Why a batch softmax rather than CORL's clamped exp(A / β): softmax subtracts the batch maximum, so
    it cannot overflow for any advantage; it ignores a constant offset in A (a biased V estimate shifts
    every A equally); and the weights average to 1, so the actor's step size does not swing with the
    reward scale (our rewards are -20·distance per step, Q reaches the hundreds). A clamp instead
    flattens every large advantage to the same weight."""
    return F.softmax(adv / beta, dim=0) * adv.shape[0]


class AWAC(Seeded):
    """Actor, twin-Q ensemble, target ensemble and their optimizers. `update` is one gradient step on
    a batch dict (obs, action, reward, next_obs, done and optionally horizon — as ReplayBuffer.sample returns)
    whose tensors are on `device` (the networks are built on the CPU and moved there, so a seed gives the
    same initial weights on every device)."""

    def __init__(self, obs_dim: int, act_dim: int, config: AWACConfig | None = None,
                 device: str | torch.device = "cpu") -> None:
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.config = c = config or AWACConfig()
        self.device = resolve_device(device)
        self.actor = GaussianActor(obs_dim, act_dim, c.actor_hidden, c.std_min, c.std_max).to(self.device)
        self.critic = EnsembleQ(obs_dim, act_dim, c.critic_hidden, c.n_critics).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        # The policy that acts: the actor itself, or its weight average (AWACConfig.actor_ema).
        self.acting_actor = copy.deepcopy(self.actor).requires_grad_(False) if c.actor_ema else self.actor
        self.actor_optim = adam(self.actor.parameters(), c.actor_lr, c.actor_weight_decay)
        self.critic_optim = adam(self.critic.parameters(), c.critic_lr)
        self.updates = 0
        self.reseed(0)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One AWAC step. As in rlkit's AWAC trainer, the actor's advantages come from the critic
        before this step's critic update, which lets Q(s, a) be read off the critic's own forward pass
        (one ensemble forward fewer than computing it again after the step)."""
        obs, action = batch["obs"], batch["action"]
        critic_loss, q = self.critic_loss(batch)

        dist = self.actor(obs)
        with torch.no_grad():
            v = self.critic(obs, draw(dist, self.generator)).min(0).values
            adv = q.detach().min(0).values - v
            weights = advantage_weights(adv, self.config.beta)
        log_prob = dist.log_prob(action).sum(-1)
        actor_loss = -(weights * log_prob).mean()

        self.critic_optim.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optim.step()
        self.actor_optim.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optim.step()
        soft_update(self.critic_target, self.critic, self.config.tau)
        if self.acting_actor is not self.actor:
            soft_update(self.acting_actor, self.actor, 1.0 - self.config.actor_ema)
        self.updates += 1

        stats = {"critic_loss": critic_loss, "actor_loss": actor_loss, "q_mean": q.mean(), "adv_mean": adv.mean(),
                 "weight_max": weights.max(), "log_prob": log_prob.mean()}
        return dict(zip(stats, torch.stack(list(stats.values())).detach().tolist()))  # one sync, not six

    def critic_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """TD loss Σ_e mean (Q_e(s, a) - y)² against the target ensemble, and Q (E, B) with its graph."""
        c = self.config
        with torch.no_grad():
            next_action = self.actor.sample(batch["next_obs"], self.generator)
            target_q = self.critic_target(batch["next_obs"], next_action).min(0).values
            discount = c.gamma ** batch["horizon"] if "horizon" in batch else c.gamma
            y = c.reward_scale * batch["reward"] + discount * (1.0 - batch["done"]) * target_q
        q = self.critic(batch["obs"], batch["action"])
        return F.mse_loss(q, y.expand_as(q), reduction="none").mean(1).sum(), q

    def set_obs_normalization(self, obs: np.ndarray) -> None:
        """Normalize every network's input by the statistics of `obs` (N, obs_dim), e.g. the relabelled
        demonstrations, once before training; the statistics travel in the state_dict."""
        mean, std = obs_statistics(obs)
        for net in {self.actor, self.acting_actor, self.critic, self.critic_target}:
            net.normalizer.set(mean, std)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions in [-1, 1] for one observation (obs_dim,) or a batch (N, obs_dim); same leading shape."""
        return act_with(self.acting_actor, obs, deterministic, self.generator)

    def state_dict(self) -> dict:
        """Everything needed to resume training exactly: weights, target weights, optimizer moments."""
        return {
            "kind": "awac", "obs_dim": self.obs_dim, "act_dim": self.act_dim, "config": asdict(self.config),
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(), "actor_optim": self.actor_optim.state_dict(),
            "critic_optim": self.critic_optim.state_dict(), "updates": self.updates, **self._generator_state(),
            **({"actor_ema": self.acting_actor.state_dict()} if self.acting_actor is not self.actor else {}),
        }

    def load_state_dict(self, state: dict) -> None:
        check_shape(state, "awac", self.obs_dim, self.act_dim)
        self.actor.load_state_dict(state["actor"])
        if self.acting_actor is not self.actor:
            self.acting_actor.load_state_dict(state.get("actor_ema", state["actor"]))
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_optim.load_state_dict(state["actor_optim"])
        self.critic_optim.load_state_dict(state["critic_optim"])
        self.updates = int(state["updates"])
        self._load_generator(state)

    @classmethod
    def from_state_dict(cls, state: dict, device: str | torch.device = "cpu") -> "AWAC":
        agent = cls(state["obs_dim"], state["act_dim"], AWACConfig(**state["config"]), device)
        agent.load_state_dict(state)
        return agent


@torch.no_grad()
def soft_update(target: torch.nn.Module, source: torch.nn.Module, tau: float) -> None:
    """Polyak averaging θ̄ ← (1 - τ) θ̄ + τ θ."""
    for t, s in zip(target.parameters(), source.parameters()):
        t.lerp_(s, tau)
