"""Hostile clients against a real `dbap serve` (viser on) while a smoke run trains: the probes of
docs/robustness.md's table, each with what it measured.

    OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python bench/probe_hostile.py [--episodes 500] [--stalled 15] [--lock-s 15]

1. `--stalled` exports with the checkpoint through a 2 KB receive window that never read (the
   export caps raised to admit them all, so each one is in flight; one answered 409 because the
   run rotated its checkpoint meanwhile is asked again), then the time of
   `GET /api/runs/{id}`, `GET /api/runs` and one more export (429).
2. Another process holds the SQLite write lock `--lock-s` seconds (`BEGIN IMMEDIATE`, past the
   10 s busy timeout) while the run trains.
3. 17 event streams from one client (the cap is 16), and `GET /api/runs/{id}` meanwhile.
4. Dataset names the file system cannot take, and a hard link to the live database.
5. viser's port asked with `Host: evil.example`, and a websocket from `Origin: http://evil.example`.
6. When the run has ended: stored = counted = asked, contiguous; then it is deleted and the next
   run's id is compared with its.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

sys.path.insert(0, str(Path(__file__).resolve().parent))
from served import ROOT, served, wait_until  # noqa: E402

sys.path.insert(0, str(ROOT))
from tests.api_support import stalled_get, status_of  # noqa: E402

HOLD = ("import sqlite3, sys, time; db = sqlite3.connect(sys.argv[1], isolation_level=None); "
        "db.execute('BEGIN IMMEDIATE'); print('locked', flush=True); time.sleep(float(sys.argv[2])); db.execute('COMMIT')")


def timed(client: httpx.Client, path: str) -> tuple[int, float]:
    began = time.perf_counter()
    status = client.get(path).status_code
    return status, time.perf_counter() - began


def max_latency(client: httpx.Client, path: str, n: int = 10) -> dict:
    answers = [timed(client, path) for _ in range(n)]
    return {"statuses": sorted({s for s, _ in answers}), "max_s": round(max(t for _, t in answers), 3)}


def probe_exports(s, client: httpx.Client, run_id: int, n: int) -> dict:
    """`n` stalled exports answered 200 (one the training run's checkpoint rotation answered 409 is asked again)."""
    socks, answered = [], {}
    try:
        while len(socks) < n and sum(answered.values()) < 5 * n:
            sock = stalled_get(s.url, f"/api/runs/{run_id}/export?checkpoint=true")
            status = status_of(sock)
            answered[status] = answered.get(status, 0) + 1
            (socks.append(sock) if status == 200 else sock.close())
        zips = list((s.data_dir / "exports").iterdir())
        return {"stalled": len(socks), "answered": answered, "zips_in_flight": len(zips),
                "zip_bytes": max(p.stat().st_size for p in zips),
                "get_run": max_latency(client, f"/api/runs/{run_id}"), "get_runs": max_latency(client, "/api/runs", 3),
                "one_more_export": timed(client, f"/api/runs/{run_id}/export?checkpoint=true")}
    finally:
        for sock in socks:
            sock.close()


def probe_lock(s, client: httpx.Client, run_id: int, seconds: float) -> dict:
    """The episodes the API counts before, during (polled) and after the lock, and how long after its
    release the count moves again: training waited for storage instead of dropping episodes."""
    db = s.db_url.removeprefix("sqlite:///")
    episodes = lambda: client.get(f"/api/runs/{run_id}").json()["episodes"]  # noqa: E731
    before = episodes()
    holder = subprocess.Popen([sys.executable, "-c", HOLD, db, str(seconds)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    began, during, slowest = time.monotonic(), set(), 0.0
    while holder.poll() is None:
        status, took = timed(client, f"/api/runs/{run_id}")
        during.add(episodes())
        slowest = max(slowest, took)
        time.sleep(0.5)
    released = time.monotonic()
    last = max(during)
    wait_until(lambda: episodes() > last, "an episode stored after the lock", 120, every_s=0.1)
    return {"lock_s": round(released - began, 1), "episodes_before": before, "episodes_during": sorted(during),
            "next_episode_after_release_s": round(time.monotonic() - released, 2), "get_run_during_max_s": round(slowest, 3)}


def probe_streams(s, client: httpx.Client, run_id: int, n: int = 17) -> dict:
    socks = [stalled_get(s.url, "/api/events") for _ in range(n)]
    try:
        statuses = [status_of(sock) for sock in socks]
        return {"streams": n, "200": statuses.count(200), "429": statuses.count(429),
                "get_run": max_latency(client, f"/api/runs/{run_id}")}
    finally:
        for sock in socks:
            sock.close()


def probe_datasets(s, client: httpx.Client) -> dict:
    folder = s.data_dir / "datasets"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "loop.npz").symlink_to(folder / "loop.npz")
    os.close(os.open(bytes(folder) + b"/\xff.npz", os.O_CREAT | os.O_WRONLY))
    os.link(s.db_url.removeprefix("sqlite:///"), folder / "live.npz")
    run = {"elements": ["slider"], "preset": "smoke", "episodes": 2}
    names = {"300 characters": "x" * 300 + ".npz", "symlink loop": "loop.npz", "hard link to the database": "live.npz"}
    out = {what: client.post("/api/runs", json={**run, "dataset": name}).status_code for what, name in names.items()}
    listing = client.get("/api/datasets")
    out["listing"] = [listing.status_code, [d["name"] for d in listing.json()["items"]]]
    return out


def probe_viser(port: int) -> dict:
    plain = httpx.get(f"http://127.0.0.1:{port}/", timeout=30).status_code
    evil = httpx.get(f"http://127.0.0.1:{port}/", headers={"Host": "evil.example"}, timeout=30).status_code
    protocol = [f"viser-v{viser.__version__}"]
    try:
        connect(f"ws://127.0.0.1:{port}", origin="http://evil.example", subprotocols=protocol, open_timeout=30).close()
        cross = "connected"
    except InvalidStatus as e:
        cross = e.response.status_code
    with connect(f"ws://127.0.0.1:{port}", origin=f"http://127.0.0.1:{port}", subprotocols=protocol,
                 open_timeout=30, max_size=None) as ws:  # the kitchen's meshes: a few MB
        own = "connected, scene received" if ws.recv(timeout=30) else "connected"
    return {"host 127.0.0.1": plain, "host evil.example": evil, "ws origin evil.example": cross, "ws own origin": own}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--checkpoint-every", type=int, default=250, help="the first checkpoint's replay makes the "
                        "export's size (about 5 MB at 250 smoke episodes: more than the sockets' buffers hold)")
    parser.add_argument("--stalled", type=int, default=15)
    parser.add_argument("--lock-s", type=float, default=15.0)
    parser.add_argument("--cache-dir", type=Path, default=ROOT / "var" / "cache")
    args = parser.parse_args()
    caps = {"DBAP_MAX_EXPORTS_PER_CLIENT": str(args.stalled), "DBAP_MAX_EXPORTS": str(args.stalled)}
    report: dict = {"load_1min_start": os.getloadavg()[0]}
    with served(args.cache_dir, env=caps, viser=True, start_timeout_s=180) as s, \
            httpx.Client(base_url=s.url, headers=s.headers, timeout=120) as client:
        config = {"elements": ["slider"], "preset": "smoke", "episodes": args.episodes, "reset_every": 1000,
                  "auto_reset": True, "checkpoint_every": args.checkpoint_every, "seed": 0}
        run_id = client.post("/api/runs", json=config).json()["id"]
        wait_until(lambda: client.get(f"/api/runs/{run_id}/export?checkpoint=true").status_code == 200,
                   "the run's first checkpoint", 600, every_s=1)
        report["exports"] = probe_exports(s, client, run_id, args.stalled)
        report["lock"] = probe_lock(s, client, run_id, args.lock_s)
        report["streams"] = probe_streams(s, client, run_id)
        report["datasets"] = probe_datasets(s, client)
        report["viser"] = probe_viser(s.viser_port)
        run = wait_until(lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] in
                         ("finished", "failed", "stopped") and r, "the run to end", 3600, every_s=1)
        stored = [e["index"] for e in client.get(f"/api/runs/{run_id}/episodes", params={"limit": 1000}).json()["items"]]
        report["run"] = {"status": run["status"], "error": run["error"], "asked": args.episodes,
                         "counted": run["episodes"], "stored": len(stored),
                         "contiguous": stored == list(range(1, len(stored) + 1))}
        assert client.delete(f"/api/runs/{run_id}").status_code == 204
        after = client.post("/api/runs", json={**config, "episodes": 1}).json()["id"]
        client.post(f"/api/runs/{after}/stop")
        report["ids"] = {"deleted": run_id, "next": after}
    report["load_1min_end"] = os.getloadavg()[0]
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
