"""One viser client's view: the run (or episode replay) that browser tab shows, its own run picker,
status line, curves and kitchen, drawn through viser's per-client scene and GUI handles
(`ClientHandle.scene`, `ClientHandle.gui`), so two tabs or two operators never steer each other.

`PracticeViewer` (app/viz/viewer.py) keeps the watched runs and makes a `ClientView` for every
client that connects; its update thread calls `frame` on each view when the view's rate says so.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from app.viz.graph_view import COLUMN_WIDTH, TaskGraphView, layout
from app.viz.inputs import bounded
from app.viz.plots import CurveData, PracticeCurves
from app.viz.replay import OfferedReplay, ReplayControls
from app.viz.robot_view import robot_text, setup_states
from app.viz.scene import KitchenScene
from sim.elements import ELEMENTS

NO_RUN = "(no run yet)"
RATE_HZ = (1.0, 60.0)  # the update rates a tab may ask for
ENDED = ("finished", "stopped", "failed", "interrupted")  # a watched run's status once its worker is gone


@dataclass
class ShownRun:
    """A watched run as the views read it: the loop (read-only) and the series its events built.
    An episode replay is one too (its loop is an EpisodeReplay, its status "replay")."""

    run_id: str
    loop: Any  # has .env.model, .env.data, .graph, .task_space (core/practice.py PracticeLoop)
    curves: CurveData
    edges: list[dict[str, Any]]
    density: list[int]
    path: list[int] = field(default_factory=list)
    status: str = "practising"
    version: int = 0  # bumped by every event; a view redraws when it changes
    name: str | None = None  # the operator's name for the run (PATCH /api/runs/{id})
    robot: dict[str, Any] | None = None  # a robot run's link, as last reported (app/robot/remote_env.py)
    setup: dict[str, Any] | None = None  # the setup it waits for: goal_state, label, reason, attempt
    robot_version: int = 0  # bumped by each report and setup; only the robot line and marks redraw
    watched: int = 0  # the viewer's count when it (last) began watching the run: larger is newer

    @property
    def live(self) -> bool:
        """Its worker practises now (not ended, not a replay)."""
        return self.status not in ENDED and self.status != "replay"

    @classmethod
    def of(cls, run_id: str, loop: Any, curves: CurveData | None = None) -> ShownRun:
        n_goals = int(loop.task_space.n_goals)
        return cls(str(run_id), loop, curves or CurveData(n_goals), loop.graph.edges(),
                   [int(x) for x in getattr(loop, "density", np.zeros(n_goals))])

    @property
    def label(self) -> str:
        """How the run picker lists the run: by its id, and its name once it has one."""
        if self.status == "replay":
            return self.run_id
        return f"run {self.run_id}" + (f" · {self.name}" if self.name else "")


def newest_live(runs: dict[str, ShownRun]) -> str | None:
    """The run a tab opened on the plain address shows: the newest live run, else the newest run."""
    ranked = sorted(runs.values(), key=lambda run: (run.live, run.watched))
    return ranked[-1].run_id if ranked else None


def picker_order(runs: dict[str, ShownRun]) -> list[ShownRun]:
    """How a picker lists the runs: the tab's replay, then the live runs, then the ended ones (each
    group in the order they were watched)."""
    return sorted(runs.values(), key=lambda run: (run.status != "replay", not run.live, run.watched))


def target_elements(elements: Sequence[str], current: int | None, goal: int | None) -> list[str]:
    """The elements the commanded goal changes relative to the current goal state (what the robot
    is asked to move; the reward's set M in sim/task_space.py)."""
    if goal is None or current is None:
        return []
    return [e for i, e in enumerate(elements) if ((goal ^ current) >> i) & 1]


class ClientView:
    """What one connected client sees. `runs()` lists the viewer's watched runs (shared, read-only
    here); the view adds its own replay, if it opened one. `wanted` is the run its address asked
    for (`/runs/<id>`): until that run is watched the status line says it has no scene yet, and the
    view shows it as soon as it is. A tab opened on the plain address `follows` the newest live run
    (`newest_live`): it moves on from an ended run to one that starts, until its operator picks a run."""

    def __init__(self, client: viser.ClientHandle, runs: Callable[[], dict[str, ShownRun]], rate_hz: float,
                 ghost: bool, wanted: str | None = None, replay: OfferedReplay | None = None) -> None:
        self.client, self._runs = client, runs
        self.rate_hz, self.ghost, self.wanted = float(rate_hz), ghost, wanted
        self.next_at = time.monotonic()
        self.failures: set[str] = set()  # the kinds of frame failure the viewer has logged for this tab
        self.kitchen: KitchenScene | None = None
        self.graph: TaskGraphView | None = None
        self._drawn: tuple[ShownRun, int] | None = None  # the run drawn and the version drawn
        self._robot_drawn = -1  # the shown run's robot_version drawn
        self._states: tuple[int | None, int | None] = (None, None)
        self.replay: ShownRun | None = None
        self.replay_run: str | None = None  # the run the replay belongs to (forgetting it removes the replay)
        self.controls: ReplayControls | None = None
        gui = client.gui
        self.picker = gui.add_dropdown("Run", (NO_RUN,), initial_value=NO_RUN,
                                       hint="which practice run this tab shows (other tabs keep theirs)")
        self.status = gui.add_markdown("Waiting for a run to start.")
        self.robot_line = gui.add_markdown("", order=self.status.order + 0.25, visible=False)
        self._rate = gui.add_slider("Update rate (Hz)", min=RATE_HZ[0], max=RATE_HZ[1], step=1,
                                    initial_value=self.rate_hz)
        self._rate.on_update(self._set_rate)
        self._ghost_box = gui.add_checkbox("Goal ghost", initial_value=ghost,
                                           hint="show the commanded goal's target element at its goal position")
        self._ghost_box.on_update(self._toggle_ghost)
        self.curves = PracticeCurves(gui, replay.curves if replay is not None else None)
        self.shown: str | None = None
        self.follow = replay is None and wanted is None
        self._picker_lock, self._refreshing = threading.RLock(), False
        if replay is not None:
            self.replay = ShownRun.of(replay.key, replay.replay, replay.curves)
            self.replay.status = "replay"
            self.replay_run = replay.run_id
            self.controls = ReplayControls(gui, replay.key, replay.replay, replay.run_id, order=self.status.order + 0.5)
            self.shown = replay.key
        else:
            watched = runs()
            self.shown = wanted if wanted in watched else None if wanted is not None else newest_live(watched)
        self.refresh_picker()
        self.picker.on_update(lambda _: self._picked(self.picker.value))

    # -- what is shown --------------------------------------------------------------------------
    def _choices(self) -> dict[str, ShownRun]:
        choices = dict(self._runs())
        if self.replay is not None:
            choices[self.replay.run_id] = self.replay
        return choices

    def current(self) -> ShownRun | None:
        return self._choices().get(self.shown) if self.shown is not None else None

    def refresh_picker(self) -> None:
        """After a run is watched, renamed or forgotten: the options, and the run shown (a run this
        view's address asked for is shown once it is watched)."""
        with self._picker_lock:
            choices = self._choices()
            if self.wanted is not None and self.shown is None and self.wanted in choices:
                self.shown = self.wanted
            if self.follow and (best := newest_live(choices)) is not None and (
                    self.shown not in choices or (choices[best].live and not choices[self.shown].live)):
                self.shown = best  # a run started while this tab showed an ended one, or none
            labels = tuple(run.label for run in picker_order(choices))
            shown = choices[self.shown].label if self.shown in choices else NO_RUN
            if shown == NO_RUN:
                labels = (NO_RUN, *labels)  # nothing is shown until the operator picks a run
            self._refreshing = True  # the picker's own updates below are not the operator's picks
            try:
                if tuple(self.picker.options) != labels:
                    self.picker.options = labels
                if self.picker.value != shown:
                    self.picker.value = shown
            finally:
                self._refreshing = False

    def forget(self, run_id: str) -> None:
        """A run was deleted: drop its replay here, and show another run if it was the one shown."""
        if self.replay is not None and self.replay_run == run_id:
            if self.shown == self.replay.run_id:
                self.shown = None
            if self.controls is not None:
                self.controls.remove()
            self.replay, self.controls = None, None
        if self.shown == run_id or self.shown is None:
            self.shown = newest_live(self._choices())
        if self.wanted == run_id:
            self.wanted = None
        self.refresh_picker()

    def _picked(self, label: str) -> None:
        """A click in this tab's picker: show the run listed under `label`, here only."""
        with self._picker_lock:  # a refresh on another thread finishes first; this thread's own is not a pick
            if self._refreshing:
                return
            key = next((run.run_id for run in self._choices().values() if run.label == label), None)
            if key is not None and key != self.shown:
                self.shown, self.wanted, self.follow = key, None, False
                self.refresh_picker()

    # -- drawing (the viewer's update thread only) ----------------------------------------------
    def frame(self, now: float) -> None:
        run = self.current()
        if run is None:
            self.teardown()
            self._say_no_scene()
            return
        if self._drawn is None or self._drawn[0] is not run:
            self._build(run)
        assert self.kitchen is not None and self.graph is not None and self._drawn is not None
        if self.controls is not None and run is self.replay:
            self.controls.tick(now)
        loop = run.loop
        with self.client.atomic():
            self.kitchen.update(loop.env.data)
            current = getattr(loop, "current_state", None)
            states = setup_states(run.robot, run.setup, current) or (current, getattr(loop, "commanded_goal", None))
            if states != self._states:
                self._states = states
                self._draw_states(run)
            if self._drawn[1] != run.version:
                self._drawn = (run, run.version)
                self._draw_run(run)
            if self._robot_drawn != run.robot_version:
                self._robot_drawn = run.robot_version
                self._draw_robot(run)

    def _say_no_scene(self) -> None:
        text = (f"**Run {self.wanted}** has no 3D scene yet: the kitchen appears here once its worker "
                "practises (a queued or starting run has none yet, an ended run none any more; "
                "**Replay ↗** in its episodes table plays a recorded episode)."
                if self.wanted is not None else "Waiting for a run to start.")
        if self.status.content != text:
            self.status.content = text

    def _build(self, run: ShownRun) -> None:
        self.teardown()
        scene = self.client.scene
        model = run.loop.env.model
        elements = tuple(run.loop.task_space.elements)
        self.kitchen = KitchenScene(scene, model, {e: ELEMENTS[e].qpos for e in elements})
        n_goals = int(run.loop.task_space.n_goals)
        half_width = np.abs(layout(n_goals)[:, 0]).max() + COLUMN_WIDTH / 2
        origin = (1.5 + half_width, 0.3, 0.5)  # right of the kitchen (its geoms end near x = 1.2 m)
        self.graph = TaskGraphView(scene, n_goals, run.loop.task_space.label, origin)
        self._drawn, self._states, self._robot_drawn = (run, -1), (None, None), -1

    def teardown(self) -> None:
        if self.kitchen is not None:
            self.kitchen.remove()
        if self.graph is not None:
            self.graph.remove()
        self.kitchen, self.graph, self._drawn = None, None, None
        self._show_robot_line("")

    def _draw_states(self, run: ShownRun) -> None:
        assert self.kitchen is not None and self.graph is not None
        current, goal = self._states
        self.graph.set_states(current, goal)
        elements = tuple(run.loop.task_space.elements)
        targets = target_elements(elements, current, goal)
        self.kitchen.highlight(targets)
        goal_qpos = {e: ELEMENTS[e].value((goal >> elements.index(e)) & 1) for e in targets} if self.ghost else {}
        self.kitchen.show_ghost(run.loop.env.data, goal_qpos)

    def _draw_run(self, run: ShownRun) -> None:
        assert self.graph is not None
        self.graph.set_edges(run.edges)
        self.graph.set_density(run.density)
        self.graph.show_path(run.path)
        self.curves.show(run.curves)
        if run.status == "replay":
            self.status.content = f"**{run.run_id}**: an episode played back from its stored joint positions"
            return
        c = run.curves
        entropy = f"{c.entropy_bits[-1]:.2f}" if c.entropy_bits else "–"
        success = f"{c.success_rate[-1]:.0%}" if c.success_rate else "–"
        resets = c.human_resets[-1] if c.human_resets else 0
        self.status.content = (f"**Run {run.run_id}** — {run.status}  \n"
                               f"episodes {len(c.entropy_bits)} · entropy {entropy} / {c.max_entropy:.0f} bits · "
                               f"success {success} · human resets {resets}")

    def _draw_robot(self, run: ShownRun) -> None:
        """The robot line, and the goal state a pending setup asks for marked on the graph."""
        assert self.graph is not None
        self._show_robot_line(robot_text(run.robot, run.setup, run.loop.task_space.label))
        self.graph.set_target(None if run.setup is None else int(run.setup["goal_state"]))

    def _show_robot_line(self, text: str) -> None:
        """Each change is a message to the tab: only what changed is sent (teardown runs every frame
        while nothing is shown)."""
        if self.robot_line.content != text:
            self.robot_line.content = text
        if self.robot_line.visible != bool(text):
            self.robot_line.visible = bool(text)

    def _set_rate(self, _: Any) -> None:
        """The tab moved its rate slider: a number is clamped to RATE_HZ (and the slider shows the
        rate taken), anything else is ignored (app/viz/inputs.py)."""
        rate = bounded(self._rate.value, *RATE_HZ)
        if rate is not None:
            self.rate_hz = rate
        if self._rate.value != self.rate_hz:
            self._rate.value = self.rate_hz  # calls this again, with a value it keeps

    @property
    def period_s(self) -> float:
        """Seconds between two frames of this view, whatever was set."""
        return 1.0 / (bounded(self.rate_hz, *RATE_HZ) or RATE_HZ[0])

    def _toggle_ghost(self, _: Any) -> None:
        self.ghost = bool(self._ghost_box.value)
        self._states = (None, None)  # redraw highlight and ghost on the next frame
