"""The robot link's round trip and the control rate it keeps → results/robot.json.

    .venv/bin/python bench/bench_robot_link.py [--acts 2000] [--delayed-acts 1000] [--paced-steps 250]

Each robot is a real `dbap robot serve` process on loopback (its own interpreter, as on the robot's
computer), driven by this process's RobotClient:

- round trip of Act, the kitchen not paced (it steps as fast as asked): p50 / p99 over `--acts`
  random actions, beside the in-process env step it contains;
- the same with the server's injected delay (--latency-ms 20 --jitter-ms 5 on every answer);
- the control rate achieved with the kitchen paced at 12.5 Hz in real time (--realtime) and a policy
  in the loop (a 2 × 256 MLP, the quick preset's actor's size, on one torch thread): observation →
  action → Act, on loopback and with the injected delay, against the 12.5 Hz target. Its round trips
  are longer than the unpaced ones: they include the paced robot's wait for its next control slot,
  and a process idle for most of 80 ms wakes slower (about 4 ms more on loopback on this machine).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from app.reproduce.provenance import code_commit, made_at
from app.robot.client import RobotClient
from sim.env import make_env

sys.path.insert(0, str(Path(__file__).resolve().parent))
from served import ROBOT_TOKEN, served_robot  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "robot.json"
DELAY = ["--latency-ms", "20", "--jitter-ms", "5"]
GOAL_DIM = 4  # one-hot goals of 2 elements


@contextmanager
def robot_server(*flags: str) -> Iterator[RobotClient]:
    """`dbap robot serve --sim kitchen FLAGS` and a client connected to it."""
    with served_robot("--sim", "kitchen", *flags) as address:
        client = RobotClient(address, ROBOT_TOKEN, client_name="bench", timeout_s=10)
        client.connect()
        yield client
        client.close()


def percentiles_ms(seconds: list[float]) -> dict[str, float]:
    ms = 1e3 * np.array(seconds)
    return {"p50_ms": round(float(np.percentile(ms, 50)), 3), "p99_ms": round(float(np.percentile(ms, 99)), 3)}


def round_trips(client: RobotClient, acts: int) -> dict:
    actions = np.random.default_rng(0).uniform(-1, 1, (acts, 9))
    times = []
    for action in actions:
        start = time.perf_counter()
        client.act(action)
        times.append(time.perf_counter() - start)
    return {"acts": acts, **percentiles_ms(times)}


def in_process_step(acts: int) -> dict:
    env = make_env("slider,cabinet", seed=0)
    times = []
    for action in np.random.default_rng(0).uniform(-1, 1, (acts, 9)):
        start = time.perf_counter()
        env.step(action)
        times.append(time.perf_counter() - start)
    return {"acts": acts, **percentiles_ms(times)}


def paced_loop(client: RobotClient, steps: int) -> dict:
    """observation → policy → Act for `steps` steps; the rate achieved and where the time went."""
    torch.set_num_threads(1)
    torch.manual_seed(0)
    policy = torch.nn.Sequential(torch.nn.Linear(32 + GOAL_DIM, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                                 torch.nn.ReLU(), torch.nn.Linear(256, 9), torch.nn.Tanh())
    goal = np.eye(GOAL_DIM)[3]
    state, inference, done = client.observe(), [], []
    late_before = client.link["late_steps"]
    for _ in range(steps):
        t = time.perf_counter()
        with torch.no_grad():
            action = policy(torch.as_tensor(np.concatenate([state, goal]), dtype=torch.float32)).numpy()
        inference.append(time.perf_counter() - t)
        state = client.act(action)
        done.append(time.perf_counter())
    link = client.link
    return {"steps": steps, "target_hz": client.info.spec.control_rate_hz,
            "achieved_hz": round((steps - 1) / (done[-1] - done[0]), 3),
            "inference_p50_ms": percentiles_ms(inference)["p50_ms"], "rtt_p50_ms": link["rtt_p50_ms"],
            "rtt_p99_ms": link["rtt_p99_ms"], "late_steps": link["late_steps"] - late_before}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--acts", type=int, default=2000)
    parser.add_argument("--delayed-acts", type=int, default=1000)
    parser.add_argument("--paced-steps", type=int, default=250)
    args = parser.parse_args()
    rows = {"env_step_in_process": in_process_step(args.acts)}
    with robot_server() as client:
        rows["act_loopback"] = round_trips(client, args.acts)
    with robot_server(*DELAY) as client:
        rows["act_delay_20ms_jitter_5ms"] = round_trips(client, args.delayed_acts)
    with robot_server("--realtime") as client:
        rows["paced_12_5hz_loopback"] = paced_loop(client, args.paced_steps)
    with robot_server("--realtime", *DELAY) as client:
        rows["paced_12_5hz_delay_20ms_jitter_5ms"] = paced_loop(client, args.paced_steps)
    document = {"commit": code_commit(), "made_at": made_at(),
                "command": " ".join(["python bench/bench_robot_link.py", *sys.argv[1:]]),
                "machine": f"{os.cpu_count()} cores, server and client processes on loopback", "rows": rows}
    OUT.write_text(json.dumps(document, indent=2) + "\n")
    print(f"{'row':40} {'p50 ms':>8} {'p99 ms':>8} {'achieved Hz':>12}")
    for name, row in rows.items():
        p50, p99 = row.get("p50_ms", row.get("rtt_p50_ms")), row.get("p99_ms", row.get("rtt_p99_ms"))
        hz = f"{row['achieved_hz']:.2f}/{row['target_hz']:g}" if "achieved_hz" in row else ""
        print(f"{name:40} {p50:8.2f} {p99:8.2f} {hz:>12}")
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
