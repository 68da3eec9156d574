"""Pieces AWAC and BC share: the device, the optimizer, numpy-side acting, checkpoint checks."""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch

from core.agents.networks import GaussianActor, Proximity


def resolve_device(name: str | torch.device = "cpu") -> torch.device:
    """"auto" → CUDA when torch sees a GPU, else the CPU; "cpu" / "cuda" as named (RunConfig.device).
    A CUDA device asked for where there is none is a ValueError, not a crash at the first tensor."""
    if str(name) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {str(name)!r}: torch sees no CUDA device on this machine; use 'auto' or 'cpu'")
    return device


def adam(params: Iterable[torch.nn.Parameter], lr: float, weight_decay: float = 0.0) -> torch.optim.Adam:
    """Adam with the fused kernel (one pass over all parameters per step, CPU-capable since torch 2.4).
    weight_decay is coupled L2 as in torch.optim.Adam, which is what rlkit's AWAC used."""
    return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, fused=True)


@torch.inference_mode()
def act_with(actor: GaussianActor, obs: np.ndarray, deterministic: bool,
             generator: torch.Generator | None = None) -> np.ndarray:
    """Shared by AWAC and BC: numpy in, numpy out, batched or single, whichever device the actor is on."""
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=actor.log_std.device)
    single = x.ndim == 1
    x = x.unsqueeze(0) if single else x
    if x.ndim != 2 or x.shape[1] != actor.obs_dim:
        raise ValueError(f"obs must have shape (obs_dim,) or (N, obs_dim) with obs_dim={actor.obs_dim}; "
                         f"got {tuple(np.shape(obs))}")
    a = actor.mode(x) if deterministic else actor.sample(x, generator)
    return (a[0] if single else a).cpu().numpy()


class Seeded:
    """The agent's own torch.Generator for every action it samples (acting and AWAC's targets), seeded
    by `reseed` and kept in checkpoints, so a run's randomness is its own (see build_loop). It lives on
    the agent's device (CPU and CUDA generators are different streams)."""

    generator: torch.Generator
    device: torch.device

    def reseed(self, seed: int) -> None:
        self.generator = torch.Generator(device=self.device).manual_seed(seed)

    def _generator_state(self) -> dict:
        return {"generator": self.generator.get_state(), "generator_device": self.device.type}

    def _load_generator(self, state: dict) -> None:
        """Restore the stream where the checkpoint was made on this kind of device; a checkpoint moved
        between CPU and CUDA keeps the weights and goes on with this agent's own seeded stream (the two
        generators' states do not convert)."""
        if "generator" in state and state.get("generator_device", "cpu") == self.device.type:
            self.generator.set_state(state["generator"].cpu())


def obs_statistics(obs: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-feature mean and std of a (N, obs_dim) array: the fixed input normalization of the
    networks (core.agents.networks.ObsNormalizer), computed once from the demonstration buffer."""
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    if x.ndim != 2 or len(x) < 2:
        raise ValueError(f"normalization needs an (N >= 2, obs_dim) array, got shape {tuple(x.shape)}")
    return x.mean(0), x.std(0)


def proximity_of(scale: float, hand_handles: tuple[int, ...], obs_dim: int) -> Proximity | None:
    """The networks' hand-to-handle features for a config's `proximity_scale` (0: none); a scale without
    the indices, or indices outside the observation, is a ValueError naming what is missing."""
    if scale <= 0:
        return None
    if not hand_handles:
        raise ValueError(f"proximity_scale {scale} needs hand_handles, the observation indices of the hand "
                         "and of each handle (TaskSpace.hand_handles)")
    if max(hand_handles) >= obs_dim or min(hand_handles) < 0:
        raise ValueError(f"hand_handles {hand_handles} fall outside the observation (obs_dim {obs_dim})")
    return Proximity(tuple(int(i) for i in hand_handles), scale)


def require(config: object, checks: dict[str, bool]) -> None:
    """Validate a config at the door: name every field whose check failed."""
    bad = [name for name, ok in checks.items() if not ok]
    if bad:
        raise ValueError(f"invalid {type(config).__name__} field(s) {bad}: {config}")


def check_shape(state: dict, kind: str, obs_dim: int, act_dim: int) -> None:
    """A checkpoint of another agent kind or size gives a clear error instead of a tensor-size mismatch."""
    got = (state.get("kind"), state.get("obs_dim"), state.get("act_dim"))
    if got != (kind, obs_dim, act_dim):
        raise ValueError(f"checkpoint holds kind/obs_dim/act_dim {got}, this agent is {(kind, obs_dim, act_dim)}")
