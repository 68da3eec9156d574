"""Load: concurrent clients against a real `dbap serve` while a run trains, and against the idle server.

    .venv/bin/python bench/bench_load.py [--seconds 30] [--readers 50] [--sse 0] [--rate 4] \\
        [--light-readers 20] [--plain] [--client lean|httpx] [--preset quick] [--elements slider,cabinet] \\
        [--dataset FILE] [--practice] [--out results/load.json]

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

Each reader is one keep-alive connection that behaves as the dashboard's fetch does: once it holds
an answer with an ETag it asks with If-None-Match and takes a 304 as its kept copy (`--plain`:
every GET unconditional). `--client lean` (the default) writes and parses HTTP/1.1 itself, at about
0.15 ms of CPU a request; `--client httpx` is httpx's AsyncClient, about 3 ms a request, more than
the server spends answering, on the same cores as the server and the run.

Reported per phase: p50/p99/max latency of the reads, the answers by status, errors (answers other
than 200/304, transport errors, SSE streams that broke: must be 0), the run's speed (pretraining
updates/s or practice episodes/s, whichever phase the run is in; a 10 Hz poll of the run, one more
reader in every phase, times each step it reports), the load average when the phase ended, and the
cores' worth of CPU the bench's own process (clients), the server, the run's worker and the rest of
the machine took (/proc; `rest_of_machine_cores` is what else ran meanwhile);
then the ratios: speed under heavy load / alone, and light p99 training / idle. The speed phases must
stay in one training phase: a run that leaves pretraining meanwhile is an error (use fewer --seconds).
`--dataset` uploads a demonstrations file (POST /api/datasets) for the run, so a cold cache does not
spend its first ten minutes on scripted play; `--practice` waits for the run's first practice
episodes, so the speed is practice episodes/s. The report goes to --out (results/load.json), stamped
with the code's commit and the time, as the other results are.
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
from collections import Counter
from collections.abc import Awaitable, Callable
from functools import partial
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from served import ROOT, add_run_flags, served, wait_until  # noqa: E402

sys.path.insert(0, str(ROOT))
from app.reproduce.provenance import code_commit, made_at  # noqa: E402


class Speedometer:
    """The run's work done (pretraining updates from its progress, else its episodes), polled every
    0.1 s on a thread, each change kept with the time it was first seen: pretraining reports every 1 %
    of its updates (seconds apart), so a phase's speed is measured between the first and the last
    change seen inside it, not over its nominal length."""

    def __init__(self, url: str, headers: dict[str, str], run_id: int) -> None:
        self._http = httpx.Client(base_url=url, headers=headers, timeout=30)
        self._path = f"/api/runs/{run_id}"
        self.changes: list[tuple[float, str, int]] = []
        self.status, self.error = "queued", None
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
            self.status, self.error = run["status"], run["error"]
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


class LeanConnection:
    """One keep-alive HTTP/1.1 connection, as a browser holds per tab, with next to no client-side
    CPU: the request written as bytes, the status line and headers split, the body read by its
    Content-Length. httpx costs the bench's process about 3 ms of CPU per request, more than the
    server spends answering it, and on 2 cores shared with the run that CPU is the server's too;
    `--client httpx` measures with it still."""

    def __init__(self, url: str, headers: dict[str, str]) -> None:
        self._host, port = url.removeprefix("http://").split(":")
        self._port = int(port)
        self._fixed = "".join(f"{k}: {v}\r\n" for k, v in {"Host": f"{self._host}:{self._port}", **headers}.items())
        self._streams: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None

    async def get(self, path: str, headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], bytes]:
        """(status, headers with lower-case names, body); a keep-alive connection the server closed
        meanwhile is opened again once, as a browser does."""
        extra = "".join(f"{k}: {v}\r\n" for k, v in (headers or {}).items())
        request = f"GET {path} HTTP/1.1\r\n{self._fixed}{extra}\r\n".encode()
        for attempt in (0, 1):
            fresh = self._streams is None
            if fresh:
                self._streams = await asyncio.open_connection(self._host, self._port)
            reader, writer = self._streams
            try:
                writer.write(request)
                head = await reader.readuntil(b"\r\n\r\n")
            except (ConnectionError, asyncio.IncompleteReadError):
                await self.close()
                if fresh or attempt:
                    raise
                continue
            lines = head.decode("latin-1").split("\r\n")
            status = int(lines[0].split(" ", 2)[1])
            fields = {k.strip().lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:] if line)}
            body = b""
            if status not in (204, 304) and "content-length" in fields:
                body = await reader.readexactly(int(fields["content-length"]))
            if fields.get("connection", "").lower() == "close":
                await self.close()
            return status, fields, body
        raise AssertionError("unreachable")

    async def close(self) -> None:
        if self._streams is not None:
            self._streams[1].close()
            self._streams = None


async def _httpx_get(http: httpx.AsyncClient, path: str, headers: dict[str, str] | None
                     ) -> tuple[int, dict[str, str], bytes]:
    response = await http.get(path, headers=headers)
    return response.status_code, dict(response.headers), response.content


async def reader(get: Callable[..., Awaitable[tuple[int, dict[str, str], bytes]]], path: str, stop_at: float,
                 interval_s: float, latencies: list[float], errors: list[str], statuses: Counter[int],
                 conditional: bool) -> None:
    """GET `path` every `interval_s`. `conditional`: as a browser's fetch does with an answer that
    came with an ETag (and `Cache-Control: no-cache`), ask with If-None-Match and take a 304 as the
    copy kept, which is parsed as the 200 was (the dashboard reads the JSON either way)."""
    slot = time.monotonic()
    kept: tuple[str, bytes] | None = None  # (ETag, body) of the last 200
    while slot < stop_at:
        t0 = time.perf_counter()
        try:
            status, headers, body = await get(path, {"If-None-Match": kept[0]} if conditional and kept else None)
            if status == 200:
                json.loads(body)
                kept = (headers["etag"], body) if "etag" in headers else None
            elif status == 304 and kept is not None:
                json.loads(kept[1])
            else:
                errors.append(f"{path}: {status}")
            latencies.append((time.perf_counter() - t0) * 1000)
            statuses[status] += 1
        except (httpx.HTTPError, OSError, asyncio.IncompleteReadError, ValueError) as e:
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
               seconds: float, conditional: bool, client: str) -> dict:
    """`readers` paced readers of the run and `sse` event-stream listeners for `seconds`."""
    latencies: list[float] = []
    errors: list[str] = []
    sse_counts: list[int] = []
    statuses: Counter[int] = Counter()
    started = time.monotonic()
    stop_at = started + seconds
    limits = httpx.Limits(max_connections=readers + sse + 5, max_keepalive_connections=readers + sse + 5)
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=30, limits=limits) as http:
        tasks = [listener(http, stop_at, sse_counts, errors) for _ in range(sse)]
        connections = [LeanConnection(url, headers) if client == "lean" else None for _ in range(readers)]
        gets = [c.get if c is not None else partial(_httpx_get, http) for c in connections]
        tasks += [reader(get, f"/api/runs/{run_id}", stop_at, 1 / rate, latencies, errors, statuses, conditional)
                  for get in gets]
        await asyncio.gather(*tasks)
        for c in connections:
            if c is not None:
                await c.close()
    took = time.monotonic() - started
    q = statistics.quantiles(latencies, n=100, method="inclusive")
    result = {"readers": readers, "sse_listeners": sse, "requests": len(latencies), "duration_s": round(took, 1),
              "requests_per_s": round(len(latencies) / took, 1), "p50_ms": round(statistics.median(latencies), 1),
              "p99_ms": round(q[98], 1), "max_ms": round(max(latencies), 1), "errors": len(errors),
              "error_examples": errors[:5], "answers": {str(k): v for k, v in sorted(statuses.items())}}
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


TICK = os.sysconf("SC_CLK_TCK")


def _stat(pid: int) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2:].split()  # the fields after the command's name, from state on


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (fields := _stat(int(entry.name))) is not None and int(fields[1]) == pid:
            found.append(int(entry.name))
    return found


class CpuMeter:
    """CPU seconds, per phase, of the bench's own process (the clients and the speedometer), the
    server's, the run's worker's, and the rest of the machine (whatever else runs: other users'
    tests would show here), from /proc (Linux)."""

    def __init__(self) -> None:
        self.server = next(p for p in _children(os.getpid()) if " serve " in _cmdline(p))
        workers = [p for p in _children(self.server) if "spawn_main" in _cmdline(p)
                   and "resource_tracker" not in _cmdline(p)]
        self.worker = workers[0] if workers else None

    def _process(self, pid: int | None) -> float:
        fields = _stat(pid) if pid is not None else None
        return (int(fields[11]) + int(fields[12])) / TICK if fields else 0.0

    def snapshot(self) -> dict[str, float]:
        own = os.times()
        cpu = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
        busy = (sum(cpu[:8]) - cpu[3] - cpu[4]) / TICK  # all but idle and iowait
        return {"client": own.user + own.system, "server": self._process(self.server),
                "worker": self._process(self.worker), "machine": busy, "at": time.monotonic()}

    @staticmethod
    def between(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
        """Cores' worth of CPU each took between two snapshots (1.0: one core all the time)."""
        wall = b["at"] - a["at"]
        used = {k: (b[k] - a[k]) / wall for k in ("client", "server", "worker", "machine")}
        used["rest_of_machine"] = max(0.0, used["machine"] - used["client"] - used["server"] - used["worker"])
        return {f"{k}_cores": round(v, 2) for k, v in used.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=30.0, help="length of each phase")
    parser.add_argument("--readers", type=int, default=50, help="readers of the heavy phase")
    parser.add_argument("--sse", type=int, default=0, help="live event-stream listeners of the heavy phase")
    parser.add_argument("--rate", type=float, default=4.0, help="requests per second of each reader")
    parser.add_argument("--light-readers", type=int, default=20, help="readers of the light phases")
    parser.add_argument("--plain", action="store_true", help="readers send plain GETs (no If-None-Match): "
                        "not what a browser does, the worst case for the server")
    parser.add_argument("--client", choices=["lean", "httpx"], default="lean", help="the readers' HTTP client: "
                        "lean (a keep-alive connection each, next to no CPU) or httpx (about 3 ms of CPU a request)")
    parser.add_argument("--dataset", type=Path, help="demonstrations to upload and train on (else scripted play)")
    parser.add_argument("--practice", action="store_true", help="measure practice (episodes/s): wait for the run's "
                        "first episodes, past its pretraining (quick: minutes unless its pretrained policy is cached)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "load.json",
                        help="the results file (stamped with the code's commit); '-' for none")
    add_run_flags(parser)
    args = parser.parse_args()
    report = {"commit": code_commit(), "made_at": made_at(), "command": "python " + " ".join(sys.argv),
              "machine": f"{os.cpu_count()} cores", "load_1min_start": load_average(),
              "environment": {k: v for k, v in sorted(os.environ.items()) if k.startswith("DBAP_") or k == "OMP_NUM_THREADS"}}

    with served(args.cache_dir) as server, httpx.Client(base_url=server.url, headers=server.headers,
                                                        timeout=30) as http:
        config = {"elements": [e for e in args.elements.split(",") if e], "preset": args.preset,
                  "episodes": 100_000, "reset_every": 10, "auto_reset": True}
        if args.dataset:
            config["dataset"] = upload(http, args.dataset)
        run_id = http.post("/api/runs", json=config).raise_for_status().json()["id"]
        clients = {"url": server.url, "headers": server.headers, "run_id": run_id, "rate": args.rate,
                   "seconds": args.seconds, "conditional": not args.plain, "client": args.client}
        phases: dict[str, dict] = {}
        with Speedometer(server.url, server.headers, run_id) as meter:
            def training() -> bool:
                if meter.status in ("failed", "stopped", "finished"):
                    raise SystemExit(f"the run ended {meter.status} before it trained: {meter.error}")
                c = meter.latest
                return bool(c) and (c[1] == "practice" and c[2] >= 2 or
                                    not args.practice and c[1] == "pretrain" and c[2] > 0)

            wait_until(training, "the run to train (practice, or with no --practice pretraining)", 3600, every_s=1.0)
            cpu = CpuMeter()
            c0 = cpu.snapshot()
            t0 = time.monotonic()
            time.sleep(args.seconds)
            t1 = time.monotonic()
            c1 = cpu.snapshot()
            phases["alone"] = {"load_average": load_average(), **cpu.between(c0, c1)}
            phases["heavy"] = asyncio.run(load(**clients, readers=args.readers, sse=args.sse))
            t2 = time.monotonic()
            c2 = cpu.snapshot()
            phases["heavy"].update(load_average=load_average(), **cpu.between(c1, c2))
            phases["light_training"] = asyncio.run(load(**clients, readers=args.light_readers, sse=0))
            c3 = cpu.snapshot()
            phases["light_training"].update(load_average=load_average(), **cpu.between(c2, c3))
        (training, alone), (_, heavy) = meter.speed(t0, t1), meter.speed(t1, t2)
        http.post(f"/api/runs/{run_id}/stop").raise_for_status()
        wait_until(lambda: http.get(f"/api/runs/{run_id}").json()["status"] == "stopped", "the stop", 60)
        c4 = cpu.snapshot()
        phases["light_idle"] = asyncio.run(load(**clients, readers=args.light_readers, sse=0))
        phases["light_idle"].update(load_average=load_average(), **cpu.between(c4, cpu.snapshot()))

    unit = "updates_per_s" if training == "pretrain" else "episodes_per_s"
    phases["alone"][unit], phases["heavy"][unit] = round(alone, 2), round(heavy, 2)
    report.update({"preset": args.preset, "elements": config["elements"], "dataset": config.get("dataset"),
                   "training_phase": training, "cpus": os.cpu_count(), "seconds": args.seconds, "rate": args.rate,
                   "readers_send": "plain GETs" if args.plain else "If-None-Match once they hold an ETag",
                   "client": args.client,
                   **phases, "speed_ratio_heavy_to_alone": round(heavy / alone, 2),
                   "light_p99_ratio_training_to_idle": round(phases["light_training"]["p99_ms"]
                                                             / phases["light_idle"]["p99_ms"], 2),
                   "load_1min_end": load_average()})
    text = json.dumps(report, indent=2) + "\n"
    if str(args.out) != "-":
        args.out.write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
