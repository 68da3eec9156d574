"""A quick run on two elements through the served kitchen, against the same run in process →
results/robot_quick.json.

    .venv/bin/python bench/robot_quick.py [--seeds 0,1,2] [--workers 2]

Each seed practises through the served kitchen. `dbap robot serve --sim kitchen` runs in a process of
its own, on loopback. `dbap practice --robot kitchen --auto-setup` runs the README's two-element
command, the adoption suite's `iql_practice` unit:

    quick preset, slider and cabinet, a reset every 10 episodes, 200 episodes, 4 evaluation passes

The evaluation start states come from the setup flow, acknowledged automatically, and the simulated
robot arranges them. The in-process side is that suite's unit of the same seed, which shares the
pretrained policy: results/adoption/units/quick-iql_practice-seedS.json. Run it first with
`dbap reproduce adoption --seeds 3 --methods iql_practice,iql_offline`.

The comparison has two parts:
- success after 200 episodes, per seed and pooled over the seeds' 16 outcomes each, with a 95 %
  Wilson interval;
- robot − in process, task by task (`app.reproduce.report.paired_difference`).

The tasks pair up by start state and pass, but not by reset noise: a robot run evaluates on its one
robot, so its start states' noise comes from the robot's stream (docs/design.md, "Practising a robot
behind a network").
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from app.reproduce.provenance import code_commit, made_at
from app.reproduce.report import paired_difference, pooled_success

sys.path.insert(0, str(Path(__file__).resolve().parent))
from served import DBAP, ROBOT_TOKEN, ROOT, served_robot  # noqa: E402

OUT = ROOT / "results" / "robot_quick.json"
UNITS = ROOT / "results" / "adoption" / "units"
PRACTICE = ["--elements", "slider,cabinet", "--reset-every", "10", "--episodes", "200", "--preset", "quick",
            "--eval-trials", "4"]


def robot_run(seed: int, out: Path) -> dict[str, Any]:
    """One seed's practice through its own served kitchen; its final evaluation's outcomes as a unit's."""
    with served_robot("--sim", "kitchen", "--elements", "slider,cabinet") as address:
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
               "DBAP_ROBOTS": json.dumps({"kitchen": {"address": address, "token": ROBOT_TOKEN}})}
        summary = json.loads(subprocess.run(
            [*DBAP, "practice", *PRACTICE, "--seed", str(seed), "--robot", "kitchen", "--auto-setup",
             "--out", str(out), "--json"], cwd=ROOT, env=env, check=True, capture_output=True, text=True).stdout)
    evaluations = [json.loads(line) for line in (out / "evaluations.jsonl").read_text().splitlines()]
    tasks = evaluations[-1]["tasks"]
    return {"seed": seed, "episode": evaluations[-1]["episode"], "success_rate": summary["success_rate"],
            "path_length": summary["path_length"], "curve": {e["episode"]: e["success_rate"] for e in evaluations},
            "outcomes": {"successes": sum(t["success"] for t in tasks), "tasks": len(tasks),
                         "per_task": [int(t["success"]) for t in tasks]}}


def in_process(seed: int) -> dict[str, Any]:
    unit = json.loads((UNITS / f"quick-iql_practice-seed{seed}.json").read_text())
    evaluations = unit["curves"]["evaluations"]
    return {"seed": seed, "commit": unit["commit"], "success_rate": unit["metrics"]["success_rate"],
            "path_length": unit["metrics"]["path_length"], "outcomes": unit["outcomes"],
            "curve": {episode: success for episode, success, _ in evaluations}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated seeds")
    parser.add_argument("--workers", type=int, default=2, help="seeds practised at once (one core each)")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    local = [in_process(seed) for seed in seeds]  # first: a missing unit fails before an hour is spent
    with tempfile.TemporaryDirectory(prefix="dbap-robot-quick-") as tmp, ThreadPoolExecutor(args.workers) as pool:
        robot = list(pool.map(lambda seed: robot_run(seed, Path(tmp) / f"seed{seed}"), seeds))
    document = {
        "commit": code_commit(), "made_at": made_at(),
        "command": " ".join(["python bench/robot_quick.py", *sys.argv[1:]]),
        "run": "dbap practice " + " ".join(PRACTICE) + " --seed S --robot kitchen --auto-setup",
        "robot": {"per_seed": robot, "pooled": pooled_success(robot)},
        "in_process": {"per_seed": local, "pooled": pooled_success(local)},
        "robot_minus_in_process": paired_difference(robot, local),
    }
    OUT.write_text(json.dumps(document, indent=2) + "\n")
    print(f"{'seed':>4} {'robot':>7} {'path':>5} {'in process':>11} {'path':>5}")
    for r, l in zip(robot, local):
        print(f"{r['seed']:>4} {r['success_rate']:7.2f} {r['path_length']:5.2f} {l['success_rate']:11.2f} "
              f"{l['path_length']:5.2f}")
    for side in ("robot", "in_process"):
        print(f"{side}: {document[side]['pooled']}")
    print(f"robot − in process: {document['robot_minus_in_process']}")
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
