"""Hostile clients against a real `dbap serve` (viser on) while a smoke run trains: the probes of
docs/robustness.md's table, each with what it measured, written to results/probe_hostile.json
(stamped with the code's commit).

    OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python bench/probe_hostile.py [--episodes 1500] [--stalled 15] [--lock-s 15]

1. `--stalled` exports with the checkpoint through a 2 KB receive window that never read (the
   export caps raised to admit them all, so each one is in flight; one answered 409 because the
   run rotated its checkpoint meanwhile is asked again), then the time of
   `GET /api/runs/{id}`, `GET /api/runs` and one more export (429).
2. Another process holds the SQLite write lock `--lock-s` seconds (`BEGIN IMMEDIATE`, past the
   10 s busy timeout) while the run trains.
3. 17 event streams from one client (the cap is 16), and `GET /api/runs/{id}` meanwhile.
4. The address-spread stream flood: 16 streams from each of 62 loopback addresses (992, no token),
   held `--flood-s` seconds while `GET /api/runs` is timed and the run's episodes counted; then
   all closed, and the server's log searched for tracebacks.
5. viser's "Update rate (Hz)" slider: a websocket from a page on another port (its Origin), then
   the values 0, -1 and 1e9 sent from the view's own origin, each followed by the pose messages a
   second tab receives in the next seconds.
6. The replay flood: a page on another port holding 73 `<img>` tags of the replay link (no token,
   no CORS needed), and 16 replay links at once, with `GET /api/runs` timed meanwhile.
7. The framed click: a page on another port frames the signed-in run page at opacity 0 under a
   decoy button and clicks the decoy; the run's status before and after.
8. The `#token=` link: another operator's sign-in link opened where one is signed in, then inside
   a frame of another port's page.
9. Dataset names the file system cannot take, and a hard link to the live database.
10. viser's port asked with `Host: evil.example`, and a websocket from `Origin: http://evil.example`.
11. When the run has ended: stored = counted = asked, contiguous; then it is deleted and the next
   run's id is compared with its.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import viser
from playwright.sync_api import Browser, BrowserContext
from playwright.sync_api import TimeoutError as PlaywrightTimeout
from websockets.exceptions import InvalidStatus
from websockets.sync.client import ClientConnection, connect

sys.path.insert(0, str(Path(__file__).resolve().parent))
from served import ROOT, served, wait_until  # noqa: E402

sys.path.insert(0, str(ROOT))
from app.reproduce.provenance import code_commit, made_at  # noqa: E402
from app.viz.headless import open_client, set_gui_value, slider_uuid  # noqa: E402
from tests.api_support import stalled_get, status_of  # noqa: E402
from tests.test_browser import chromium, create_token  # noqa: E402
from tests.test_browser_hostile import AttackerSite  # noqa: E402

OUT = ROOT / "results" / "probe_hostile.json"
TOKEN_KEY = "dbap.operatorToken"  # where the dashboard keeps its sign-in (web/js/api.js)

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


def latencies(client: httpx.Client, path: str, seconds: float, every_s: float = 0.5) -> dict:
    """`GET path` every `every_s` for `seconds`: its statuses, p50 and max (a timeout counts as 5 s)."""
    took, statuses = [], Counter()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        began = time.perf_counter()
        try:
            statuses[client.get(path, timeout=5).status_code] += 1
        except httpx.TimeoutException:
            statuses["timeout"] += 1
        took.append(time.perf_counter() - began)
        time.sleep(every_s)
    return {"statuses": dict(statuses), "p50_s": round(statistics.median(took), 3), "max_s": round(max(took), 3)}


def episodes_per_s(client: httpx.Client, run_id: int, during) -> tuple[float, object]:
    """The run's practice speed (episodes/s) while `during()` runs, and what it returned."""
    began, first = time.monotonic(), client.get(f"/api/runs/{run_id}").json()["episodes"]
    result = during()
    done = client.get(f"/api/runs/{run_id}").json()["episodes"]
    return round((done - first) / (time.monotonic() - began), 2), result


