"""A robot run in the 3D view (app/robot: a robot behind `dbap robot serve`): the GUI line that names
the robot, its link and round trip, and, while the run waits for a human to set the scene for an
evaluation task, what to set and what the robot reads. The kitchen is already the robot's (posed from
its observations); these say what the link says beside it.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

LINK_TEXT = {"connected": "link connected", "unreachable": "link **unreachable**", "closed": "link closed"}


def _ms(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}"


def robot_text(robot: dict[str, Any] | None, setup: dict[str, Any] | None, label: Callable[[int], str]) -> str:
    """The robot line (markdown): "**Robot kitchen** (kitchen-sim) · link connected since 14:02:05 UTC ·
    round trip 1.2 / 3.4 ms (p50 / p99)", then the pending setup, if any, with the robot's reading."""
    if robot is None:
        return ""
    state = robot.get("state")
    since = str(robot.get("since") or "")[11:19]
    lines = [f"**Robot {robot.get('name') or robot.get('robot_id') or '?'}** ({robot.get('robot_id') or '?'}"
             f"{', simulated' if robot.get('simulated') else ''}) · {LINK_TEXT.get(state, state or 'no report yet')}"
             f"{f' since {since} UTC' if since else ''} · round trip {_ms(robot.get('rtt_p50_ms'))} / "
             f"{_ms(robot.get('rtt_p99_ms'))} ms (p50 / p99)"]
    if setup is not None:
        reads = robot.get("reads")
        lines.append(f"**Set the scene to: {setup['label']}** — the robot reads "
                     f"{'nothing (no answer)' if reads is None else label(int(reads))}"
                     f"{' ✓' if reads == setup['goal_state'] else ''}")
        if setup.get("reason"):
            lines.append(f"asked again: {setup['reason']}")
    return "  \n".join(lines)


def setup_states(robot: dict[str, Any] | None, setup: dict[str, Any] | None,
                 current: int | None) -> tuple[int | None, int | None] | None:
    """While a setup waits: (the goal state the robot reads, the one to set), drawn as "now" and "goal"
    (the elements to move orange, their ghosts where they go); None when no setup waits."""
    if setup is None:
        return None
    reads = (robot or {}).get("reads")
    return (current if reads is None else int(reads)), int(setup["goal_state"])
