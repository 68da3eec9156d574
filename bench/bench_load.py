"""Load: 50 concurrent clients against a real `dbap serve` while a run trains.

    .venv/bin/python bench/bench_load.py [--seconds 60] [--clients 50] [--sse 10] [--think-ms 250] [--preset quick]

One server process (loopback, temp SQLite file, an operator token) trains one run with auto resets.
First the run practices alone for --seconds (the baseline); then --clients clients hit it for
--seconds: --sse of them hold the live event stream open (as browser tabs do) and the others loop
over the reads the UI makes (runs list, run, episodes, density, graph, pending resets), each with a
--think-ms pause, a bounded number of requests and a 30 s timeout. Reported: read latency p50/p99/max,
errors (non-2xx answers, transport errors, SSE streams that broke: must be 0), SSE events received,
and training speed (env steps per second of the run's own clock, from its stored episodes) with and
without load, and their ratio. Clients and server share this machine's CPUs: on a 2-core machine
the clients' own work is part of the load.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import sys
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from served import add_run_flags, served, wait_until  # noqa: E402

READS = ("/api/runs?limit=20", "/api/runs/{id}", "/api/runs/{id}/episodes?limit=50", "/api/runs/{id}/density",
         "/api/runs/{id}/graph", "/api/resets?status=pending")


def training_point(http: httpx.Client, run_id: int) -> tuple[int, float]:
    """(env steps, run wall seconds) at the run's latest stored episode."""
    total = http.get(f"/api/runs/{run_id}/episodes", params={"limit": 1}).json()["total"]
    last = http.get(f"/api/runs/{run_id}/episodes", params={"offset": total - 1, "limit": 1}).json()["items"][0]
    return last["env_steps"], last["wall_s"]


def steps_per_s(a: tuple[int, float], b: tuple[int, float]) -> float:
    return (b[0] - a[0]) / (b[1] - a[1]) if b[1] > a[1] else float("nan")


async def reader(http: httpx.AsyncClient, run_id: int, n: int, stop_at: float, think_s: float, max_requests: int,
                 latencies: list[float], errors: list[str]) -> None:
    for i in range(max_requests):
        if time.monotonic() >= stop_at:
            return
        path = READS[(n + i) % len(READS)].format(id=run_id)
        t0 = time.perf_counter()
        try:
            response = await http.get(path)
            latencies.append((time.perf_counter() - t0) * 1000)
            if response.status_code != 200:
                errors.append(f"{path}: {response.status_code}")
        except httpx.HTTPError as e:
            errors.append(f"{path}: {type(e).__name__}")
        await asyncio.sleep(think_s)


async def listener(http: httpx.AsyncClient, stop_at: float, counts: list[int], errors: list[str]) -> None:
    received = 0
    try:
        async with http.stream("GET", "/api/events", timeout=httpx.Timeout(30, read=None)) as stream:
            if stream.status_code != 200:
                errors.append(f"/api/events: {stream.status_code}")
                return
            lines = stream.aiter_lines()
            while (left := stop_at - time.monotonic()) > 0:
                try:
                    line = await asyncio.wait_for(anext(lines), timeout=left)
                except TimeoutError:
                    break
                received += line.startswith("event: ")
    except (httpx.HTTPError, StopAsyncIteration) as e:
        errors.append(f"/api/events broke: {type(e).__name__}")
    counts.append(received)


async def load(url: str, headers: dict[str, str], run_id: int, args: argparse.Namespace) -> dict:
    latencies: list[float] = []
    errors: list[str] = []
    sse_counts: list[int] = []
    stop_at = time.monotonic() + args.seconds
    limits = httpx.Limits(max_connections=args.clients + 5, max_keepalive_connections=args.clients + 5)
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=30, limits=limits) as http:
        max_requests = int(args.seconds / (args.think_ms / 1000)) + 1
        tasks = [listener(http, stop_at, sse_counts, errors) for _ in range(args.sse)]
        tasks += [reader(http, run_id, n, stop_at, args.think_ms / 1000, max_requests, latencies, errors)
                  for n in range(args.clients - args.sse)]
        await asyncio.gather(*tasks)
    q = statistics.quantiles(latencies, n=100, method="inclusive")
    return {"requests": len(latencies), "requests_per_s": round(len(latencies) / args.seconds, 1),
            "p50_ms": round(statistics.median(latencies), 1), "p99_ms": round(q[98], 1),
            "max_ms": round(max(latencies), 1), "errors": len(errors), "error_examples": errors[:5],
            "sse_streams": len(sse_counts), "sse_events_min": min(sse_counts, default=0),
            "sse_events_total": sum(sse_counts)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the baseline and of the load phase")
    parser.add_argument("--clients", type=int, default=50, help="concurrent clients in all")
    parser.add_argument("--sse", type=int, default=10, help="of them, live event-stream listeners")
    parser.add_argument("--think-ms", type=float, default=250.0, help="each reader's pause between requests")
    add_run_flags(parser)
    args = parser.parse_args()
    if not 0 <= args.sse <= args.clients:
        parser.error("--sse must be between 0 and --clients")

    with served(args.cache_dir) as server, httpx.Client(base_url=server.url, headers=server.headers,
                                                        timeout=30) as http:
        config = {"elements": [e for e in args.elements.split(",") if e], "preset": args.preset,
                  "episodes": 100_000, "reset_every": 10, "auto_reset": True}
        run_id = http.post("/api/runs", json=config).raise_for_status().json()["id"]
        wait_until(lambda: http.get(f"/api/runs/{run_id}").json()["episodes"] >= 2,
                   "the run to practice (demos + pretraining)", 3600, every_s=1.0)
        a = training_point(http, run_id)
        time.sleep(args.seconds)
        b = training_point(http, run_id)
        result = asyncio.run(load(server.url, server.headers, run_id, args))
        c = training_point(http, run_id)
        http.post(f"/api/runs/{run_id}/stop")

    idle, loaded = steps_per_s(a, b), steps_per_s(b, c)
    result.update(preset=args.preset, elements=config["elements"], cpus=os.cpu_count(), seconds=args.seconds,
                  clients=args.clients, sse_listeners=args.sse, think_ms=args.think_ms,
                  env_steps_per_s_alone=round(idle, 1), env_steps_per_s_under_load=round(loaded, 1),
                  training_speed_ratio=round(loaded / idle, 2), load_average=os.getloadavg())
    print(json.dumps(result))


if __name__ == "__main__":
    main()
