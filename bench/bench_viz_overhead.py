"""How much the live viser view slows practice: kitchen env steps/s with no viewer, and with a
PracticeViewer watching the env at 15 Hz and 30 Hz while a websocket client drains everything it
sends (the server-side cost of a connected browser, without a browser's rendering competing for
the CPU). Conditions are interleaved and repeated; the median steps/s of each is reported.
With --tabs 1,2,4,8, the cost per extra tab instead: that many clients connected at 15 Hz, the
frames the viewer drew per second over all of them and the CPU of its threads.

    .venv/bin/python bench/bench_viz_overhead.py [--seconds 6] [--repeats 3]
    .venv/bin/python bench/bench_viz_overhead.py --tabs 1,2,4,8 [--seconds 6] [--repeats 3]
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time
from types import SimpleNamespace

import numpy as np
from app.viz import PracticeViewer
from app.viz.viewer import DRAWS_PER_S
from app.viz.headless import drain, open_client
from core.graph import TaskGraph
from sim.env import make_env


def tab(url: str, ready: mp.Event, stop: mp.Event) -> None:
    """A minimal viser client in its own process: connect (as a tab does, so the viewer draws for
    it) and read every message."""
    with open_client(url) as ws:
        ready.set()
        drain(ws, stop)


def step_for(env, seconds: float, rng: np.random.Generator) -> tuple[float, float]:
    """Step the env with random actions (the arm keeps moving, so every frame has geoms to send).
    Returns env steps/s and the CPU the process's other threads (viewer + viser server) used, in
    ms per second of stepping."""
    steps, start = 0, time.perf_counter()
    cpu0, own0 = time.process_time(), time.thread_time()
    while time.perf_counter() - start < seconds:
        env.step(rng.uniform(-1.0, 1.0, 9))
        steps += 1
    wall = time.perf_counter() - start
    others = (time.process_time() - cpu0) - (time.thread_time() - own0)
    return steps / wall, 1000.0 * others / wall


def per_tab(loop, env, counts: list[int], seconds: float, repeats: int, rng: np.random.Generator,
            draws_per_s: float) -> None:
    """The viewer's draws and CPU with `counts` tabs connected (at 15 Hz each), interleaved."""
    fps: dict[int, list[float]] = {n: [] for n in counts}
    cpu: dict[int, list[float]] = {n: [] for n in counts}
    for _ in range(repeats):
        for n in counts:
            viewer = PracticeViewer(port=0, rate_hz=15.0, draws_per_s=draws_per_s, max_tabs=max(counts))
            viewer.start()
            viewer.watch("bench", loop)
            ready, stop = [mp.Event() for _ in range(n)], mp.Event()
            tabs = [mp.Process(target=tab, args=(f"ws://127.0.0.1:{viewer.port}", r, stop)) for r in ready]
            for t in tabs:
                t.start()
            for r in ready:
                r.wait(30)
            built_by = time.monotonic() + 120  # every tab's scene built and sent (a kitchen per tab)
            while time.monotonic() < built_by and not (
                    len(viewer.views) == n and all(v.kitchen is not None for v in viewer.views)):
                time.sleep(0.1)
            time.sleep(1.0)
            drawn, frame_cpu = viewer.draws, viewer.frame_cpu_s
            _, others = step_for(env, seconds, rng)
            fps[n].append((viewer.draws - drawn) / seconds)
            cpu[n].append(others)
            stop.set()
            for t in tabs:
                t.join(10)
            viewer.stop()
    print(f"{'tabs':>4} {'tab frames/s (all tabs)':>24} {'view CPU ms/s':>14} {'per tab ms/s':>13}")
    for n in counts:
        ms = statistics.median(cpu[n])
        print(f"{n:>4} {statistics.median(fps[n]):>24.1f} {ms:>14.1f} {ms / n:>13.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="stepping time per condition and repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--tabs", default=None, help="comma-separated tab counts: measure the cost per tab")
    parser.add_argument("--draws-per-s", type=float, default=DRAWS_PER_S,
                        help="--tabs: the viewer's frames a second over all tabs (1e9: unbounded)")
    args = parser.parse_args()

    env = make_env("slider,cabinet")
    loop = SimpleNamespace(env=env, graph=TaskGraph.from_goal_sequence([0, 1, 3, 2, 0], 4),
                           task_space=env.task_space, current_state=0, commanded_goal=1)
    rng = np.random.default_rng(0)
    if args.tabs:
        per_tab(loop, env, [int(n) for n in args.tabs.split(",")], args.seconds, args.repeats, rng, args.draws_per_s)
        return
    results: dict[str, list[float]] = {"no viewer": [], "15 Hz": [], "30 Hz": []}
    others_ms: dict[str, list[float]] = {name: [] for name in results}
    frames_per_s: dict[str, list[float]] = {"15 Hz": [], "30 Hz": []}
    for _ in range(args.repeats):
        rate_steps, cpu = step_for(env, args.seconds, rng)
        results["no viewer"].append(rate_steps)
        others_ms["no viewer"].append(cpu)
        for rate in (15.0, 30.0):
            viewer = PracticeViewer(port=0, rate_hz=rate)
            viewer.start()
            viewer.watch("bench", loop)
            ready, stop = mp.Event(), mp.Event()
            client = mp.Process(target=tab, args=(f"ws://127.0.0.1:{viewer.port}", ready, stop))
            client.start()
            ready.wait(30)
            time.sleep(1.0)  # initial scene sent and drawn
            frames = viewer.frames
            rate_steps, cpu = step_for(env, args.seconds, rng)
            results[f"{rate:.0f} Hz"].append(rate_steps)
            others_ms[f"{rate:.0f} Hz"].append(cpu)
            frames_per_s[f"{rate:.0f} Hz"].append((viewer.frames - frames) / args.seconds)
            stop.set()
            client.join(10)
            viewer.stop()
    base = statistics.median(results["no viewer"])
    print(f"{'condition':<10} {'steps/s (median)':>17} {'runs':>30} {'overhead':>9} {'frames/s':>9} "
          f"{'view CPU ms/s':>14}")
    for name, runs in results.items():
        med = statistics.median(runs)
        fps = f"{statistics.median(frames_per_s[name]):.1f}" if name in frames_per_s else "-"
        print(f"{name:<10} {med:>17.1f} {', '.join(f'{r:.0f}' for r in runs):>30} "
              f"{100 * (base - med) / base:>8.1f}% {fps:>9} {statistics.median(others_ms[name]):>14.1f}")


if __name__ == "__main__":
    main()
