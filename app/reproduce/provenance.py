"""Which code made a result, and whether the learning code has changed since (`dbap reproduce --check`).

Every SUITE.json carries `commit` (the git commit of the code that wrote it, with "-dirty" when
tracked Python files had uncommitted changes), `unit_commits` (the commits its units ran on: a resumed
suite reuses units that older code made) and `made_at` (ISO 8601, UTC). A result is *stale* when a
commit touching the learning code (LEARNING_CODE) is not an ancestor of one of those commits: the
numbers describe a learner that no longer exists. git answers that question (`merge-base
--is-ancestor`), so branches and merges are handled as git sees them, not by dates.
"""
from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Literal

REPO_ROOT = Path(__file__).resolve().parents[2]
# What a practice result depends on: the algorithm, the simulator and demonstrator, and the wiring of a
# run from its config (presets live in core/).
LEARNING_CODE = ("core", "sim", "app/assembly.py")
UNKNOWN = "unknown"
DIRTY = "-dirty"

Status = Literal["current", "stale", "unknown"]


class GitUnavailable(RuntimeError):
    """The code is not in a git checkout (or git is missing): commits cannot be told."""


def _git(*args: str, root: Path = REPO_ROOT) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise GitUnavailable(f"git failed in {root}: {e}") from e


def code_commit(root: Path = REPO_ROOT) -> str:
    """HEAD of the checkout the code runs from, "-dirty" appended when a tracked .py file differs from
    it; "unknown" outside a git checkout (an installed wheel)."""
    try:
        head = _git("rev-parse", "HEAD", root=root)
        if head.returncode != 0:
            return UNKNOWN
        changed = _git("status", "--porcelain", "--untracked-files=no", "--", "*.py", root=root)
    except GitUnavailable:
        return UNKNOWN
    return head.stdout.strip() + (DIRTY if changed.stdout.strip() else "")


def made_at() -> str:
    """Now, ISO 8601 in UTC to the second."""
    return datetime.now(UTC).replace(microsecond=0).isoformat()


def learning_code_commit(root: Path = REPO_ROOT) -> str:
    """The newest commit that touched LEARNING_CODE (GitUnavailable outside a git checkout)."""
    out = _git("log", "-1", "--format=%H", "--", *LEARNING_CODE, root=root)
    if out.returncode != 0 or not out.stdout.strip():
        raise GitUnavailable(f"no git history for {', '.join(LEARNING_CODE)} in {root}: {out.stderr.strip()}")
    return out.stdout.strip()


@dataclass(frozen=True)
class ResultAge:
    path: Path
    status: Status
    commits: tuple[str, ...]  # the file's commit and its units' ("-dirty" kept), empty when it has none
    reason: str


def result_commits(document: dict) -> tuple[str, ...]:
    """Every commit a SUITE.json names: its own and its units'."""
    commits = [document["commit"]] if isinstance(document.get("commit"), str) else []
    commits += [c for c in document.get("unit_commits", {}) if isinstance(c, str)]
    return tuple(dict.fromkeys(commits))


def commit_status(commit: str, learning: str, root: Path = REPO_ROOT) -> tuple[Status, str]:
    """Whether one commit (a file's or a unit's, "-dirty" allowed) was made at or after the commit
    `learning`, and why not."""
    base = commit.removesuffix(DIRTY)
    if base == UNKNOWN:
        return "unknown", "made outside a git checkout"
    ancestor = _git("merge-base", "--is-ancestor", learning, base, root=root)
    if ancestor.returncode == 1:
        return "stale", f"{base[:12]} predates the learning code's {learning[:12]}"
    if ancestor.returncode != 0:
        return "unknown", f"commit {base[:12]} is not in this repository"
    return "current", "made at or after the learning code's last commit"


def check_result(path: Path, learning: str, root: Path = REPO_ROOT) -> ResultAge:
    """Is one result file made by code at or after the commit `learning`?"""
    try:
        document = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        return ResultAge(path, "unknown", (), f"unreadable: {e}")
    commits = result_commits(document) if isinstance(document, dict) else ()
    if not commits:
        return ResultAge(path, "unknown", (), "no commit recorded")
    for commit in commits:
        status, reason = commit_status(commit, learning, root)
        if status != "current":
            return ResultAge(path, status, commits, reason)
    return ResultAge(path, "current", commits, "made at or after the learning code's last commit")


SCREENS = "screens"  # results/screens: one-off lever screens and probes, beside the suites' tables


def check_results(out: Path, root: Path = REPO_ROOT) -> list[ResultAge]:
    """The age of every out/*.json and out/screens/*.json against the learning code's last commit."""
    learning = learning_code_commit(root)
    files = sorted(Path(out).glob("*.json")) + sorted((Path(out) / SCREENS).glob("*.json"))
    return [check_result(p, learning, root) for p in files]
