"""API latency while a run trains: p50/p99 of `GET /api/runs/{id}` against a real `dbap serve`
(uvicorn, its own process, a free loopback port), first with nothing training, then while a run
practices, and their ratio.

    .venv/bin/python bench/bench_api_latency.py [--requests 300] [--preset quick] [--elements slider,cabinet]

Requests are sequential from this process (one client), spaced by --gap-ms so they sample the whole
training loop (episodes, updates, database writes) rather than one burst.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from served import add_run_flags, served, wait_until  # noqa: E402


def latencies_ms(http: httpx.Client, url: str, n: int, gap_s: float) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        response = http.get(url)
        out.append((time.perf_counter() - t0) * 1000)
        response.raise_for_status()
        time.sleep(gap_s)
    return out


def summary(ms: list[float]) -> dict[str, float]:
    q = statistics.quantiles(ms, n=100, method="inclusive")
    return {"p50_ms": round(statistics.median(ms), 2), "p99_ms": round(q[98], 2), "max_ms": round(max(ms), 2),
            "n": len(ms)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--requests", type=int, default=300, help="requests per phase")
    parser.add_argument("--gap-ms", type=float, default=20.0, help="pause between requests")
    add_run_flags(parser)
    args = parser.parse_args()

    with served(args.cache_dir) as server, httpx.Client(base_url=server.url, timeout=30,
                                                         headers=server.headers) as http:
        elements = [e for e in args.elements.split(",") if e]
        idle_run = http.post("/api/runs", json={"elements": elements, "preset": "smoke", "episodes": 1,
                                                "auto_reset": True}).raise_for_status().json()["id"]
        wait_until(lambda: http.get(f"/api/runs/{idle_run}").json()["status"] == "finished",
                   "the warm-up run (demo generation on first use)", 1800)
        idle = latencies_ms(http, f"/api/runs/{idle_run}", args.requests, args.gap_ms / 1000)

        run = http.post("/api/runs", json={"elements": elements, "preset": args.preset, "episodes": 100_000,
                                           "reset_every": 10, "auto_reset": True}).raise_for_status().json()["id"]
        wait_until(lambda: http.get(f"/api/runs/{run}").json()["episodes"] >= 1,
                   f"run {run} to start practicing (demos + pretraining)", 3600)
        before = http.get(f"/api/runs/{run}").json()["episodes"]
        t0 = time.monotonic()
        training = latencies_ms(http, f"/api/runs/{run}", args.requests, args.gap_ms / 1000)
        after = http.get(f"/api/runs/{run}").json()
        http.post(f"/api/runs/{run}/stop")

    result = {"endpoint": "GET /api/runs/{id}", "preset": args.preset, "elements": elements, "cpus": os.cpu_count(),
              "idle": summary(idle), "training": summary(training),
              "episodes_during_measurement": after["episodes"] - before, "measurement_s": round(time.monotonic() - t0, 1)}
    result["p50_ratio"] = round(result["training"]["p50_ms"] / result["idle"]["p50_ms"], 2)
    result["p99_ratio"] = round(result["training"]["p99_ms"] / result["idle"]["p99_ms"], 2)
    print(f"{'':10}{'p50 ms':>10}{'p99 ms':>10}{'max ms':>10}")
    for phase in ("idle", "training"):
        s = result[phase]
        print(f"{phase:10}{s['p50_ms']:>10.2f}{s['p99_ms']:>10.2f}{s['max_ms']:>10.2f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
