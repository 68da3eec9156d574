"""The two function approximators of the low level (paper, appendix table): a Gaussian policy and an
ensemble of Q networks, both plain ReLU MLPs on concat(state, goal encoding).

The goal is part of the input vector: the caller builds obs = concat(state, encode_goal(g)), where the
encoding is a one-hot goal id (the paper's simulation) or the goal's observation vector (its hardware).
The networks only see `obs_dim`, so they do not know which encoding is in use. Each normalizes its
input (ObsNormalizer) and may append hand-to-handle features (HandleProximity) before its first layer.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int) -> nn.Sequential:
    """Linear-ReLU stack with a linear head."""
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(in_dim, h), nn.ReLU()]
        in_dim = h
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


class ObsNormalizer(nn.Module):
    """x ↦ (x − mean) / std with fixed statistics held as buffers, so a checkpoint's state_dict keeps
    them and acting after a reload sees the same inputs as training did.

    Why: the kitchen state mixes joint angles, joint velocities, metres and radians (sim/layout.py) of
    very different spreads; an MLP on the raw vector fits the large-spread features first and the small
    ones (handle positions, θ) hardly at all. Offline RL code normalizes by the dataset's statistics
    for the same reason (d3rlpy's StandardObservationScaler, CORL's normalize_states). Identity until
    `set` is called."""

    MIN_STD = 1e-2  # features (nearly) constant in the data are centred, not blown up

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def set(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.std.copy_(torch.as_tensor(std, dtype=torch.float32).clamp_min(self.MIN_STD))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


@dataclass(frozen=True)
class Proximity:
    """Where the hand and the handles sit in the observation, and the length scale of their features.

    `indices`: the observation indices of the hand's position (3), then of each handle's (3 per
    element); `scale`: metres (HandleProximity)."""

    indices: tuple[int, ...]
    scale: float

    def __post_init__(self) -> None:
        if len(self.indices) < 6 or len(self.indices) % 3 or self.scale <= 0:
            raise ValueError(f"Proximity needs the hand and >= 1 handle (3 indices each) and a scale > 0, "
                             f"got {len(self.indices)} indices and scale {self.scale}")

    @property
    def dim(self) -> int:
        return len(self.indices) - 3


class HandleProximity(nn.Module):
    """tanh((x_handle − x_hand) / scale) per element and axis: the hand-to-handle vector with a fine
    resolution within a few centimetres of each handle and saturating beyond.

    Why: the hand and a closed element's handle are both in the observation, so the vector between them
    is a linear function a first layer could form, but normalized by the spread of the whole play
    (tens of centimetres) the difference between a hand at the pre-grasp posture 7 cm in front of the
    cabinet bar and one at the bar is a small input change; the trained policy closed its fingers at the
    pre-grasp posture (docs/design.md, "Hand-to-handle features"). The features carry no state and no
    statistics: they are bounded by construction."""

    def __init__(self, proximity: Proximity) -> None:
        super().__init__()
        self.scale = proximity.scale
        # The hand's indices once per handle, so the two gathers line up axis by axis.
        self.register_buffer("hand", torch.tensor(proximity.indices[:3] * (proximity.dim // 3)), persistent=False)
        self.register_buffer("handles", torch.tensor(proximity.indices[3:]), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh((obs[..., self.handles] - obs[..., self.hand]) / self.scale)


class EncodedInput(nn.Module):
    """The input every network shares: the normalized observation, then the proximity features."""

    def __init__(self, obs_dim: int, proximity: Proximity | None) -> None:
        super().__init__()
        self.obs_dim = obs_dim
        self.normalizer = ObsNormalizer(obs_dim)
        self.proximity = HandleProximity(proximity) if proximity is not None else None
        self.input_dim = obs_dim + (proximity.dim if proximity is not None else 0)

    def inputs(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.normalizer(obs)
        return x if self.proximity is None else torch.cat([x, self.proximity(obs)], dim=-1)


class GaussianActor(EncodedInput):
    """π(a | s, g) = N(tanh(μ(s, g)), σ²), σ a learned state-independent vector with a lower bound.

    Bounds: actions live in [-1, 1] (9-D kitchen joint velocities). The mean is tanh-squashed so it is
    always a valid action, and samples are clipped to [-1, 1] in `sample`. The density itself is an
    unsquashed Gaussian, so the log-likelihood of a demonstrated action at the bound (|a| = 1) stays
    finite — a tanh-transformed distribution would need atanh(±1) = ∞ there. A state-independent σ is
    what rlkit's AWAC ("values" std architecture), CORL and d3rlpy use; the appendix's "standard
    deviation lower bound 1e-5" is the lower clamp.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], std_min: float, std_max: float,
                 proximity: Proximity | None = None) -> None:
        super().__init__(obs_dim, proximity)
        self.mean_net = mlp(self.input_dim, hidden, act_dim)
        self.log_std = nn.Parameter(torch.zeros(act_dim))
        self.log_std_min, self.log_std_max = math.log(std_min), math.log(std_max)

    def forward(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.mode(obs)
        std = self.log_std.clamp(self.log_std_min, self.log_std_max).exp()
        return torch.distributions.Normal(mean, std.expand_as(mean), validate_args=False)  # built here, valid

    def log_prob(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """log π(a | s, g), summed over action dimensions: shape (B,)."""
        return self(obs).log_prob(action).sum(-1)

    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return draw(self(obs), generator)

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.mean_net(self.inputs(obs)))


def draw(dist: torch.distributions.Normal, generator: torch.Generator | None) -> torch.Tensor:
    """A sample of the policy clipped to the action bounds, from the agent's own generator: runs that
    share a process (the server's) then do not share, and perturb, one random stream."""
    return torch.normal(dist.loc, dist.scale, generator=generator).clamp(-1.0, 1.0)


class EnsembleLinear(nn.Module):
    """E independent linear layers evaluated in one batched matmul: (E, B, in) -> (E, B, out).

    Initialised like nn.Linear (uniform ±1/sqrt(in)) so an ensemble member starts where a separate
    nn.Linear would."""

    def __init__(self, in_dim: int, out_dim: int, ensemble: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_dim)
        self.weight = nn.Parameter(torch.empty(ensemble, in_dim, out_dim).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(ensemble, 1, out_dim).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleLayerNorm(nn.Module):
    """LayerNorm over the features of each ensemble member, with a gain and bias of its own: (E, B, h)."""

    def __init__(self, dim: int, ensemble: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(ensemble, 1, dim))
        self.bias = nn.Parameter(torch.zeros(ensemble, 1, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.addcmul(self.bias, nn.functional.layer_norm(x, x.shape[-1:]), self.weight)


class EnsembleQ(EncodedInput):
    """E Q networks Q_e(s, g, a) as one module, so both critics (twin Q, min for targets and
    advantages) cost one batched matmul per layer instead of E separate forward passes.

    Activations stay (E, B, h) and contiguous from the first layer on (the shared input is broadcast
    against the stacked first-layer weights), so no layer pays for a transpose copy.

    `layer_norm`: LayerNorm after every hidden layer, before its ReLU (RLPD, HIL-SERL's critics): it
    bounds the features, so Q cannot grow without limit on actions the data never showed, which is
    what keeps off-policy fine-tuning from the demonstrations stable there."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], ensemble: int = 2,
                 layer_norm: bool = False, proximity: Proximity | None = None) -> None:
        super().__init__(obs_dim, proximity)
        if not hidden:
            raise ValueError("EnsembleQ needs at least one hidden layer")
        dims = [self.input_dim + act_dim, *hidden, 1]
        self.layers = nn.ModuleList(EnsembleLinear(i, o, ensemble) for i, o in zip(dims[:-1], dims[1:]))
        self.norms = nn.ModuleList(EnsembleLayerNorm(h, ensemble) for h in hidden) if layer_norm else None

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q values of every member: shape (E, B)."""
        first, *rest = self.layers
        z = torch.matmul(torch.cat([self.inputs(obs), action], dim=-1), first.weight) + first.bias
        for i, layer in enumerate(rest):
            if self.norms is not None:
                z = self.norms[i](z)
            # In place is safe: the add/baddbmm/addcmul that made z need their inputs for backward, not z.
            z = layer(torch.relu_(z))
        return z.squeeze(-1)


class ValueNet(EncodedInput):
    """V(s, g): a ReLU MLP on the encoded observation (IQL's state-value network)."""

    def __init__(self, obs_dim: int, hidden: Sequence[int], proximity: Proximity | None = None) -> None:
        super().__init__(obs_dim, proximity)
        self.net = mlp(self.input_dim, hidden, 1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Shape (B,)."""
        return self.net(self.inputs(obs)).squeeze(-1)
