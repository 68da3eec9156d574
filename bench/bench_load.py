"""Load: concurrent clients against a real `dbap serve` while a run trains, and against the idle server.

    .venv/bin/python bench/bench_load.py [--seconds 60] [--readers 40] [--sse 10] [--rate 4] \\
        [--light-readers 20] [--preset quick] [--elements slider,cabinet] [--dataset FILE] [--practice]

One server process (loopback, temp SQLite file, an operator token) trains one run with auto resets in
its worker process. Once the run trains (pretraining, or practice), four phases of --seconds
(at least) each:

1. **alone**: no clients; the run's speed is the baseline.
2. **heavy**: --readers readers each send `GET /api/runs/{id}` --rate × --seconds times on a paced
   schedule (--rate a second; a late answer sends the next at once) while --sse listeners hold the
   live event stream open for --seconds. A server (or client) slower than the schedule stretches
   the phase: every phase offers the same requests, and `duration_s` says how long they took.
3. **light, training**: --light-readers readers at --rate requests/s, no listeners.
4. **light, idle**: the run is stopped; the same light clients on the server with nothing to train.

Reported per phase: p50/p99/max latency of the reads, errors (non-2xx answers, transport errors, SSE
streams that broke: must be 0), the run's speed (pretraining updates/s or practice episodes/s,
whichever phase the run is in; a 10 Hz poll of the run, one more reader in every phase, times each
step it reports) and the load average when the phase ended;
then the ratios: speed under heavy load / alone, and light p99 training / idle. The speed phases must
stay in one training phase: a run that leaves pretraining meanwhile is an error (use fewer --seconds).
`--dataset` uploads a demonstrations file (POST /api/datasets) for the run, so a cold cache does not
spend its first ten minutes on scripted play; `--practice` waits for the run's first practice
episodes, so the speed is practice episodes/s. Clients and server share this machine's CPUs.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from served import add_run_flags, served, wait_until  # noqa: E402


class Speedometer:
    """The run's work done (pretraining updates from its progress, else its episodes), polled every
    0.1 s on a thread, each change kept with the time it was first seen: pretraining reports every 1 %
    of its updates (seconds apart), so a phase's speed is measured between the first and the last
    change seen inside it, not over its nominal length."""

    def __init__(self, url: str, headers: dict[str, str], run_id: int) -> None:
        self._http = httpx.Client(base_url=url, headers=headers, timeout=30)
        self._path = f"/api/runs/{run_id}"
        self.changes: list[tuple[float, str, int]] = []
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def __enter__(self) -> Speedometer:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._done.set()
        self._thread.join()
        self._http.close()

    def _poll(self) -> None:
        while not self._done.wait(0.1):
            run = self._http.get(self._path).raise_for_status().json()
            progress = run["phase_progress"] or {}
            now = ("pretrain", progress["done"]) if run["phase"] == "pretraining" else ("practice", run["episodes"])
            if not self.changes or self.changes[-1][1:] != now:
                self.changes.append((time.monotonic(), *now))

    @property
    def latest(self) -> tuple[float, str, int] | None:
        return self.changes[-1] if self.changes else None

    def speed(self, start: float, end: float) -> tuple[str, float]:
        """(training phase, work per second) between `start` and `end` (time.monotonic())."""
        seen = [c for c in self.changes if start <= c[0] <= end]
        if len(seen) < 2:
            raise SystemExit(f"the run reported {len(seen)} step(s) in a phase: use more --seconds")
        (t0, phase, a), (t1, last_phase, b) = seen[0], seen[-1]
        if phase != last_phase:
            raise SystemExit(f"the run went from {phase} to {last_phase} during a phase: use fewer --seconds")
        return phase, (b - a) / (t1 - t0)


async def reader(http: httpx.AsyncClient, path: str, stop_at: float, interval_s: float,
                 latencies: list[float], errors: list[str]) -> None:
    slot = time.monotonic()
    while slot < stop_at:
        t0 = time.perf_counter()
        try:
            response = await http.get(path)
            latencies.append((time.perf_counter() - t0) * 1000)
            if response.status_code != 200:
                errors.append(f"{path}: {response.status_code}")
        except httpx.HTTPError as e:
            errors.append(f"{path}: {type(e).__name__}")
        slot += interval_s
        await asyncio.sleep(max(0.0, slot - time.monotonic()))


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


async def load(url: str, headers: dict[str, str], run_id: int, *, readers: int, sse: int, rate: float,
               seconds: float) -> dict:
    """`readers` paced readers of the run and `sse` event-stream listeners for `seconds`."""
    latencies: list[float] = []
    errors: list[str] = []
    sse_counts: list[int] = []
    started = time.monotonic()
    stop_at = started + seconds
    limits = httpx.Limits(max_connections=readers + sse + 5, max_keepalive_connections=readers + sse + 5)
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=30, limits=limits) as http:
        tasks = [listener(http, stop_at, sse_counts, errors) for _ in range(sse)]
        tasks += [reader(http, f"/api/runs/{run_id}", stop_at, 1 / rate, latencies, errors) for _ in range(readers)]
        await asyncio.gather(*tasks)
    took = time.monotonic() - started
    q = statistics.quantiles(latencies, n=100, method="inclusive")
    result = {"readers": readers, "sse_listeners": sse, "requests": len(latencies), "duration_s": round(took, 1),
              "requests_per_s": round(len(latencies) / took, 1), "p50_ms": round(statistics.median(latencies), 1),
              "p99_ms": round(q[98], 1), "max_ms": round(max(latencies), 1), "errors": len(errors),
              "error_examples": errors[:5]}
    if sse:
        result.update(sse_events_min=min(sse_counts, default=0), sse_events_total=sum(sse_counts))
    return result


def upload(http: httpx.Client, path: Path) -> str:
    """The dataset file into the server's datasets folder; the name a run gives as its `dataset`."""
    with path.open("rb") as f:
        http.post("/api/datasets", params={"name": path.name}, content=f,
                  headers={"Content-Type": "application/octet-stream"}, timeout=600).raise_for_status()
    return path.name


