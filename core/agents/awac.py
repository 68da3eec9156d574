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

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from core.agents.actor_critic import ActorCritic, ActorCriticConfig
from core.agents.networks import draw


@dataclass
class AWACConfig(ActorCriticConfig):
    """Defaults are the paper's appendix table (the `paper` preset). The RL batch size (1024) and the
    pretraining steps (30,000) belong to the loop that samples batches (core.practice.PracticeSettings)."""

    beta: float = 30.0  # temperature: weights ∝ exp(A / β)

    def checks(self) -> dict[str, bool]:
        return {**super().checks(), "beta": self.beta > 0}


def advantage_weights(adv: torch.Tensor, beta: float) -> torch.Tensor:
    """w = B · softmax(A / β) over the batch (rlkit's normalize_over_batch, d3rlpy's AWAC).

    Why a batch softmax rather than CORL's clamped exp(A / β): softmax subtracts the batch maximum, so
    it cannot overflow for any advantage; it ignores a constant offset in A (a biased V estimate shifts
    every A equally); and the weights average to 1, so the actor's step size does not swing with the
    reward scale (our rewards are -20·distance per step, Q reaches the hundreds). A clamp instead
    flattens every large advantage to the same weight."""
    return F.softmax(adv / beta, dim=0) * adv.shape[0]


class AWAC(ActorCritic):
    """The paper's learner: the same AWAC step offline and in practice (`online` is ignored)."""

    kind = "awac"
    config_type = AWACConfig
    config: AWACConfig

    def update(self, batch: dict[str, torch.Tensor], online: bool = False) -> dict[str, float]:
        """One AWAC step. As in rlkit's AWAC trainer, the actor's advantages come from the critic
        before this step's critic update, which lets Q(s, a) be read off the critic's own forward pass
        (one ensemble forward fewer than computing it again after the step)."""
        critic_loss, q = self.critic_loss(batch)
        actor_loss, stats = self.weighted_likelihood(self.actor(batch["obs"]), batch, q)
        self.step(self.critic_optim, critic_loss)
        self.step(self.actor_optim, actor_loss)
        self.finish_update()
        return self.stats({"critic_loss": critic_loss, "actor_loss": actor_loss, "q_mean": q.mean(), **stats})

    def weighted_likelihood(self, dist: torch.distributions.Normal, batch: dict[str, torch.Tensor],
                            q: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """AWAC's actor loss -mean[w · log π(a | s, g)] for the policy `dist` at the batch's states, with
        Q(s, a) given (E, B); SAC reuses it as its behaviour-cloning term."""
        obs = batch["obs"]
        with torch.no_grad():
            v = self.critic(obs, draw(dist, self.generator)).min(0).values
            adv = q.detach().min(0).values - v
            weights = advantage_weights(adv, self.config.beta)
        log_prob = dist.log_prob(batch["action"]).sum(-1)
        return -(weights * log_prob).mean(), {"adv_mean": adv.mean(), "weight_max": weights.max(),
                                              "log_prob": log_prob.mean()}

    def critic_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """TD loss Σ_e mean (Q_e(s, a) - y)² against the target ensemble, and Q (E, B) with its graph."""
        with torch.no_grad():
            next_action = self.actor.sample(batch["next_obs"], self.generator)
            target_q = self.critic_target(batch["next_obs"], next_action).min(0).values
            y = self.config.reward_scale * batch["reward"] + self.discount(batch) * (1.0 - batch["done"]) * target_q
        q = self.critic(batch["obs"], batch["action"])
        return F.mse_loss(q, y.expand_as(q), reduction="none").mean(1).sum(), q