def probe_address_flood(s, client: httpx.Client, run_id: int, log: Path, seconds: float,
                        addresses: int = 62, per_address: int = 16) -> dict:
    """`per_address` stalled streams from each of `addresses` loopback addresses (no token)."""
    alone, _ = episodes_per_s(client, run_id, lambda: time.sleep(seconds / 2))
    socks = []
    try:
        for a in range(addresses):
            socks += [stalled_get(s.url, "/api/events", f"127.0.0.{a + 2}") for _ in range(per_address)]
        statuses = Counter(status_of(sock) for sock in socks)
        flooded, reads = episodes_per_s(client, run_id, lambda: latencies(client, "/api/runs", seconds))
        run_page = latencies(client, f"/api/runs/{run_id}", 3)
    finally:
        for sock in socks:
            sock.close()
    time.sleep(5)  # the closed streams end
    text = log.read_text(errors="replace")
    return {"streams": len(socks), "answered": dict(statuses), "get_runs": reads, "get_run": run_page,
            "episodes_per_s_before": alone, "episodes_per_s_during": flooded,
            "log_tracebacks": text.count("Traceback"), "log_asgi_exceptions": text.count("Exception in ASGI"),
            "log_error_lines": sum("ERROR" in line for line in text.splitlines()),
            "a stream afterwards": stream_status(s.url)}


def stream_status(url: str) -> int:
    """The status a new event stream is answered with."""
    with httpx.stream("GET", f"{url}/api/events", timeout=30) as answer:
        return answer.status_code


def _frames_within(ws: ClientConnection, seconds: float) -> int:
    """How many messages the server sends this client in `seconds`."""
    count, deadline = 0, time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        try:
            ws.recv(timeout=left)
            count += 1
        except TimeoutError:
            break
    return count


def probe_viser_rate(port: int, seconds: float = 4.0) -> dict:
    """The rate slider from a page on another port (refused), then 0, -1 and 1e9 from the view's own
    page, each followed by the frames a second tab (the bystander) receives."""
    protocol, url = [f"viser-v{viser.__version__}"], f"ws://127.0.0.1:{port}"
    try:
        connect(url, origin=f"http://127.0.0.1:{port + 1}", subprotocols=protocol, open_timeout=30).close()
        foreign = "connected"
    except InvalidStatus as e:
        foreign = e.response.status_code
    out: dict = {"ws origin another port": foreign}
    own = f"http://127.0.0.1:{port}"
    with open_client(url, origin=own) as hostile, open_client(url, origin=own) as bystander:
        uuid = slider_uuid(hostile, "Update rate (Hz)")
        _frames_within(bystander, 2.0)  # its scene, sent once
        out["bystander frames before"] = _frames_within(bystander, seconds)
        for value in (0, -1, 1e9):
            set_gui_value(hostile, uuid, value)
            _frames_within(hostile, 0.2)
            out[f"bystander frames after rate {value:g}"] = _frames_within(bystander, seconds)
    out["seconds each"] = seconds
    return out


def signed_in(browser: Browser, s) -> BrowserContext:
    """A browser context whose dashboard keeps the probe's operator signed in (as a sign-in link would)."""
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    token = s.headers["Authorization"].removeprefix("Bearer ")
    context.add_init_script(f"if (!localStorage.getItem({TOKEN_KEY!r})) localStorage.setItem({TOKEN_KEY!r}, {token!r})")
    return context


def timed_get(url: str) -> tuple[int, float]:
    began = time.perf_counter()
    status = httpx.get(url, timeout=30).status_code
    return status, time.perf_counter() - began


def answered_in_log(log: Path, marker: str) -> dict[str, int]:
    """The statuses of the requests whose access-log line holds `marker` (uvicorn's access log: a
    browser does not report answers it blocks, as Chromium's ORB blocks a JSON 429 to an `<img>`)."""
    lines = [line for line in log.read_text(errors="replace").splitlines() if marker in line]
    return dict(Counter(line.rsplit('" ', 1)[1].split()[0] for line in lines))