def load_average() -> float:
    return round(os.getloadavg()[0], 2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="length of each phase")
    parser.add_argument("--readers", type=int, default=40, help="readers of the heavy phase")
    parser.add_argument("--sse", type=int, default=10, help="live event-stream listeners of the heavy phase")
    parser.add_argument("--rate", type=float, default=4.0, help="requests per second of each reader")
    parser.add_argument("--light-readers", type=int, default=20, help="readers of the light phases")
    parser.add_argument("--dataset", type=Path, help="demonstrations to upload and train on (else scripted play)")
    parser.add_argument("--practice", action="store_true", help="measure practice (episodes/s): wait for the run's "
                        "first episodes, past its pretraining (quick: minutes unless its pretrained policy is cached)")
    add_run_flags(parser)
    args = parser.parse_args()

    with served(args.cache_dir) as server, httpx.Client(base_url=server.url, headers=server.headers,
                                                        timeout=30) as http:
        config = {"elements": [e for e in args.elements.split(",") if e], "preset": args.preset,
                  "episodes": 100_000, "reset_every": 10, "auto_reset": True}
        if args.dataset:
            config["dataset"] = upload(http, args.dataset)
        run_id = http.post("/api/runs", json=config).raise_for_status().json()["id"]
        clients = {"url": server.url, "headers": server.headers, "run_id": run_id, "rate": args.rate,
                   "seconds": args.seconds}
        phases: dict[str, dict] = {}
        with Speedometer(server.url, server.headers, run_id) as meter:
            wait_until(lambda: (c := meter.latest) and (c[1] == "practice" and c[2] >= 2 or
                                                         not args.practice and c[1] == "pretrain" and c[2] > 0),
                       "the run to train (practice, or with no --practice pretraining)", 3600, every_s=1.0)
            t0 = time.monotonic()
            time.sleep(args.seconds)
            t1 = time.monotonic()
            phases["alone"] = {"load_average": load_average()}
            phases["heavy"] = asyncio.run(load(**clients, readers=args.readers, sse=args.sse))
            t2 = time.monotonic()
            phases["heavy"]["load_average"] = load_average()
            phases["light_training"] = asyncio.run(load(**clients, readers=args.light_readers, sse=0))
            phases["light_training"]["load_average"] = load_average()
        (training, alone), (_, heavy) = meter.speed(t0, t1), meter.speed(t1, t2)
        http.post(f"/api/runs/{run_id}/stop").raise_for_status()
        wait_until(lambda: http.get(f"/api/runs/{run_id}").json()["status"] == "stopped", "the stop", 60)
        phases["light_idle"] = asyncio.run(load(**clients, readers=args.light_readers, sse=0))
        phases["light_idle"]["load_average"] = load_average()

    unit = "updates_per_s" if training == "pretrain" else "episodes_per_s"
    phases["alone"][unit], phases["heavy"][unit] = round(alone, 2), round(heavy, 2)
    print(json.dumps({"preset": args.preset, "elements": config["elements"], "dataset": config.get("dataset"),
                      "training_phase": training, "cpus": os.cpu_count(), "seconds": args.seconds, "rate": args.rate,
                      **phases, "speed_ratio_heavy_to_alone": round(heavy / alone, 2),
                      "light_p99_ratio_training_to_idle": round(phases["light_training"]["p99_ms"]
                                                                / phases["light_idle"]["p99_ms"], 2)}))

if __name__ == "__main__":
    main()
