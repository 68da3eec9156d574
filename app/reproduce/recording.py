"""A suite's practice runs go into the same tables as the server's runs (storage/), so they appear in
the run history beside runs started from the UI: the run with its config, every episode, reset,
evaluation, graph edge and checkpoint, written as the loop's events arrive (storage.records is
idempotent on its natural keys, as for the server's job runner).

A unit's result is then read back from the database, whether it ran just now or in an earlier
invocation, so a resumed suite and a fresh one compute their figures from the same rows.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.reproduce.provenance import UNKNOWN, code_commit
from app.runs.messages import Built, LoopState
from app.runs.recorder import store_built, store_event
from app.runs.trajectories import episode_trajectory
from core.events import Event, ResetDue
from core.practice import PracticeLoop
from storage import records, resets
from storage import runs as run_store
from storage.models import utcnow

SUITE_USER = "reproduce"  # who acknowledges a suite run's resets (the simulator resets itself)
ALL = 10**9  # page size that takes every row


class RecordingResetGate:
    """core.interfaces.ResetGate for unattended suite runs: the reset is recorded as requested and
    acknowledged at once by `SUITE_USER`, as an `auto_reset` run of the server records it."""

    def __init__(self, sessions: sessionmaker[Session], run_id: int) -> None:
        self._sessions, self._run_id = sessions, run_id
        self.done = 0

    def wait(self, request: ResetDue) -> bool:
        with self._sessions.begin() as s:
            reset = resets.request_reset(s, self._run_id, self.done + 1, request.episode, request.episodes_since_last,
                                         request.reason)
            resets.acknowledge(s, self._run_id, reset.id, SUITE_USER)
        self.done += 1
        return True


def start_run(sessions: sessionmaker[Session], config: dict[str, Any], work_root: Path) -> tuple[int, str]:
    """A new run row, already running (no queue: the suite's worker owns it); returns (id, work_dir)."""
    with sessions.begin() as s:
        run = run_store.create_run(s, config, work_root)
        run_store.transition(s, run.id, "running", started_at=utcnow())
        return run.id, run.work_dir


def record_built(sessions: sessionmaker[Session], run_id: int, loop: PracticeLoop) -> None:
    with sessions.begin() as s:
        store_built(s, run_id, Built.of(loop))


def record_event(sessions: sessionmaker[Session], run_id: int, loop: PracticeLoop, event: Event) -> None:
    """Store one loop event in the tables the server's job runner fills (app/runs/recorder.py), an
    episode with its replay trajectory."""
    trajectory = episode_trajectory(event, len(loop.task_space.elements))
    with sessions.begin() as s:
        store_event(s, run_id, event, LoopState.of(loop), trajectory)


def end_run(sessions: sessionmaker[Session], run_id: int, error: str | None = None, demos: str | None = None,
            learner: dict[str, Any] | None = None) -> None:
    """Finished (or failed). A server started meanwhile on the same database marks every running run
    `interrupted` (it owns no worker for them); a suite's run was never the server's, so it ends
    as it really ended. `demos` (app.assembly.demo_source) and `learner` (app.reproduce.units.learner_identity)
    go into the summary: what a later suite checks before it reuses the run; so does the commit of the
    code that ran it (app.reproduce.provenance), which a suite resumed from the database reports."""
    with sessions.begin() as s:
        run = run_store.get_run(s, run_id)
        if demos is not None and run.summary is not None:
            run_store.update_run(s, run_id, summary={**run.summary, "demos": demos, "learner": learner,
                                                     "commit": code_commit()})
        run_store.transition(s, run_id, "failed" if error else "finished", finished_at=utcnow(), error=error)


def finished_run_id(session: Session, config: dict[str, Any], demos: str, learner: dict[str, Any] | None,
                    reusable: Callable[[str], bool] = lambda commit: True) -> int | None:
    """The oldest finished run with exactly this config, learned from the same demonstrations by the
    same learner (a unit done before), whose commit is `reusable`, or None. The config alone is not
    enough: a run made before the scripted demonstrator or the preset's learner changed has the same config."""
    finished, _ = run_store.list_runs(session, offset=0, limit=ALL, status="finished")
    matches = [r.id for r in finished if r.config == config and r.summary and r.summary.get("demos") == demos
               and r.summary.get("learner") == learner and reusable(r.summary.get("commit", UNKNOWN))]
    return min(matches) if matches else None


def run_result(session: Session, run_id: int) -> dict[str, Any]:
    """A finished run's figures for SUITE.json (the last evaluation, the loop's summary), the outcomes
    of that evaluation's tasks (successes of how many: the pooled interval of report.aggregate), its
    curves over training (every evaluation; entropy and resets after every episode) and the commit of
    the code that ran it."""
    run = run_store.get_run(session, run_id)
    evaluations, _ = records.list_evaluations(session, run_id, offset=0, limit=ALL)
    episodes, _ = records.list_episodes(session, run_id, offset=0, limit=ALL)
    if not evaluations or not run.summary:
        raise ValueError(f"run {run_id} has no evaluation or summary: it did not finish")
    last = evaluations[-1]
    metrics = {"success_rate": last.success_rate, "path_length": last.path_length,
               "human_resets": float(run.summary["human_resets"])}
    if run.summary["episodes"]:  # entropy of the practice density; an offline method practiced nothing
        metrics["final_entropy"] = float(run.summary["final_entropy"])
    curves = {"evaluations": [[e.episode, e.success_rate, e.path_length] for e in evaluations],
              "entropy": [round(e.entropy, 6) for e in episodes],
              "human_resets": [e.human_resets for e in episodes]}
    # per_task: each task's outcome in evaluation order (passes × 2^k), which pairs two methods' tasks
    outcomes = {"successes": sum(t.success for t in last.tasks), "tasks": len(last.tasks),
                "per_task": [int(t.success) for t in last.tasks]}
    return {"run_id": run_id, "metrics": metrics, "outcomes": outcomes, "curves": curves,
            "wall_s": float(run.summary["wall_s"]), "commit": run.summary.get("commit", UNKNOWN),
            "summary": {k: v for k, v in run.summary.items() if k not in ("wall_s", "commit")}}