def probe_replay_flood(s, client: httpx.Client, run_id: int, browser: Browser, attacker: AttackerSite, log: Path,
                       images: int = 73, burst: int = 16) -> dict:
    """`burst` replay links at once (no token), then a page of another port with `images` `<img>` of
    the link, `GET /api/runs` timed meanwhile."""
    link = f"{s.url}/api/runs/{run_id}/episodes/1/replay"
    with ThreadPoolExecutor(burst) as pool:
        answers = list(pool.map(lambda _: timed_get(link + "?at-once"), range(burst)))
    time.sleep(5)  # the per-client bucket refills a little
    context = browser.new_context()
    page = context.new_page()
    reads: dict = {}
    timer = threading.Thread(target=lambda: reads.update(latencies(client, "/api/runs", 20)))
    timer.start()
    page.goto(attacker.page("".join(f'<img src="{link}?img={i}">' for i in range(images))), wait_until="load")
    timer.join()
    context.close()
    return {"at once": {"requests": burst, "answered": answered_in_log(log, "/replay?at-once"),
                        "max_s": round(max(t for _, t in answers), 3)},
            "img page": {"images": images, "answered": answered_in_log(log, "/replay?img=")},
            "get_runs during": reads}


def _status(client: httpx.Client, run_id: int) -> str:
    return client.get(f"/api/runs/{run_id}").json()["status"]


def probe_framed_click(s, client: httpx.Client, run_id: int, browser: Browser, attacker: AttackerSite) -> dict:
    """A decoy click where a framed run page (opacity 0) has its Pause button, from another port."""
    context = signed_in(browser, s)
    own = context.new_page()
    own.goto(f"{s.url}/#/runs/{run_id}")
    x = y = 0.0
    while not x:  # in one go, until laid out: live events redraw the head (a replaced button measures 0)
        x, y = own.get_by_test_id("action-pause").evaluate(
            "b => { const r = b.getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; }",
            timeout=60_000)
    own.close()
    page = context.new_page()
    page.goto(attacker.frame(f"{s.url}/#/runs/{run_id}"), wait_until="load")
    (child,) = page.main_frame.child_frames
    try:  # a framed run page draws its buttons once it has fetched the run; a refused frame never does
        page.frame_locator("#victim").get_by_test_id("action-pause").wait_for(timeout=15_000)
    except PlaywrightTimeout:
        pass
    before = _status(client, run_id)
    page.mouse.click(x, y)
    time.sleep(2)
    rendered = page.frame_locator("#victim").get_by_test_id("token-button").count()
    context.close()
    after = _status(client, run_id)
    if after == "paused":  # the click got through (an unguarded server): let the run go on for the next probes
        client.post(f"/api/runs/{run_id}/resume")
    return {"frame": child.url, "framed page rendered": bool(rendered), "status before": before, "status after": after}


def probe_token_link(s, browser: Browser, attacker: AttackerSite) -> dict:
    """Another operator's sign-in link where the probe's operator is signed in: in a tab (the question
    it asks, dismissed), then inside a frame of another port's page."""
    other = create_token(s.db_url, "mallory")
    token = s.headers["Authorization"].removeprefix("Bearer ")
    out: dict = {}
    for where, url in (("tab", f"{s.url}/#token={other}"), ("frame", attacker.frame(f"{s.url}/#token={other}"))):
        context = signed_in(browser, s)
        page = context.new_page()
        asked: list[str] = []
        page.on("dialog", lambda dialog: (asked.append(dialog.message), dialog.dismiss()))
        page.goto(url, wait_until="load")
        page.wait_for_timeout(3000)
        check = context.new_page()
        check.goto(s.url)
        kept = check.evaluate(f"localStorage.getItem({TOKEN_KEY!r})")
        out[where] = {"asked": asked, "sign-in kept": kept == token, "replaced by the link": kept == other}
        context.close()
    return out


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


