"""SAC fine-tuning from an AWAC-pretrained actor and critic, in the style of RLPD and HIL-SERL, which
reach near-perfect real-robot success in 1-2.5 hours this way: two LayerNorm critics, an initial
temperature of 1e-2, no entropy term in the critic's backup, and (the loop's side,
`PracticeSettings.demo_fraction`) batches drawn half from the demonstrations, half from practice.

    offline (pretraining, the offline-RL control): AWAC's update (core/agents/awac.py), on LayerNorm critics
    online (practice):
      critic:  y = scale·r + γ^h (1 - done) · min_e Q̄_e(s', g, a'),  a' ~ π(· | s', g)    (no -α log π)
      actor:   L_π = mean[ α log π(ã | s, g) - mean_e Q_e(s, g, ã) ],  ã = μ + σ ε  (reparameterized),
               every `actor_every` critic steps (HIL-SERL's critic-to-actor ratio)
      α:       L_α = -mean[ log α · (log π(ã | s, g) + H̄) ],  H̄ = -act_dim / 2 unless set
      with `bc_weight` λ > 0 (TD3+BC's regulariser, with AWAC's weights so failed practice is not copied):
               L_π = mean[ α log π(ã) - mean_e Q_e(s, g, ã) ] / mean|Q(s, g, ã)| + λ · L_AWAC(π)

Why pretrain with AWAC: SAC's actor climbs the critic's gradient, which is only right near the data;
an AWAC critic is trained toward the policy's own actions on the demonstrations, so practice starts
from an actor that already works and a critic whose target (min Q̄ at a' ~ π) is the one SAC keeps.
The critic's backup is AWAC's, unchanged, so switching rules moves only the actor's objective.
Why the optional BC term: without it the actor left the demonstrated actions within 50 episodes on
three elements (single toggles from home 0.68 → 0.03, docs/design.md "Fine-tuning learners"), warm-up or
not; dividing the SAC loss by |Q| (TD3+BC) makes λ a share of the step whatever Q's scale.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from core.agents.awac import AWAC, AWACConfig
from core.agents.common import adam


@dataclass
class SACConfig(AWACConfig):
    critic_layer_norm: bool = True  # RLPD / HIL-SERL
    initial_temperature: float = 1e-2  # α at the start of practice (HIL-SERL)
    target_entropy: float | None = None  # H̄; None: -act_dim / 2 (HIL-SERL)
    temperature_lr: float = 3e-4
    actor_every: int = 2  # critic steps per actor step in practice (HIL-SERL's cta_ratio 2)
    bc_weight: float = 0.0  # λ of the AWAC-weighted likelihood in the online actor loss (0: SAC's alone)
    # (initial_temperature and temperature_lr are not: the checkpoint holds α and its optimizer)
    ONLINE_FIELDS = ("target_entropy", "actor_every", "bc_weight")

    def checks(self) -> dict[str, bool]:
        return {**super().checks(), "initial_temperature": self.initial_temperature > 0,
                "temperature_lr": self.temperature_lr > 0, "actor_every": self.actor_every >= 1,
                "bc_weight": self.bc_weight >= 0}


class SAC(AWAC):
    kind = "sac"
    config_type = SACConfig
    config: SACConfig

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig | None = None,
                 device: str | torch.device = "cpu", hand_handles: tuple[int, ...] = ()) -> None:
        super().__init__(obs_dim, act_dim, config, device, hand_handles)
        c = self.config
        self.log_alpha = torch.nn.Parameter(torch.tensor(math.log(c.initial_temperature), device=self.device))
        self.alpha_optim = adam([self.log_alpha], c.temperature_lr)
        self.target_entropy = -act_dim / 2 if c.target_entropy is None else c.target_entropy
        self.online_updates = 0

    def update(self, batch: dict[str, torch.Tensor], online: bool = False) -> dict[str, float]:
        """AWAC's step offline; SAC's in practice."""
        if not online:
            return super().update(batch)
        critic_loss, q = self.critic_loss(batch)
        self.step(self.critic_optim, critic_loss)
        stats = {"critic_loss": critic_loss, "q_mean": q.mean()}
        if self.online_updates % self.config.actor_every == 0:
            stats.update(self._actor_and_temperature_step(batch, q))
        self.online_updates += 1
        self.finish_update()
        return self.stats(stats)

    def _actor_and_temperature_step(self, batch: dict[str, torch.Tensor], q: torch.Tensor) -> dict[str, torch.Tensor]:
        obs = batch["obs"]
        dist = self.actor(obs)
        noise = torch.randn(dist.loc.shape, generator=self.generator, device=self.device)
        action = dist.loc + dist.scale * noise  # reparameterized: the gradient reaches μ and σ
        log_prob = dist.log_prob(action).sum(-1)
        self.critic.requires_grad_(False)  # the actor's step must not leave gradients on the critic
        q_pi = self.critic(obs, action.clamp(-1.0, 1.0)).mean(0)
        self.critic.requires_grad_(True)
        alpha = self.log_alpha.exp().detach()
        actor_loss = (alpha * log_prob - q_pi).mean()
        stats = {}
        if self.config.bc_weight:
            bc_loss, _ = self.weighted_likelihood(dist, batch, q)
            actor_loss = actor_loss / q_pi.abs().mean().detach().clamp_min(1e-6) + self.config.bc_weight * bc_loss
            stats["bc_loss"] = bc_loss
        self.step(self.actor_optim, actor_loss)
        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        self.step(self.alpha_optim, alpha_loss)
        return {"actor_loss": actor_loss, "alpha": alpha, "log_prob": log_prob.mean(), **stats}

    def parts(self) -> dict:
        return {**super().parts(), "alpha_optim": self.alpha_optim}

    def state_dict(self) -> dict:
        return {**super().state_dict(), "log_alpha": self.log_alpha.detach().cpu(),
                "online_updates": self.online_updates}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.online_updates = int(state["online_updates"])
