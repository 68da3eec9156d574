"""Env step cost vs raw MuJoCo, and scripted demo generation time.

    .venv/bin/python bench/bench_env.py [--steps 600] [--rounds 5] [--toggles 500] [--skip-demos]

Env vs raw: every step is taken twice from the same simulator state, once by
KitchenPracticeEnv.step and once by bare `mujoco.mj_step(model, data, nstep=40)` with the position
target our env computed (same physics, asserted), interleaved so both see the same load of the
shared machine. overhead = 1 − t_raw / t_env. The stock FrankaKitchen-v1 env is timed the same way
for reference (its own step vs its do_simulation's mj_step). Demo generation runs generate_demos for 2 and 3 elements and prints the success table.
"""
from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

from sim.demos import format_success_table, generate_demos, success_table
from sim.env import make_env


def interleaved(step, reset, m: mujoco.MjModel, d: mujoco.MjData, steps: int, rounds: int) -> dict:
    """Per step: `step(a)` from state s, then back to s and a bare mj_step × 40 with the position
    target `step` wrote to d.ctrl; both land on the same next state (asserted) and are timed under
    the same momentary load of the shared machine."""
    rng = np.random.default_rng(0)
    t_env = t_raw = 0.0
    for _ in range(rounds):
        reset()
        for a in np.clip(0.3 * rng.standard_normal((steps, 9)), -1, 1):
            saved = (d.time, d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.qacc_warmstart.copy())
            t = time.perf_counter()
            step(a)
            t_env += time.perf_counter() - t
            after, ctrl = d.qpos.copy(), d.ctrl.copy()
            d.time, d.qpos[:], d.qvel[:], d.act[:], d.qacc_warmstart[:] = saved
            t = time.perf_counter()
            d.ctrl[:] = ctrl
            mujoco.mj_step(m, d, nstep=40)
            t_raw += time.perf_counter() - t
            assert np.allclose(d.qpos, after)  # the same physics was integrated
    n = steps * rounds
    return {"env_steps_per_s": round(n / t_env, 1), "raw_steps_per_s": round(n / t_raw, 1),
            "overhead": round(1 - t_raw / t_env, 4)}


def time_env_vs_raw(steps: int, rounds: int) -> dict:
    env = make_env("slider,cabinet", seed=0)
    ours = interleaved(env.step, lambda: env.reset(seed=0), env.model, env.data, steps, rounds)
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    stock = gym.make("FrankaKitchen-v1").unwrapped  # no TimeLimit / checker wrappers
    ours["stock_kitchen"] = interleaved(stock.step, lambda: stock.reset(seed=0), stock.model, stock.data, steps, rounds)
    return ours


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