def stored_indices(client: httpx.Client, run_id: int) -> list[int]:
    """Every stored episode's index, a page of 1000 at a time."""
    indices: list[int] = []
    while page := client.get(f"/api/runs/{run_id}/episodes",
                             params={"offset": len(indices), "limit": 1000}).json()["items"]:
        indices += [e["index"] for e in page]
    return indices


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=1500)
    parser.add_argument("--checkpoint-every", type=int, default=250, help="the first checkpoint's replay makes the "
                        "export's size (about 5 MB at 250 smoke episodes: more than the sockets' buffers hold)")
    parser.add_argument("--stalled", type=int, default=15)
    parser.add_argument("--lock-s", type=float, default=15.0)
    parser.add_argument("--flood-s", type=float, default=20.0, help="how long the address-spread flood is held")
    parser.add_argument("--cache-dir", type=Path, default=ROOT / "var" / "cache")
    args = parser.parse_args()
    caps = {"DBAP_MAX_EXPORTS_PER_CLIENT": str(args.stalled), "DBAP_MAX_EXPORTS": str(args.stalled)}
    report: dict = {"commit": code_commit(), "made_at": made_at(),
                    "command": " ".join(["python bench/probe_hostile.py", *sys.argv[1:]]),
                    "machine": f"{os.cpu_count()} cores, shared", "load_1min_start": round(os.getloadavg()[0], 2)}
    log = Path(tempfile.mkdtemp(prefix="dbap-probe-")) / "server.log"
    with served(args.cache_dir, env=caps, viser=True, start_timeout_s=180, log=log) as s, \
            httpx.Client(base_url=s.url, headers=s.headers, timeout=120) as client, chromium() as browser:
        attacker = AttackerSite()
        config = {"elements": ["slider"], "preset": "smoke", "episodes": args.episodes, "reset_every": 1000,
                  "auto_reset": True, "checkpoint_every": args.checkpoint_every, "seed": 0}
        run_id = client.post("/api/runs", json=config).json()["id"]
        wait_until(lambda: client.get(f"/api/runs/{run_id}/export?checkpoint=true").status_code == 200,
                   "the run's first checkpoint", 600, every_s=1)
        report["exports"] = probe_exports(s, client, run_id, args.stalled)
        report["lock"] = probe_lock(s, client, run_id, args.lock_s)
        report["streams"] = probe_streams(s, client, run_id)
        report["address_flood"] = probe_address_flood(s, client, run_id, log, args.flood_s)
        report["viser_rate"] = probe_viser_rate(s.viser_port)
        report["replay_flood"] = probe_replay_flood(s, client, run_id, browser, attacker, log)
        report["framed_click"] = probe_framed_click(s, client, run_id, browser, attacker)
        report["token_link"] = probe_token_link(s, browser, attacker)
        report["datasets"] = probe_datasets(s, client)
        report["viser"] = probe_viser(s.viser_port)
        report["load_1min_probes_end"] = round(os.getloadavg()[0], 2)
        run = wait_until(lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] in
                         ("finished", "failed", "stopped") and r, "the run to end", 3600, every_s=1)
        stored = stored_indices(client, run_id)
        report["run"] = {"status": run["status"], "error": run["error"], "asked": args.episodes,
                         "counted": run["episodes"], "stored": len(stored),
                         "contiguous": stored == list(range(1, len(stored) + 1))}
        assert client.delete(f"/api/runs/{run_id}").status_code == 204
        after = client.post("/api/runs", json={**config, "episodes": 1}).json()["id"]
        client.post(f"/api/runs/{after}/stop")
        report["ids"] = {"deleted": run_id, "next": after}
        attacker.shutdown()
    report["load_1min_end"] = round(os.getloadavg()[0], 2)
    OUT.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
