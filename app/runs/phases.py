"""What a run is doing now, for the operator: its phase, how far the phase has come, how long the
run has taken and about how long the phase has left.

The worker reports its loop's stages over the pipe (app/runs/messages.py Progress: "demos", "pretrain",
"offline", "evaluate"); the recorder stores them as phases in `Run.progress` with the time the phase
began, and episodes keep the "practising" phase up to date. The status says the rest (queued,
waiting for a reset, paused, stopping, and the final statuses).

Pauses are kept in `Run.progress` too (`paused_s`: seconds paused so far, `paused_at`: while
paused), written in the same UPDATE as the status change, so the elapsed time and a phase's pace
leave them out; so is how long the demos and the pretraining took (`took`, pauses left out), which
the new-run form's cost estimate reads back from finished runs. These outlive the phase (and the
run's end), unlike the rest of the progress."""
from __future__ import annotations

import statistics
from datetime import datetime
from typing import Any

from storage.models import FINAL_STATUSES, Run, utcnow

KEPT_KEYS = ("paused_s", "paused_at", "took")
TIMED_PHASES = ("demos", "pretraining")  # whose durations are kept: a preset's fixed cost before practice
PHASES = ("queued", "starting", "demos", "pretraining", "practising", "evaluating", "waiting_for_reset", "paused",
          "stopping", *FINAL_STATUSES)
STAGE_PHASE = {"demos": "demos", "pretrain": "pretraining", "offline": "pretraining", "evaluate": "evaluating"}


def progress_fields(previous: dict[str, Any] | None, phase: str, done: int, total: int,
                    now: datetime | None = None) -> dict[str, Any]:
    """`Run.progress` for `phase` at `done` of `total`: a phase that goes on keeps the time and count
    it began at (its pace gives the estimate), a new one begins now."""
    now = now or utcnow()
    if previous and previous.get("phase") == phase and "since" in previous:
        since, done_since = previous["since"], previous["done_since"]
        paused_since = previous.get("paused_since", 0.0)
        kept = progress_kept(previous)
    else:
        since, done_since, paused_since = now.isoformat(), done, paused_seconds(previous, now)
        kept = progress_kept(with_took(previous, now))
    return {"phase": phase, "done": int(done), "total": int(total), "since": since, "done_since": done_since,
            "paused_since": paused_since, **kept}


def with_took(progress: dict[str, Any] | None, now: datetime) -> dict[str, Any] | None:
    """`progress` with how long its phase took, pauses left out, if it is a timed phase that ran to
    its end (`took[phase]`: {s, done})."""
    if not progress or progress.get("phase") not in TIMED_PHASES or "since" not in progress:
        return progress
    if progress["done"] < progress["total"]:
        return progress
    spent = (now - datetime.fromisoformat(progress["since"])).total_seconds() - (
        paused_seconds(progress, now) - progress.get("paused_since", 0.0))
    took = {**progress.get("took", {}), progress["phase"]: {"s": round(max(0.0, spent), 3), "done": progress["done"]}}
    return {**progress, "took": took}


def paused_seconds(progress: dict[str, Any] | None, now: datetime) -> float:
    """Seconds the run has been paused up to `now`, the pause under way included."""
    p = progress or {}
    ongoing = (now - datetime.fromisoformat(p["paused_at"])).total_seconds() if p.get("paused_at") else 0.0
    return float(p.get("paused_s", 0.0)) + max(0.0, ongoing)


def with_pause(progress: dict[str, Any] | None, paused: bool, now: datetime | None = None) -> dict[str, Any]:
    """`progress` as a pause begins now (`paused`) or ends now: the time paused so far is kept."""
    now = now or utcnow()
    fields = {k: v for k, v in (progress or {}).items() if k != "paused_at"}
    fields["paused_s"] = paused_seconds(progress, now)
    if paused:
        fields["paused_at"] = now.isoformat()
    return fields


def progress_kept(progress: dict[str, Any] | None) -> dict[str, Any]:
    """What of `progress` outlives its phase (a rebuilt loop, a new phase): its pauses and the timed
    phases' durations."""
    return {k: progress[k] for k in KEPT_KEYS if progress and k in progress}


def ended_progress(progress: dict[str, Any] | None, now: datetime | None = None) -> dict[str, Any] | None:
    """A run's progress once it ended: the time it spent paused (a pause under way ends now) and how
    long its timed phases took."""
    now = now or utcnow()
    paused = paused_seconds(progress, now)
    kept = {"paused_s": paused} if paused else {}
    took = (with_took(progress, now) or {}).get("took")
    return {**kept, **({"took": took} if took else {})} or None


def measured_costs(runs: list[Run], per_preset: int = 5) -> dict[str, dict[str, Any]]:
    """Per preset, the median seconds its demos and its pretraining took on this machine, over the
    newest `per_preset` finished runs that ran each phase to its end (`runs`: newest first); runs
    that found play or a pretrained policy in the cache did not run that phase and do not count."""
    found: dict[str, dict[str, list[tuple[int, float]]]] = {}
    for run in runs:
        took = (run.progress or {}).get("took", {})
        preset = (run.config or {}).get("preset")
        for phase in TIMED_PHASES:
            if phase in took and preset:
                times = found.setdefault(preset, {}).setdefault(phase, [])
                if len(times) < per_preset:
                    times.append((run.id, float(took[phase]["s"])))
    return {preset: {f"{phase}_s": statistics.median(s for _, s in times) for phase, times in phases.items()}
            | {"runs": sorted({run_id for times in phases.values() for run_id, _ in times})}
            for preset, phases in found.items()}


def phase_of(run: Run) -> str:
    """The run's phase: its final status, or what its worker does now (see the module's docstring)."""
    if run.status in FINAL_STATUSES:
        return run.status
    if run.stop_requested:
        return "stopping"
    if run.status != "running":
        return run.status  # queued, waiting_for_reset, paused
    phase = (run.progress or {}).get("phase")
    return phase or ("practising" if run.episodes else "starting")


def timing(run: Run, now: datetime | None = None) -> dict[str, Any]:
    """phase, phase_progress ({done, total, phase} or None; paused or waiting, the phase it was in),
    elapsed_s (since the run started, to its end, its pauses left out) and eta_s (seconds the current
    phase has left at the pace it has gone since it began, pauses left out; None when there is no
    pace yet or the run is not moving)."""
    now = now or utcnow()
    phase = phase_of(run)
    started, end = run.started_at, run.finished_at or now
    stored = run.progress or {}
    paused = paused_seconds(stored, end)
    elapsed = (end - started).total_seconds() - paused if started else None
    progress = stored if run.status not in FINAL_STATUSES and "phase" in stored else None
    eta = None
    if progress and phase == progress["phase"] and "since" in progress:
        moved = progress["done"] - progress["done_since"]
        spent = (now - datetime.fromisoformat(progress["since"])).total_seconds() - (
            paused - progress.get("paused_since", 0.0))
        if moved > 0 and spent > 0:
            eta = max(0.0, (progress["total"] - progress["done"]) * spent / moved)
    shown = {"done": progress["done"], "total": progress["total"], "phase": progress["phase"]} if progress else None
    return {"phase": phase, "elapsed_s": None if elapsed is None else max(0.0, elapsed), "eta_s": eta,
            "phase_progress": shown}
