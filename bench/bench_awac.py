"""AWAC updates per second, ours (core.agents.AWAC) vs d3rlpy's AWAC, same network sizes, one process.

Both sides run interleaved round by round on the same random batch, so a neighbour loading the CPU
slows both alike; the table reports median rates and the median of the per-round ratios. Sizes are the paper's
appendix: policy (256, 256), two Q networks (512, 512); obs = kitchen state (59) + one-hot goal (4).

d3rlpy pins gymnasium==1.0.0, which would downgrade the main venv (gymnasium-robotics needs >= 1.2), so
it lives in its own venv that sees the main venv's torch through a .pth file:

    python3.11 -m venv var/venv-bench
    .venv/bin/python -c "import site; print(site.getsitepackages()[0])" \
        > var/venv-bench/lib/python3.11/site-packages/main_venv.pth
    var/venv-bench/bin/pip install d3rlpy==2.8.1        # torch is already satisfied: not reinstalled
    PYTHONPATH=. var/venv-bench/bin/python bench/bench_awac.py
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from core.agents import AWAC, AWACConfig


def random_batch(batch_size: int, obs_dim: int, act_dim: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.normal(size=(batch_size, obs_dim)).astype(np.float32),
        "action": rng.uniform(-1, 1, (batch_size, act_dim)).astype(np.float32),
        "reward": -rng.random(batch_size).astype(np.float32),
        "next_obs": rng.normal(size=(batch_size, obs_dim)).astype(np.float32),
        "done": (rng.random(batch_size) < 0.01).astype(np.float32),
    }


def ours(batch: dict[str, np.ndarray], obs_dim: int, act_dim: int) -> Callable[[], object]:
    agent = AWAC(obs_dim, act_dim, AWACConfig())
    tensors = {k: torch.from_numpy(v) for k, v in batch.items()}
    return lambda: agent.update(tensors)


def d3rlpy_awac(batch: dict[str, np.ndarray], obs_dim: int, act_dim: int) -> Callable[[], object]:
    import d3rlpy
    from d3rlpy.dataset import TransitionMiniBatch
    from d3rlpy.models.encoders import VectorEncoderFactory

    n = len(batch["obs"])
    algo = d3rlpy.algos.AWACConfig(
        batch_size=n, actor_learning_rate=3e-4, critic_learning_rate=3e-4, gamma=0.99, tau=5e-3, lam=30.0,
        n_critics=2, actor_encoder_factory=VectorEncoderFactory([256, 256]),
        critic_encoder_factory=VectorEncoderFactory([512, 512]),
    ).create(device="cpu:0")
    algo.create_impl((obs_dim,), act_dim)
    mini = TransitionMiniBatch(
        observations=batch["obs"], actions=batch["action"], rewards=batch["reward"][:, None],
        next_observations=batch["next_obs"], next_actions=batch["action"], terminals=batch["done"][:, None],
        intervals=np.ones((n, 1), np.float32), transitions=[],
    )
    return lambda: algo.update(mini)


def rate(update: Callable[[], object], n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        update()
    return n / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch-sizes", type=int, nargs="+", default=[1024, 256])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--rounds", type=int, default=20, help="interleaved timing rounds per side")
    p.add_argument("--seconds", type=float, default=0.5, help="target length of one round per side")
    p.add_argument("--obs-dim", type=int, default=63)
    p.add_argument("--act-dim", type=int, default=9)
    p.add_argument("--json", action="store_true", help="print the rows as one JSON line")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    rows = []
    for b in a.batch_sizes:
        batch = random_batch(b, a.obs_dim, a.act_dim, seed=b)
        sides = {"ours": ours(batch, a.obs_dim, a.act_dim), "d3rlpy": d3rlpy_awac(batch, a.obs_dim, a.act_dim)}
        n = {k: max(1, round(a.seconds * rate(f, 3))) for k, f in sides.items()}  # warm-up sizes the round
        rates: dict[str, list[float]] = {k: [] for k in sides}
        for _ in range(a.rounds):
            for k, f in sides.items():
                rates[k].append(rate(f, n[k]))
        ratios = [o / d for o, d in zip(rates["ours"], rates["d3rlpy"])]  # neighbours hit a pair alike
        rows.append({"batch": b, "ours_ups": round(statistics.median(rates["ours"]), 1),
                     "d3rlpy_ups": round(statistics.median(rates["d3rlpy"]), 1),
                     "speedup": round(statistics.median(ratios), 2)})
    if a.json:
        print(json.dumps(rows))
        return
    print(f"AWAC updates/s, {a.threads} threads, obs {a.obs_dim}, act {a.act_dim}, policy (256,256), Q 2x(512,512), "
          f"medians of {a.rounds} interleaved rounds (ratio: median of per-round ratios), torch {torch.__version__}")
    print("| batch | ours | d3rlpy | ours / d3rlpy |\n|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['batch']} | {r['ours_ups']} | {r['d3rlpy_ups']} | {r['speedup']}x |")


if __name__ == "__main__":
    main()
