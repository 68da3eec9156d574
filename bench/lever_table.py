"""The lever screen's table: the arms of `bench/real3_levers.py --final-passes N` (one seed each) read
from their log.jsonl and written as one results/screens JSON, stamped with the commit that ran them.

Per arm: the evaluation after pretraining and at each practice evaluation (success, path, first-try
success), the skill checks before and after, and the final policy's N passes with a mean and with a
sampled retry. Paired (app.reproduce.report.paired_difference over the N × 2^k outcomes in task order):
sampled − mean retry within each arm, and each arm − its reference (the same tasks, another policy): the
first arm, or the arm named after `@` (arms of several seeds in one file, each against its own seed's;
an arm named after itself is a reference alone, not compared with the first).

    python bench/lever_table.py --commit SHA --out results/screens/levers_seed2.json \\
        iql=var/exp/base-s2 iql_layer_norm=var/exp/ln-s2
    python bench/lever_table.py --commit SHA --out results/screens/anchor_seeds01.json \\
        iql_s0=var/exp/base-s0 anchor1_s0=var/exp/anc1-s0@iql_s0 \\
        iql_s1=var/exp/base-s1@iql_s1 anchor1_s1=var/exp/anc1-s1@iql_s1
"""
from __future__ import annotations

import argparse
import json
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from app.reproduce.report import paired_difference


def read_arm(folder: Path) -> dict[str, Any]:
    """What one arm's log holds, by kind of record."""
    records = [json.loads(line) for line in (folder / "log.jsonl").read_text().splitlines() if line.strip()]
    evaluations = [{k: r[k] for k in ("eval", "success", "path", "first_try", "first_tries", "fails")}
                   for r in records if "eval" in r]
    skills = {r["skills"]: {"home": float(np.mean(list(r["home"].values()))),
                            "handoff": float(np.mean([v for v in r["handoff"].values() if v is not None]))}
              for r in records if "skills" in r}
    final = next(r["final"] for r in records if "final" in r)
    return {"evaluations": evaluations, "skills": skills, "final": final,
            "practice_reached": next((r["reached"] for r in reversed(records) if "reached" in r), None)}


def outcomes(arm: dict[str, Any], retry: str) -> list[dict[str, Any]]:
    return [{"outcomes": {"per_task": arm["final"][retry]["outcomes"]}}]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("arms", nargs="+", help="NAME=FOLDER[@REFERENCE]; without @, the first arm is the reference; "
                                                     "@NAME itself: a reference alone")
    parser.add_argument("--commit", required=True, help="the commit the arms ran on")
    parser.add_argument("--command", default="", help="the command that made each arm")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    specs = [a.split("=", 1) for a in args.arms]
    if any(len(spec) != 2 for spec in specs):
        parser.error("arms: each is NAME=FOLDER[@REFERENCE]")
    first = specs[0][0]
    references = {name: (folder.split("@", 1) + [first])[1] for name, folder in specs}
    arms = {name: read_arm(Path(folder.split("@", 1)[0])) for name, folder in specs}
    if unknown := {ref for ref in references.values() if ref not in arms}:
        parser.error(f"arms: no arm named {', '.join(sorted(unknown))} to compare with")
    for name, arm in arms.items():
        arm["sampled_minus_mean_retry"] = paired_difference(outcomes(arm, "sampled"), outcomes(arm, "mean"))
        reference = references[name]
        if name != reference:
            arm["reference"] = reference
            arm["minus_reference"] = {retry: paired_difference(outcomes(arm, retry), outcomes(arms[reference], retry))
                                      for retry in ("mean", "sampled")}
    document = {"experiment": "lever screen: " + ", ".join(arms), "command": args.command, "commit": args.commit,
                "made_at": datetime.now(timezone.utc).isoformat(timespec="seconds"), "reference": first,
                "arms": arms}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(document, indent=1) + "\n")
    for name, arm in arms.items():
        print(name, {retry: (round(arm["final"][retry]["success"], 3), round(arm["final"][retry]["path"], 3))
                     for retry in ("mean", "sampled")}, "sampled - mean:", arm["sampled_minus_mean_retry"])


if __name__ == "__main__":
    main()
