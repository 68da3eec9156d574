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

An anchor against forgetting (`anchor_weight` λ > 0, practice only, not in the IQL paper):

    L_π += λ · w̄ · mean KL(π_0(· | s, g) ‖ π(· | s, g)),   w̄ = mean of the actor's weights (no gradient)

π_0 is the acting policy as practice found it (the pretrained one), kept frozen. Why: practice on four
elements lost what pretraining had (0.81 → 0.53 in 200 episodes, results/screens/fourel_seed0.json); the
weights exp(β · A) at β = 10 put the actor's step on few transitions of a critic that practice is still
moving. Measured (docs/design.md, "The practice actor's anchor"): four elements +0.14 at λ = 1 and +0.16
at λ = 0.3 over 96 tasks; three elements' seed 1 −0.08 and −0.02, so it is off by default. For a
Gaussian actor the KL's gradient in μ is (μ − μ_0)/σ², the weighted likelihood's w (μ − a)/σ², so scaled
by w̄ the anchor is λ times the pull of one transition of mean weight: λ = 1 holds the actor about halfway
between π_0 and where the advantages lead, whatever β and the advantages' spread.

Settings: the IQL paper's kitchen ones are τ = 0.7 and β = 0.5 (its antmaze fine-tuning 0.9 and 10),
with rewards of 0-4 per step. The kitchen reward here is −20 × (hand distance + angle error) per step
(sim/task_space.py), so `reward_scale` 1/20 brings it to about one unit per step, where β means what it
meant there; w_max = 100 is the paper code's clip.
"""
from __future__ import annotations

import copy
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
    anchor_weight: float = 0.0  # λ of the practice actor's KL to the policy practice started from (0: off)
    ONLINE_FIELDS = ("online_temperature", "anchor_weight")

    def checks(self) -> dict[str, bool]:
        return {**super().checks(), "expectile": 0 < self.expectile < 1, "temperature": self.temperature > 0,
                "weight_max": self.weight_max > 0, "value_lr": self.value_lr > 0,
                "online_temperature": self.online_temperature is None or self.online_temperature > 0,
                "anchor_weight": self.anchor_weight >= 0}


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
        self.anchor: torch.nn.Module | None = None  # π_0 of the anchor, made at the first practice update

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
        once both have read, so split or in one process the update is the same arithmetic. The anchor is
        taken here, before a split sends the agent to its helper, so both processes hold the same π_0."""
        if online and self.config.anchor_weight and self.anchor is None:
            self.anchor = copy.deepcopy(self.acting_actor).requires_grad_(False)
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
        dist = self.actor(obs)
        log_prob = dist.log_prob(action).sum(-1)
        actor_loss = -(weights * log_prob).mean()
        anchor = {}
        if online and self.anchor is not None:
            with torch.no_grad():
                start = self.anchor(obs)
            kl = torch.distributions.kl_divergence(start, dist).sum(-1).mean()
            actor_loss = actor_loss + c.anchor_weight * weights.mean() * kl
            anchor = {"anchor_kl": kl}
        self.backward(self.value_optim, value_loss)
        self.backward(self.actor_optim, actor_loss)

        def write() -> None:
            self.value_optim.step()
            self.actor_optim.step()
            self.follow_actor()
        return write, {"value_loss": value_loss, "actor_loss": actor_loss, "v_mean": v.mean(), "adv_mean": adv.mean(),
                       "weight_max": weights.max(), "log_prob": log_prob.mean(), **anchor}

    def networks(self) -> list[torch.nn.Module]:
        return [*super().networks(), self.value]

    def parts(self) -> dict:
        anchor = {} if self.anchor is None else {"anchor": self.anchor}
        return {**super().parts(), "value": self.value, "value_optim": self.value_optim, **anchor}

    def load_state_dict(self, state: dict) -> None:
        """A checkpoint made in practice holds the anchor; one made before it (pretraining) does not."""
        self.anchor = copy.deepcopy(self.actor).requires_grad_(False) if "anchor" in state else None
        super().load_state_dict(state)
