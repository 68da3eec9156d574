"""An episode replayed in the 3D view: the kitchen posed from a stored trajectory
(app/runs/trajectories.py), with play / pause and a scrubber as viser GUI controls.

`EpisodeReplay` is what `PracticeViewer.watch` reads of a live loop (env, task space, graph,
states), so the viewer draws a replay as it draws a run; `ReplayControls` moves it frame by frame:
the scrubber holds the frame shown, playing moves the scrubber on at the episode's own pace.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import viser

from app.runs.trajectories import STEP_S, Trajectory
from app.viz.inputs import bounded
from app.viz.plots import CurveData
from app.viz.remote import Edges
from sim.env import make_env


class EpisodeReplay:
    """A kitchen of the run's elements whose MjData shows one frame of the episode at a time."""

    def __init__(self, elements: Sequence[str], trajectory: Trajectory, commanded_goal: int,
                 edges: list[dict[str, Any]], density: list[int], frame: int = 0, playing: bool = True) -> None:
        self.elements, self.edges, self._goal = list(elements), edges, commanded_goal
        self.env = make_env(self.elements)
        self.task_space = self.env.task_space
        self.trajectory = trajectory
        self.graph = Edges(edges)
        self.density = list(density)
        self.commanded_goal: int | None = commanded_goal
        self.current_state = 0
        self.frame = -1
        self.playing = playing  # whether a tab that opens it starts playing (else paused at `frame`)
        self.show(frame)

    @property
    def n_frames(self) -> int:
        return len(self.trajectory.frames)

    @property
    def frame_s(self) -> float:
        """Simulated seconds between two frames: playing takes as long as the episode did."""
        return self.trajectory.stride * STEP_S

    def show(self, frame: int) -> None:
        """Pose the kitchen at `frame` (clipped to the episode); the goal state follows the elements."""
        frame = min(max(int(frame), 0), self.n_frames - 1)
        scene = self.env.scene
        arm, thetas = self.trajectory.arm[frame], self.trajectory.elements[frame]
        scene.set_qpos(scene.qpos_with(thetas, arm))
        self.current_state = self.task_space.discretize(scene.observe(arm))
        self.frame = frame


@dataclass(frozen=True)
class OfferedReplay:
    """An episode's replay as the tab that asked for it opens it: its label in the tab's run
    picker, the replay (a kitchen of its own), the run it belongs to and that run's curves."""

    key: str
    replay: EpisodeReplay
    run_id: str | None = None
    curves: CurveData | None = None


class ReplayControls:
    """The replay's GUI folder: a play / pause button, the frame scrubber and where it is in time.
    The viewer's update thread calls `tick` every frame it draws while the replay is shown."""

    def __init__(self, gui: viser.GuiApi, key: str, replay: EpisodeReplay, run_id: str | None = None,
                 order: float | None = None) -> None:
        self.key, self.replay, self.run_id = key, replay, None if run_id is None else str(run_id)
        self.playing = replay.playing
        self._next_at = time.monotonic() + replay.frame_s
        last = max(replay.n_frames - 1, 1)  # a slider needs max > min; a 1-frame episode clips to frame 0
        self.folder = gui.add_folder("Episode replay", order=order)  # `order`: where in the panel
        with self.folder:
            self._where = gui.add_markdown(self._where_text())
            self.button = gui.add_button("Pause" if self.playing else "Play", hint="play or pause the episode")
            self.scrubber = gui.add_slider("Frame", min=0, max=last, step=1, initial_value=replay.frame,
                                           hint="the frame shown; drag to move through the episode")
        self.button.on_click(lambda _: self.toggle())
        self.scrubber.on_update(lambda _: self._scrubbed())

    def _where_text(self) -> str:
        r = self.replay
        return (f"**{self.key}**  \nframe {r.frame + 1} / {r.n_frames} · "
                f"{r.frame * r.frame_s:.2f} s of {(r.n_frames - 1) * r.frame_s:.2f} s")

    def _scrubbed(self) -> None:
        """The scrubber moved (the tab, or `tick`): show its frame. A number past the episode is
        clamped to it and anything else keeps the frame shown (app/viz/inputs.py); the scrubber
        is put where the frame taken is."""
        frame = bounded(self.scrubber.value, 0, self.replay.n_frames - 1)
        frame = self.replay.frame if frame is None else int(frame)
        if self.scrubber.value != frame:
            self.scrubber.value = frame  # calls this again, with a value it keeps
            return
        self.replay.show(frame)
        self._where.content = self._where_text()

    def toggle(self) -> None:
        """Play (from the start again once at the end) or pause."""
        self.playing = not self.playing
        if self.playing and self.replay.frame >= self.replay.n_frames - 1:
            self.scrubber.value = 0
        self._next_at = time.monotonic() + self.replay.frame_s
        self.button.label = "Pause" if self.playing else "Play"

    def tick(self, now: float) -> None:
        """Move on one frame when its time has come; pause at the last."""
        if not self.playing or now < self._next_at:
            return
        self._next_at = now + self.replay.frame_s
        if self.replay.frame < self.replay.n_frames - 1:
            self.scrubber.value = self.replay.frame + 1
        else:
            self.playing = False
            self.button.label = "Play"

    def remove(self) -> None:
        self.folder.remove()
