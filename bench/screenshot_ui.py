"""Make the README's dashboard picture (docs/img/dashboard.png) from a real server and a real run.

Starts `dbap serve` on a free port with a throwaway database, starts a 2-element run through the API,
acknowledges its resets until it has practised a while (so the curves, the task graph and the reset
history have something to show), then signs in and opens the run page in headless Chromium while a
reset is pending, plans the longest long-horizon path the task graph has from the all-closed state,
and saves the screenshot down to the reset history.

    .venv/bin/python bench/screenshot_ui.py [--out docs/img/dashboard.png] [--episodes 24]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.test_browser import chromium, distinct_colours, running_server  # noqa: E402

POLL_S = 0.5


def wait_for_pending_reset(url: str, run_id: int, timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run = httpx.get(f"{url}/api/runs/{run_id}").json()
        if run["pending_reset"]:
            return run["pending_reset"]
        if run["status"] in ("finished", "failed", "stopped"):
            raise RuntimeError(f"run {run_id} ended ({run['status']}: {run.get('error')}) before asking for a reset")
        time.sleep(POLL_S)
    raise TimeoutError(f"run {run_id} asked for no reset within {timeout_s} s")


def farthest_reachable(url: str, run_id: int) -> int | None:
    """The goal state with the longest planned path from the all-closed state (None if none)."""
    n_goals = httpx.get(f"{url}/api/runs/{run_id}/graph").json()["n_goals"]
    lengths = {}
    for goal in range(1, n_goals):
        answer = httpx.post(f"{url}/api/runs/{run_id}/plan", json={"start": 0, "goal": goal})
        if answer.status_code == 200:
            lengths[goal] = answer.json()["path_length"]
    return max(lengths, key=lengths.get) if lengths else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img/dashboard.png"))
    parser.add_argument("--episodes", type=int, default=24, help="practise this many episodes before the picture")
    parser.add_argument("--reset-every", type=int, default=6)
    parser.add_argument("--preset", default="smoke")
    parser.add_argument("--timeout", type=float, default=600, help="seconds to wait for each reset")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp, running_server(Path(tmp)) as (url, token):
        config = {"elements": ["slider", "cabinet"], "reset_every": args.reset_every,
                  "episodes": args.episodes + 2 * args.reset_every, "seed": 0, "preset": args.preset}
        auth = {"Authorization": f"Bearer {token}"}
        run_id = httpx.post(f"{url}/api/runs", json=config, headers=auth).raise_for_status().json()["id"]
        while (reset := wait_for_pending_reset(url, run_id, args.timeout))["episode"] < args.episodes:
            httpx.post(f"{url}/api/runs/{run_id}/resets/{reset['id']}/ack", headers=auth).raise_for_status()
            print(f"acknowledged the reset after episode {reset['episode']}", flush=True)

        with chromium() as browser:
            page = browser.new_page(viewport={"width": 1440, "height": 900}, device_scale_factor=1)
            page.goto(f"{url}/#token={token}")  # signed in, as the printed sign-in URL does it
            page.get_by_test_id("token-button").wait_for()
            page.goto(f"{url}/#/runs/{run_id}")
            page.get_by_test_id("reset-banner").wait_for()
            goal = farthest_reachable(url, run_id)
            if goal is not None:
                page.get_by_test_id("query-goal").select_option(str(goal))
                page.get_by_test_id("plan-button").click()
                page.get_by_test_id("plan-path").wait_for()
            page.wait_for_timeout(500)  # let the throttled refresh settle
            page.evaluate("window.scrollTo(0, 0)")
            bottom = page.get_by_test_id("resets-card").evaluate("el => el.getBoundingClientRect().bottom + window.scrollY")
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out), full_page=True, clip={"x": 0, "y": 0, "width": 1440, "height": bottom + 10})
    print(f"wrote {args.out} ({distinct_colours(args.out)} colours) from run {run_id}")


if __name__ == "__main__":
    main()
