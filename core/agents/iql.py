"""Goal-conditioned implicit Q-learning (Kostrikov et al. 2021), a learner that fine-tunes: in CORL's
offline-to-online benchmark IQL rises when it keeps training on online data (antmaze 56.3 -> 78.5,
adroit 21.7 -> 45.0) where AWAC does not (18.1 -> 16.5, 22.8 -> 21.8).

    value:   L_V = mean |τ - 1(u < 0)| u²,   u = min_e Q̄_e(s, g, a) - V(s, g)     (expectile τ)
    critic:  y = scale·r + γ^h (1 - done) V(s', g),   L_Q = Σ_e mean (Q_e(s, g, a) - y)²
    actor:   L_π = -mean[ min(exp(β · (min_e Q̄_e(s, g, a) - V(s, g))), w_max) · log π(a | s, g) ]
    targets: Q̄ ← (1 - τ_polyak) Q̄ + τ_polyak Q

No action the data did not show is ever evaluated: V is an upper expectile of Q over the data's own
actions, so the critic cannot be pulled up by an actor's out-of-distribution query, the failure that
makes off-policy fine-tuning from demonstrations collapse. The same update runs offline and in
practice, as in the IQL paper's fine-tuning; only the actor's β may differ in practice
(`online_temperature`).

Settings: the IQL paper's kitchen ones are τ = 0.7 and β = 0.5 (its antmaze fine-tuning 0.9 and 10),
with rewards of 0-4 per step. The kitchen reward here is −20 × (hand distance + angle error) per step
(sim/task_space.py), so `reward_scale` 1/20 brings it to about one unit per step, where β means what it
meant there; w_max = 100 is the paper code's clip.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from core.agents.actor_critic import ActorCritic, ActorCriticConfig, Half, HalfResult
from core.agents.common import adam
from core.agents.networks import ValueNet


@dataclass
class IQLConfig(ActorCriticConfig):
    expectile: float = 0.7  # τ of the value's expectile regression (kitchen)
    temperature: float = 0.5  # β: actor weights exp(β · A) (kitchen)
    weight_max: float = 100.0  # the actor weights' clip
    value_lr: float = 3e-4
    reward_scale: float = 0.05  # −20 per metre and radian → −1
    # β of practice updates (None: `temperature`); the offline-RL control keeps `temperature`, as it
    # trains on as it pretrained
    online_temperature: float | None = None
    ONLINE_FIELDS = ("online_temperature",)

    def checks(self) -> dict[str, bool]:
        return {**super().checks(), "expectile": 0 < self.expectile < 1, "temperature": self.temperature > 0,
                "weight_max": self.weight_max > 0, "value_lr": self.value_lr > 0,
                "online_temperature": self.online_temperature is None or self.online_temperature > 0}


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """mean |τ - 1(u < 0)| u²: an asymmetric square that weighs u > 0 by τ and u < 0 by 1 - τ, so its
    minimiser V is the τ-expectile of the targets (τ = 0.5: the mean; τ → 1: their maximum)."""
    weight = torch.where(diff < 0, 1.0 - expectile, expectile)
    return (weight * diff.square()).mean()


class IQL(ActorCritic):
    kind = "iql"
    config_type = IQLConfig
    config: IQLConfig

    def __init__(self, obs_dim: int, act_dim: int, config: IQLConfig | None = None,
                 device: str | torch.device = "cpu", hand_handles: tuple[int, ...] = ()) -> None:
        super().__init__(obs_dim, act_dim, config, device, hand_handles)
        self.value = ValueNet(obs_dim, self.config.critic_hidden, self.proximity).to(self.device)
        self.value_optim = adam(self.value.parameters(), self.config.value_lr)

    def update(self, batch: dict[str, torch.Tensor], online: bool = False) -> dict[str, float]:
        halves = [half(batch) for half in self.update_halves(online)]
        for write, _ in halves:
            write()
        self.updates += 1
        return self.stats({k: v for _, stats in halves for k, v in stats.items()})

    def update_halves(self, online: bool = False) -> tuple[Half, Half]:
        """The update as two halves that write disjoint networks (core/split_update.py runs them on
        two processes): the critic's, which reads the value, and the value's with the actor's, which read
        the target critic. Each half makes its losses and their gradients from the networks as they were
        before this update and returns the writes (optimizer steps, target and weight average) to make
        once both have read, so split or in one process the update is the same arithmetic."""
        return self._critic_half, lambda batch: self._value_actor_half(batch, online)

    def _critic_half(self, batch: dict[str, torch.Tensor]) -> HalfResult:
        c = self.config
        with torch.no_grad():
            next_v = self.value(batch["next_obs"])
            y = c.reward_scale * batch["reward"] + self.discount(batch) * (1.0 - batch["done"]) * next_v
        q = self.critic(batch["obs"], batch["action"])
        critic_loss = F.mse_loss(q, y.expand_as(q), reduction="none").mean(1).sum()
        self.backward(self.critic_optim, critic_loss)

        def write() -> None:
            self.critic_optim.step()
            self.follow_critic()
        return write, {"critic_loss": critic_loss, "q_mean": q.mean()}

    def _value_actor_half(self, batch: dict[str, torch.Tensor], online: bool) -> HalfResult:
        c = self.config
        obs, action = batch["obs"], batch["action"]
        with torch.no_grad():
            q_target = self.critic_target(obs, action).min(0).values
        v = self.value(obs)
        adv = q_target - v
        value_loss = expectile_loss(adv, c.expectile)
        beta = c.online_temperature if online and c.online_temperature is not None else c.temperature
        weights = torch.exp(beta * adv.detach()).clamp(max=c.weight_max)
        log_prob = self.actor.log_prob(obs, action)
        actor_loss = -(weights * log_prob).mean()
        self.backward(self.value_optim, value_loss)
        self.backward(self.actor_optim, actor_loss)

        def write() -> None:
            self.value_optim.step()
            self.actor_optim.step()
            self.follow_actor()
        return write, {"value_loss": value_loss, "actor_loss": actor_loss, "v_mean": v.mean(), "adv_mean": adv.mean(),
                       "weight_max": weights.max(), "log_prob": log_prob.mean()}

    def networks(self) -> list[torch.nn.Module]:
        return [*super().networks(), self.value]

    def parts(self) -> dict:
        return {**super().parts(), "value": self.value, "value_optim": self.value_optim}
