"""Env step cost vs raw MuJoCo, and scripted demo generation time (issue 2's measurements).

    .venv/bin/python bench/bench_env.py [--steps 600] [--rounds 5] [--toggles 500] [--skip-demos]

Env vs raw: the same action sequence is replayed from the same simulator state through
KitchenPracticeEnv.step and through bare `mujoco.mj_step(model, data, nstep=40)` with the position
targets our env computed, so both integrate the identical trajectory; the best of `--rounds` is kept
per side (the machine is shared). The stock FrankaKitchen-v1 env is timed on its own model for
reference. Demo generation runs generate_demos for 2 and 3 elements and prints the success table.
"""
from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

from sim.demos import format_success_table, generate_demos, success_table
from sim.env import make_env


def time_env_vs_raw(steps: int, rounds: int) -> dict:
    env = make_env("slider,cabinet", seed=0)
    rng = np.random.default_rng(0)
    actions = np.clip(0.3 * rng.standard_normal((steps, 9)), -1, 1)
    m, d = env.model, env.data
    start = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy())
    best_env, best_raw = np.inf, np.inf
    for _ in range(rounds):
        env.reset(seed=0)
        d.qpos[:], d.qvel[:], d.ctrl[:] = start
        mujoco.mj_forward(m, d)
        ctrls = np.empty((steps, 9))
        t = time.perf_counter()
        for i in range(steps):
            env.step(actions[i])
            ctrls[i] = d.ctrl
        best_env = min(best_env, time.perf_counter() - t)
        d.qpos[:], d.qvel[:], d.ctrl[:] = start
        mujoco.mj_forward(m, d)
        t = time.perf_counter()
        for i in range(steps):
            d.ctrl[:] = ctrls[i]
            mujoco.mj_step(m, d, nstep=40)
        best_raw = min(best_raw, time.perf_counter() - t)
    env_sps, raw_sps = steps / best_env, steps / best_raw
    return {"env_steps_per_s": round(env_sps, 1), "raw_steps_per_s": round(raw_sps, 1),
            "overhead": round(1 - env_sps / raw_sps, 4), "stock_kitchen": time_stock(steps, rounds)}


def time_stock(steps: int, rounds: int) -> dict:
    """FrankaKitchen-v1 (gymnasium-robotics) env.step vs raw mj_step × frame_skip on its own model."""
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make("FrankaKitchen-v1").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = np.clip(0.3 * rng.standard_normal((steps, 9)), -1, 1)
    m, d = env.model, env.data
    best_env, best_raw = np.inf, np.inf
    for _ in range(rounds):
        env.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        best_env = min(best_env, time.perf_counter() - t)
        env.reset(seed=0)
        t = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(m, d, nstep=40)
        best_raw = min(best_raw, time.perf_counter() - t)
    return {"env_steps_per_s": round(steps / best_env, 1), "raw_steps_per_s": round(steps / best_raw, 1),
            "overhead": round(1 - best_raw / best_env, 4)}


def time_demos(elements: str, toggles: int) -> dict:
    t = time.perf_counter()
    demos = generate_demos(elements, toggles, seed=0)
    wall = time.perf_counter() - t
    print(f"\n{elements}: {toggles} toggles in {wall:.0f} s ({len(demos)} steps)")
    print(format_success_table(success_table(demos)))
    lengths = demos.seg_end - demos.seg_start
    return {"elements": elements, "toggles": toggles, "wall_s": round(wall, 1), "steps": len(demos),
            "success_rate": round(float(demos.seg_success.mean()), 4),
            "toggle_steps_median": float(np.median(lengths)), "toggle_steps_max": int(lengths.max())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--toggles", type=int, default=500)
    p.add_argument("--skip-demos", action="store_true")
    args = p.parse_args()
    result = {"env": time_env_vs_raw(args.steps, args.rounds)}
    print(json.dumps(result["env"]))
    if not args.skip_demos:
        result["demos"] = [time_demos(e, args.toggles) for e in ("slider,cabinet", "slider,cabinet,knob")]
    print(json.dumps(result))


if __name__ == "__main__":
    main()
