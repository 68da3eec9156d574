"""`PracticeViewer`: one viser server showing the practice run the operator picks — the
live kitchen, the task graph and the practice curves.

Threads: the practice loop steps MjData in its worker thread and calls `on_event` there; the
viewer's own update thread wakes `rate_hz` times a second, copies the MjData pose arrays of the
shown run and sends only the geoms that moved. `on_event` only appends to lists and snapshots the
graph's edges (a few hundred bytes per episode), so the practice thread never waits on a socket.
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from app.viz.graph_view import COLUMN_WIDTH, TaskGraphView, layout
from app.viz.plots import CurveData, PracticeCurves
from app.viz.replay import EpisodeReplay, ReplayControls
from app.viz.scene import KitchenScene
from sim.elements import ELEMENTS

log = logging.getLogger(__name__)
NO_RUN = "(no run yet)"


@dataclass
class _Run:
    """What the viewer keeps of a watched run: the loop (read-only) and the series its events built."""

    run_id: str
    loop: Any  # has .env.model, .env.data, .graph, .task_space (core/practice.py PracticeLoop)
    curves: CurveData
    edges: list[dict[str, Any]]
    density: list[int]
    path: list[int] = field(default_factory=list)
    status: str = "practising"
    version: int = 0  # bumped by every event; the update thread redraws when it changes
    name: str | None = None  # the operator's name for the run (PATCH /api/runs/{id})

    @property
    def label(self) -> str:
        """How the run picker lists the run: by its id, and its name once it has one."""
        return f"run {self.run_id}" + (f" · {self.name}" if self.name else "")


def _target_elements(elements: Sequence[str], current: int | None, goal: int | None) -> list[str]:
    """The elements the commanded goal changes relative to the current goal state (what the robot
    is asked to move; the reward's set M in sim/task_space.py)."""
    if goal is None or current is None:
        return []
    return [e for i, e in enumerate(elements) if ((goal ^ current) >> i) & 1]


class PracticeViewer:
    """A viser server for watched practice runs. `start()` serves http://host:port; `watch()`
    registers a run, `on_event()` feeds it events, the GUI's run picker chooses the run shown."""

    def __init__(self, port: int = 8080, host: str = "127.0.0.1", rate_hz: float = 15.0,
                 ghost: bool = True) -> None:
        if not 0.5 <= rate_hz <= 60.0:
            raise ValueError(f"rate_hz must be within [0.5, 60], got {rate_hz}")
        self.host, self.requested_port, self.rate_hz, self.ghost = host, port, float(rate_hz), ghost
        self.server: viser.ViserServer | None = None
        self.kitchen: KitchenScene | None = None
        self.graph: TaskGraphView | None = None
        self.frames = 0  # update-thread frames drawn (tests wait on it)
        self.frame_cpu_s = 0.0  # CPU time the update thread spent drawing (bench/bench_viz_overhead.py)
        self._runs: dict[str, _Run] = {}
        self._shown: str | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._view: tuple[_Run, int] | None = None  # the run drawn and the version drawn
        self._states: tuple[int | None, int | None] = (None, None)
        self._replay: ReplayControls | None = None  # the episode replay shown beside the runs, if any

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        self.server = viser.ViserServer(host=self.host, port=self.requested_port, label="dbap practice",
                                        verbose=False)
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = (2.6, -2.9, 2.5)
        self.server.initial_camera.look_at = (1.2, 0.6, 1.3)
        gui = self.server.gui
        with self._lock:
            runs, shown = self._picker_state()
        self._picker = gui.add_dropdown("Run", runs, initial_value=shown, hint="which practice run the views show")
        self._picker.on_update(lambda _: self._picked(self._picker.value))
        self._status = gui.add_markdown("Waiting for a run to start.")
        self._rate = gui.add_slider("Update rate (Hz)", min=1, max=60, step=1, initial_value=self.rate_hz)
        self._rate.on_update(lambda _: setattr(self, "rate_hz", float(self._rate.value)))
        self._ghost_box = gui.add_checkbox("Goal ghost", initial_value=self.ghost,
                                           hint="show the commanded goal's target element at its goal position")
        self._ghost_box.on_update(self._toggle_ghost)
        self.curves = PracticeCurves(gui)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run_updates, name="viser-practice-view", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def port(self) -> int:
        """The port actually bound (differs from the requested one when that was taken or 0)."""
        if self.server is None:
            raise RuntimeError("the viewer is not started")
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    # -- runs -----------------------------------------------------------------------------------
    def watch(self, run_id: str, loop_like: Any) -> None:
        """Register a run (anything with .env.model/.env.data/.graph/.task_space); the first run
        watched is shown at once, later ones are added to the run picker."""
        run_id = str(run_id)
        run = _Run(run_id, loop_like, CurveData(int(loop_like.task_space.n_goals)), loop_like.graph.edges(),
                   [int(x) for x in getattr(loop_like, "density", np.zeros(loop_like.task_space.n_goals))])
        with self._lock:
            self._runs[run_id] = run
            if self._shown is None:
                self._shown = run_id
        self._refresh_picker()

    def forget(self, run_id: str) -> None:
        """Drop a run (deleted), and its episode replay if one is shown; the picker falls back to
        another watched run."""
        replay = self._replay
        if replay is not None and replay.run_id == str(run_id):
            self._replay = None
            replay.remove()
            self.forget(replay.key)
        with self._lock:
            self._runs.pop(str(run_id), None)
            if self._shown == str(run_id):
                self._shown = next(iter(self._runs), None)
        self._refresh_picker()

    def rename(self, run_id: str, name: str | None) -> None:
        """The operator named the run: the picker lists it by that name (unknown runs are ignored)."""
        with self._lock:
            run = self._runs.get(str(run_id))
            if run is None:
                return
            run.name = name
        self._refresh_picker()

    def replay(self, key: str, replay: EpisodeReplay, run_id: str | None = None) -> ReplayControls:
        """Show an episode's replay (of run `run_id`: forgetting that run removes it), picked under
        `key` in the run picker like a run, with its play / pause and scrubber controls (returned);
        it replaces the replay shown before."""
        if self.server is None:
            raise RuntimeError("the viewer is not started")
        previous, self._replay = self._replay, None
        if previous is not None:
            previous.remove()
            self.forget(previous.key)
        self.watch(key, replay)
        with self._lock:
            self._runs[key].status = "replay"
        self.select(key)
        self._replay = ReplayControls(self.server.gui, key, replay, run_id, order=self._status.order + 0.5)  # under the status
        return self._replay

    def select(self, run_id: str) -> None:
        """Show `run_id` (the GUI picker calls this; so can a web-UI link)."""
        with self._lock:
            if str(run_id) not in self._runs:
                raise KeyError(f"run {run_id} is not watched by the viewer")
            self._shown = str(run_id)
        self._refresh_picker()

    def _picker_state(self) -> tuple[tuple[str, ...], str]:
        """The picker's options (one label per watched run) and the label of the run shown; under the lock."""
        labels = tuple(run.label for run in self._runs.values()) or (NO_RUN,)
        shown = self._runs[self._shown].label if self._shown in self._runs else NO_RUN
        return labels, shown

    def _refresh_picker(self) -> None:
        if self.server is None:
            return
        with self._lock:
            options, shown = self._picker_state()
        if tuple(self._picker.options) != options:
            self._picker.options = options
        if self._picker.value != shown:
            self._picker.value = shown

    def _picked(self, label: str) -> None:
        """A click in the picker: show the run listed under `label`."""
        with self._lock:
            run_id = next((run.run_id for run in self._runs.values() if run.label == label), None)
        if run_id is not None and run_id != self._shown:
            self.select(run_id)

    @property
    def shown(self) -> str | None:
        return self._shown

    def on_event(self, run_id: str, event: Any) -> None:
        """Feed one core.events event (or its to_dict()) of a watched run; unknown runs are ignored."""
        d = event.to_dict() if hasattr(event, "to_dict") else dict(event)
        with self._lock:
            run = self._runs.get(str(run_id))
        if run is None:
            return
        kind, c = d["type"], run.curves
        if kind == "EpisodeEnded":
            c.entropy_episode.append(d["episode"])
            c.entropy_bits.append(d["entropy"])
            c.reset_episode.append(d["episode"])
            c.human_resets.append(d["human_resets"])
            run.density = list(d["density"])
            run.edges = run.loop.graph.edges()
            run.status = "practising"
        elif kind == "ResetDone":
            c.reset_episode.append(d["episode"])
            c.human_resets.append(d["human_resets"])
            run.status = "practising"
        elif kind == "ResetDue":
            run.status = "waiting for a human reset"
        elif kind == "Evaluated":
            c.eval_episode.append(d["episode"])
            c.success_rate.append(d["success_rate"])
        elif kind == "Finished":
            run.status = "finished"
        run.version += 1

    def show_path(self, run_id: str, path: Sequence[int]) -> None:
        """Draw a long-horizon query's path (goal states visited, start first) on the task graph."""
        with self._lock:
            run = self._runs.get(str(run_id))
        if run is None:
            raise KeyError(f"run {run_id} is not watched by the viewer")
        n = int(run.loop.task_space.n_goals)
        if any(not 0 <= int(g) < n for g in path):
            raise ValueError(f"path {list(path)} leaves the goal states 0..{n - 1}")
        run.path = [int(g) for g in path]
        run.version += 1

    # -- drawing (update thread only) -----------------------------------------------------------
    def _run_updates(self) -> None:
        next_frame = time.monotonic()
        while not self._stop.is_set():
            started = time.thread_time()
            try:
                self._frame()
            except Exception:  # a torn read or a run torn down mid-frame must not kill the view
                log.exception("viser frame failed")
            self.frame_cpu_s += time.thread_time() - started
            self.frames += 1
            next_frame = max(next_frame + 1.0 / self.rate_hz, time.monotonic())
            self._stop.wait(next_frame - time.monotonic())

    def _frame(self) -> None:
        with self._lock:
            run = self._runs.get(self._shown) if self._shown is not None else None
        if run is None:
            self._teardown()
            return
        if self._view is None or self._view[0] is not run:
            self._build(run)
        assert self.kitchen is not None and self.graph is not None and self.server is not None
        loop = run.loop
        replay = self._replay
        if replay is not None and replay.replay is loop:
            replay.tick(time.monotonic())
        with self.server.atomic():
            self.kitchen.update(loop.env.data)
            states = (getattr(loop, "current_state", None), getattr(loop, "commanded_goal", None))
            if states != self._states:
                self._states = states
                self._draw_states(run)
            if self._view[1] != run.version:
                self._view = (run, run.version)
                self._draw_run(run)

    def _build(self, run: _Run) -> None:
        self._teardown()
        assert self.server is not None
        model = run.loop.env.model
        elements = tuple(run.loop.task_space.elements)
        self.kitchen = KitchenScene(self.server.scene, model, {e: ELEMENTS[e].qpos for e in elements})
        n_goals = int(run.loop.task_space.n_goals)
        half_width = np.abs(layout(n_goals)[:, 0]).max() + COLUMN_WIDTH / 2
        origin = (1.5 + half_width, 0.3, 0.5)  # right of the kitchen (its geoms end near x = 1.2 m)
        self.graph = TaskGraphView(self.server.scene, n_goals, run.loop.task_space.label, origin)
        self._view, self._states = (run, -1), (None, None)

    def _teardown(self) -> None:
        if self.kitchen is not None:
            self.kitchen.remove()
        if self.graph is not None:
            self.graph.remove()
        self.kitchen, self.graph, self._view = None, None, None

    def _draw_states(self, run: _Run) -> None:
        assert self.kitchen is not None and self.graph is not None
        current, goal = self._states
        self.graph.set_states(current, goal)
        elements = tuple(run.loop.task_space.elements)
        targets = _target_elements(elements, current, goal)
        self.kitchen.highlight(targets)
        goal_qpos = {e: ELEMENTS[e].value((goal >> elements.index(e)) & 1) for e in targets} if self.ghost else {}
        self.kitchen.show_ghost(run.loop.env.data, goal_qpos)

    def _draw_run(self, run: _Run) -> None:
        assert self.graph is not None
        self.graph.set_edges(run.edges)
        self.graph.set_density(run.density)
        self.graph.show_path(run.path)
        self.curves.show(run.curves)
        if run.status == "replay":
            self._status.content = f"**{run.run_id}**: an episode played back from its stored joint positions"
            return
        c = run.curves
        entropy = f"{c.entropy_bits[-1]:.2f}" if c.entropy_bits else "–"
        success = f"{c.success_rate[-1]:.0%}" if c.success_rate else "–"
        resets = c.human_resets[-1] if c.human_resets else 0
        self._status.content = (f"**Run {run.run_id}** — {run.status}  \n"
                                f"episodes {len(c.entropy_bits)} · entropy {entropy} / {c.max_entropy:.0f} bits · "
                                f"success {success} · human resets {resets}")

    def _toggle_ghost(self, _: Any) -> None:
        self.ghost = bool(self._ghost_box.value)
        self._states = (None, None)  # redraw highlight and ghost on the next frame
