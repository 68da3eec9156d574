"""Entropy of the practice density ρ over goal states (Algorithm 1 maximizes it; the chain-MDP figure
plots it). Counts in, bits out; 0·log 0 = 0, so unvisited goal states add nothing."""
from __future__ import annotations

import numpy as np


def entropy_bits(counts: np.ndarray | list[float]) -> float | np.ndarray:
    """Shannon entropy (bits) of the categorical distribution proportional to `counts`, along the
    last axis (a 2-D array gives one entropy per row). All-zero counts have entropy 0."""
    c = np.asarray(counts, dtype=np.float64)
    if (c < 0).any() or not np.isfinite(c).all():
        raise ValueError("counts must be finite and non-negative")
    total = c.sum(axis=-1, keepdims=True)
    p = np.divide(c, total, out=np.zeros_like(c), where=total > 0)
    logp = np.log2(p, out=np.zeros_like(p), where=p > 0)
    h = 0.0 - (p * logp).sum(axis=-1)  # 0.0 - x, not -x: no negative zero for a single goal state
    return float(h) if h.ndim == 0 else h


def max_entropy_bits(n: int) -> float:
    """The uniform density's entropy over n goal states: log2 n."""
    if n < 1:
        raise ValueError(f"n must be positive, got {n}")
    return float(np.log2(n))


def check_density(density: np.ndarray | list[float], n_goals: int) -> np.ndarray:
    """The practice density ρ as a selector receives it: one non-negative count per goal state."""
    rho = np.asarray(density, dtype=np.float64)
    if rho.shape != (n_goals,):
        raise ValueError(f"density must hold one count per goal state ({n_goals}), got shape {rho.shape}")
    if (rho < 0).any() or not np.isfinite(rho).all():
        raise ValueError("density counts must be finite and non-negative")
    return rho
