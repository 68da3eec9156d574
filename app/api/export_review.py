"""What a reviewer of an exported run needs beside its records (app/api/run_export.py): every episode's
trajectory (the replay data), the goal states' labels, the configuration with the preset's values
filled in, and a README saying what each file holds and in which units; and the zip's file name.
"""
from __future__ import annotations

import json
import re
import zipfile
from collections.abc import Iterable
from dataclasses import asdict
from typing import Any

from sqlalchemy.orm import Session

from app.api.public import config_public, stored_trajectory, trajectory_public
from core.config import RunConfig
from core.presets import PRESETS
from storage.models import Episode, Run

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")

README = """\
# dbap run {run_id}{name}

Exported from the dbap practice supervisor. JSON files are UTF-8; .jsonl files hold one JSON object
a line, in practice order (episode 1 first). Times are ISO 8601 in UTC; durations in seconds.
Goal states are integers: bit i is element i of `config.json`'s `elements` (1 = open, 0 = closed, the
reset position); `goal_states.json` gives each its label.

| file | what it holds |
| --- | --- |
| config.json | the run's configuration as submitted (null: "the preset's value"; `dataset`: the file's path in the server's datasets folder) |
| resolved_config.json | `run`: the configuration with its defaults; `practice`: what the practice loop ran with (the preset's values filled in: episodes, reset_every, pretrain_steps (updates), batch_size, max_episode_steps (steps of 0.08 s), arm_home, ...); `preset`: every value of the named preset (network sizes, learning rates, demo_toggles, ...) |
| summary.json | the run as the API shows it (status, episodes, human_resets, success_rate in [0, 1], path_length in sub-goals, elapsed_s without pauses) with `pretrain` (updates, losses, wall_s) and the final `summary` |
| goal_states.json | every goal state: `id` and `label` (e.g. "slider open · cabinet closed") |
| episodes.jsonl | per episode: index (1-based), commanded_goal, start_state, end_state (goal-state ids), reached, ret (the episode's summed reward), steps (environment steps of 0.08 s), entropy (bits, of the goal density after it; the maximum is log2 of the number of goal states), density (visits per goal state), human_resets (by then), env_steps, updates (gradient updates by then), wall_s (seconds), flagged and note (the operator's) |
| trajectories.jsonl | per episode that kept one (the replay data): episode, commanded_goal, elements, stride (environment steps between frames), step_s (seconds per environment step), arm_qpos (per frame: the arm's 7 joint angles in radians and 2 finger positions in metres), element_qpos (per frame: each element's joint position, radians for hinges and metres for slides, in the order of `elements`) |
| evaluations.jsonl | per long-horizon evaluation: episode (after which), success_rate in [0, 1], path_length (mean sub-goals), tasks (start, goal, success, path: goal states visited, subgoals commanded, path_length) |
| resets.jsonl | every human reset and setup, oldest first: kind ("reset", or "setup": an evaluation task's start state set by hand on a robot, with target_state, target_label and the robot's reading when asked), number, episode (after which), episodes_since_last, reason, status, requested_at, acknowledged_at, acknowledged_by ("auto" for an auto-reset or auto-setup run), waited_s (request to acknowledgement) |
| faults.jsonl | a robot run's faults, oldest first: episode (practice episodes done), reason, restarted (a new session of the robot: a human reset followed), aborted_episode and aborted_steps (the episode it cost, kept out of the replay buffer and the density; the next episode took its index), started_at, resolved_at |
| graph.json | the task graph: nodes (id, label) and edges (source, target, demo_count, practice_count, in_graph: used by the planner, p_hat: posterior success of practice commands along it) |
| density.json | the goal density's entropy (bits) after every episode, its maximum (max_entropy, bits) and the latest density (visits per goal state) |
| checkpoint/ | only when asked for: the latest checkpoint's files (policy, replay buffer, loop state; torch and numpy files) |
"""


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
    """README.md, resolved_config.json, goal_states.json (`labels`: the graph's nodes) and
    trajectories.jsonl (of `episodes`, read a page at a time) into `archive`."""
    config = RunConfig.model_validate(config_public(session, run))
    archive.writestr("README.md", README.format(run_id=run.id, name=f" · {run.name}" if run.name else ""))
    archive.writestr("resolved_config.json", json.dumps(resolved_config(config), indent=2))
    archive.writestr("goal_states.json", json.dumps(labels, indent=2))
    with archive.open("trajectories.jsonl", "w") as out:
        for episode in episodes:
            trajectory = stored_trajectory(session, episode)
            if trajectory is not None:
                line = {"episode": episode.index,
                        **trajectory_public(config.elements, episode, trajectory).model_dump(mode="json")}
                out.write(json.dumps(line).encode() + b"\n")
