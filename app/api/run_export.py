"""A run's export: one zip an operator downloads (GET /api/runs/{id}/export) with everything the
server recorded about the run, as the API shows it, and on request its latest checkpoint.

    README.md           what each file holds, field by field, and its units (app/api/export_review.py)
    config.json         the RunConfig as submitted (its dataset relative to the datasets folder)
    resolved_config.json  the configuration with the preset's values filled in
    summary.json        the run (status, figures, pending reset) with its pretraining and final summary
    episodes.jsonl      every practice episode, one JSON object a line (flag and note included)
    trajectories.jsonl  every episode's replay frames (the arm's and the elements' joint positions)
    goal_states.json    every goal state's id and label
    evaluations.jsonl   every long-horizon evaluation with its tasks
    resets.jsonl        every human reset and setup, oldest first
    faults.jsonl        every time the run's robot stopped answering, oldest first (a robot run)
    graph.json          the task graph (nodes and counted edges)
    density.json        the goal density's entropy curve and the latest density
    checkpoint/NAME/…   with ?checkpoint=true: the latest checkpoint's files (policy, replay, state)

The zip is written to a temporary file that the response then streams: rows are read a page at a
time, in one transaction whose session is closed before the checkpoint files are copied in (in
chunks, zipfile.write) and before the first byte is sent, so no part is ever held in memory whole
and a client that reads slowly holds no database connection.
"""
from __future__ import annotations

import json
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from pydantic import BaseModel
from sqlalchemy.orm import Session

from app.api.export_review import readme, write_review_files
from app.api.public import config_public, reset_public, run_public
from app.api.schemas import DensityPublic, EpisodePublic, EvaluationPublic, GraphPublic, RobotFaultPublic
from storage import faults, records, resets
from storage.models import Run

PAGE = 1000  # rows read at a time


def _pages(fetch: Callable[[int, int], tuple[list[Any], int]]) -> Iterator[Any]:
    offset = 0
    while True:
        rows, total = fetch(offset, PAGE)
        yield from rows
        offset += len(rows)
        if not rows or offset >= total:
            return


def _write_json(archive: zipfile.ZipFile, name: str, data: Any) -> None:
    archive.writestr(name, json.dumps(data, indent=2))


def _write_lines(archive: zipfile.ZipFile, name: str, models: Iterable[BaseModel]) -> None:
    with archive.open(name, "w") as out:
        for model in models:
            out.write(model.model_dump_json().encode() + b"\n")


def write_records(session: Session, run: Run, graph: GraphPublic, density: DensityPublic, out: IO[bytes]) -> None:
    """The run's recorded history as a zip into `out`: everything but the checkpoint, read in the
    session's one transaction (so the files agree with each other)."""
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as archive:
        _write_json(archive, "config.json", config_public(session, run))
        _write_json(archive, "summary.json", {**run_public(session, run).model_dump(mode="json"),
                                              "pretrain": run.pretrain, "summary": run.summary})
        episodes = lambda: _pages(  # noqa: E731 (read twice, a page at a time)
            lambda offset, limit: records.list_episodes(session, run.id, offset=offset, limit=limit))
        _write_lines(archive, "episodes.jsonl", (EpisodePublic.model_validate(e) for e in episodes()))
        write_review_files(archive, session, run, [node.model_dump() for node in graph.nodes], episodes())
        _write_lines(archive, "evaluations.jsonl", (EvaluationPublic.model_validate(e) for e in _pages(
            lambda offset, limit: records.list_evaluations(session, run.id, offset=offset, limit=limit))))
        _write_lines(archive, "resets.jsonl", reversed([reset_public(r, run) for r in _pages(
            lambda offset, limit: resets.list_resets(session, run_id=run.id, offset=offset, limit=limit))]))
        _write_lines(archive, "faults.jsonl", reversed([RobotFaultPublic.model_validate(f) for f in _pages(
            lambda offset, limit: faults.list_faults(session, run.id, offset=offset, limit=limit))]))
        _write_json(archive, "graph.json", graph.model_dump(mode="json"))
        _write_json(archive, "density.json", density.model_dump(mode="json"))
        archive.writestr("README.md", readme(run, archive.namelist()))  # what was written, field by field


def add_checkpoint(zip_path: Path, checkpoint: Path) -> None:
    """Append a checkpoint directory's files to the zip under checkpoint/NAME/ (no database needed:
    the caller's session is closed by then). FileNotFoundError if the run rotated it away meanwhile."""
    with zipfile.ZipFile(zip_path, "a") as archive:
        for path in sorted(p for p in checkpoint.rglob("*") if p.is_file()):
            archive.write(path, f"checkpoint/{checkpoint.name}/{path.relative_to(checkpoint)}",
                          compress_type=zipfile.ZIP_STORED)  # tensors and arrays: deflate gains little


def export_file(write: Callable[[IO[bytes]], None], directory: Path) -> Path:
    """Run `write` into a new temporary file in `directory`; the caller streams and deletes it
    (a failed write leaves nothing behind)."""
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=directory, prefix=".export-", suffix=".zip", delete=False) as out:
        try:
            write(out)
        except BaseException:
            out.close()
            Path(out.name).unlink(missing_ok=True)
            raise
    return Path(out.name)
