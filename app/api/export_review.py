"""What a reviewer of an exported run needs beside its records (app/api/run_export.py): every episode's
trajectory (the replay data), the goal states' labels, the configuration with the preset's values
filled in, and a README saying what each file holds and in which units, generated from the files the
zip holds and the models their records are written from; and the zip's file name.
"""
from __future__ import annotations

import json
import re
import zipfile
from collections.abc import Iterable
from dataclasses import asdict
from typing import Any

from pydantic import BaseModel
from sqlalchemy.orm import Session

from app.api.public import config_public, stored_trajectory, trajectory_public
from app.api.schemas import (DensityPublic, EpisodePublic, EvaluationPublic, GraphNode, GraphPublic, ResetPublic,
                             RobotFaultPublic, TrajectoryPublic)
from core.config import RunConfig
from core.presets import PRESETS
from storage.models import Episode, Run

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")

README_HEAD = """\
# dbap run {run_id}{name}

Exported from the dbap practice supervisor. JSON files are UTF-8; .jsonl files hold one JSON object
a line, in practice order (episode 1 first). Times are ISO 8601 in UTC; durations in seconds.
Goal states are integers: bit i is element i of config.json's elements (1 = open, 0 = closed, the
reset position); goal_states.json gives each its label.

| file | what it holds |
| --- | --- |
"""
STEP = "environment steps of 0.08 s"
# Per file of the export: what one record is, the model whose fields each record has (the README
# lists exactly those fields, so it cannot name one the file lacks), and units or meanings to add
# to a field beyond its model's description.
RECORDS: dict[str, tuple[str, type[BaseModel] | None, dict[str, str]]] = {
    "config.json": ("the run's configuration as submitted (null: \"the preset's value\"; dataset: the file's path "
                    "in the server's datasets folder)", None, {}),
    "resolved_config.json": ("run: the configuration with its defaults; practice: what the practice loop ran with "
                             "(the preset's values filled in: episodes, reset_every, pretrain_steps (updates), "
                             f"batch_size, max_episode_steps ({STEP}), arm_home, ...); preset: every value of the "
                             "named preset (network sizes, learning rates, demo_toggles, ...)", None, {}),
    "summary.json": ("the run as the API shows it (status, episodes, human_resets, success_rate in [0, 1], path_length "
                     "in sub-goals, elapsed_s without pauses) with pretrain (updates, losses, wall_s) and the final "
                     "summary", None, {}),
    "goal_states.json": ("every goal state", GraphNode, {"label": 'e.g. "slider open · cabinet closed"'}),
    "episodes.jsonl": ("per episode", EpisodePublic, {
        "commanded_goal": "goal-state id", "start_state": "goal-state id", "end_state": "goal-state id",
        "ret": "the episode's summed reward", "steps": STEP, "entropy": "bits, of the goal density after it; the "
        "maximum is log2 of the number of goal states", "human_resets": "by then", "env_steps": "by then",
        "updates": "gradient updates by then", "wall_s": "seconds of practice by then",
        "created_at": "when it was stored", "flagged": "by an operator", "note": "an operator's"}),
    "trajectories.jsonl": ("per episode that kept one (the replay data)", TrajectoryPublic, {
        "episode": "the episode's index", "stride": "environment steps between frames",
        "step_s": "seconds per environment step",
        "arm_qpos": "per frame: the arm's 7 joint angles in radians and 2 finger positions in metres",
        "element_qpos": "per frame: each element's joint position, radians for hinges and metres for slides, in the "
                        "order of elements"}),
    "evaluations.jsonl": ("per long-horizon evaluation", EvaluationPublic, {
        "episode": "practice episodes done before it", "success_rate": "in [0, 1]",
        "path_length": "mean sub-goals commanded", "tasks": "per task: start, goal, success, path (goal states "
        "visited), subgoals (commanded), path_length"}),
    "resets.jsonl": ("every human reset and setup, oldest first", ResetPublic, {
        "kind": '"reset", or "setup": an evaluation task\'s start state set by hand on a robot',
        "episode": "practice episodes done when asked", "acknowledged_by": '"auto" for an auto-reset or auto-setup run',
        "waited_s": "request to acknowledgement"}),
    "faults.jsonl": ("a robot run's faults, oldest first", RobotFaultPublic, {}),
    "graph.json": ("the task graph", GraphPublic, {
        "nodes": "id and label of every goal state", "edges": "source, target, demo_count, practice_count, in_graph "
        "(used by the planner), p_hat (posterior success of practice commands along it)"}),
    "density.json": ("the goal density's entropy curve", DensityPublic, {}),
}
EXTRA_FIELDS = {"trajectories.jsonl": ("episode",)}  # written beside the model's fields
CHECKPOINT_ROW = ("| checkpoint/ | only when asked for: the latest checkpoint's files (policy, replay buffer, loop "
                  "state; torch and numpy files) |\n")


def fields_of(name: str) -> list[str]:
    """The fields each record of export file `name` has (empty: described in prose)."""
    _, model, _ = RECORDS[name]
    return [*EXTRA_FIELDS.get(name, ()), *(model.model_fields if model else ())]


def _field(name: str, field: str, notes: dict[str, str], model: type[BaseModel] | None) -> str:
    info = model.model_fields.get(field) if model else None
    note = notes.get(field) or (info.description.replace("`", "") if info is not None and info.description else None)
    return f"`{field}` ({note})" if note else f"`{field}`"


def readme(run: Run, files: list[str]) -> str:
    """The export's README: a row for each of `files` (what the zip holds), listing every field its
    records have, from the models the files are written from."""
    rows = []
    for name in files:
        what, model, notes = RECORDS[name]
        listed = ", ".join(_field(name, f, notes, model) for f in fields_of(name))
        rows.append(f"| {name} | {what}{': ' + listed if listed else ''} |\n")
    head = README_HEAD.format(run_id=run.id, name=f" · {run.name}" if run.name else "")
    return head + "".join(rows) + CHECKPOINT_ROW


def export_name(run: Run) -> str:
    """The zip's file name: the run's id, and its name in characters every file system takes."""
    slug = _UNSAFE.sub("-", run.name or "").strip("-._")[:60]
    return f"dbap-run-{run.id}{f'-{slug}' if slug else ''}.zip"


def resolved_config(config: RunConfig) -> dict[str, Any]:
    """The configuration with the preset's values filled in: what the run actually ran with."""
    preset = PRESETS[config.preset]
    return {"run": config.model_dump(mode="json"), "practice": asdict(preset.practice_settings(config)),
            "preset": asdict(preset)}


def write_review_files(archive: zipfile.ZipFile, session: Session, run: Run, labels: list[dict[str, Any]],
                       episodes: Iterable[Episode]) -> None:
    """resolved_config.json, goal_states.json (`labels`: the graph's nodes) and trajectories.jsonl
    (of `episodes`, read a page at a time) into `archive` (README.md comes last, `readme`)."""
    config = RunConfig.model_validate(config_public(session, run))
    archive.writestr("resolved_config.json", json.dumps(resolved_config(config), indent=2))
    archive.writestr("goal_states.json", json.dumps(labels, indent=2))
    with archive.open("trajectories.jsonl", "w") as out:
        for episode in episodes:
            trajectory = stored_trajectory(session, episode)
            if trajectory is not None:
                line = {"episode": episode.index,
                        **trajectory_public(config.elements, episode, trajectory).model_dump(mode="json")}
                out.write(json.dumps(line).encode() + b"\n")
