"""A run's worker process: builds the practice loop and iterates it, away from the API's process.

Training holds the GIL for seconds at a time; in its own process it cannot slow the API down, and
the server can end it at any moment (demo generation and pretraining included). The worker owns no
database connection: it reports over its pipe (app/runs/messages.py) and the server stores and publishes.

Threads here: the main thread trains; `_Controls` reads the pipe (stop, pause, resume, reset
acknowledgements, long-horizon queries); the watchdog ends the process when the server is gone (a
kill -9 leaves no orphan training); with a 3D view open, the pose thread sends the kitchen's pose
at the view's rate. The same code runs inside a Ray actor (app/runs/ray_executor.py), over queues instead of
a pipe and without the watchdog (Ray ends an actor whose owner died).
"""
from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from typing import Any, Protocol

from app.runs.messages import (Built, Control, Ended, LoopEvent, LoopState, Pose, Progress, Query, QueryAnswered,
                               ResetAcknowledged, ResetAsked, ResetOpened, RobotReport, RunSpec, ToServer)
from app.runs.trajectories import episode_trajectory
from core.events import Event, ResetDue, SetupDue

PROGRESS_INTERVAL_S = 0.5  # demo/pretrain progress is sent at most this often
ROBOT_REPORT_S = 1.0  # a robot run's link and reading are sent this often
WATCHDOG_S = 0.5  # how often the worker checks that its server still lives


class Channel(Protocol):
    """The worker's end of its link to the server: a multiprocessing Connection, or a Ray actor's queues."""

    def send(self, message: Any) -> None: ...

    def recv(self) -> Any: ...  # EOFError or OSError once the server's end is closed


class StopRequested(Exception):
    """Raised inside demo generation or pretraining (through their progress callback) to end the run."""


class _Controls:
    """The operator's side of the pipe, read on a thread of its own."""

    def __init__(self, conn: Channel) -> None:
        self._conn, self._send_lock = conn, threading.Lock()
        self._cond = threading.Condition()
        self.stopping = False
        self._paused = False
        self._opened: ResetOpened | None = None  # the answer to the ResetAsked last sent
        self._acknowledged: set[int] = set()
        self.loop: Any = None  # core.practice.PracticeLoop, once built

    def send(self, message: ToServer) -> None:
        with self._send_lock:
            self._conn.send(message)

    def listen(self) -> None:
        """Read the server's messages until the pipe closes (the server died: end at once)."""
        try:
            while True:
                self._handle(self._conn.recv())
        except (EOFError, OSError):
            os._exit(3)

    def _handle(self, message: Any) -> None:
        if isinstance(message, Query):
            threading.Thread(target=self._answer, args=(message,), daemon=True).start()
            return
        with self._cond:
            if isinstance(message, Control):
                if message.action == "stop":
                    self.stopping = True
                    if self.loop is not None:
                        self.loop.request_stop()
                self._paused = message.action == "pause"
            elif isinstance(message, ResetOpened):
                self._opened = message
            elif isinstance(message, ResetAcknowledged):
                self._acknowledged.add(message.reset_id)
            self._cond.notify_all()

    def _answer(self, query: Query) -> None:
        try:
            result = asdict(self.loop.long_horizon(query.start, query.goal))
            self.send(QueryAnswered(query.query_id, result))
        except Exception as e:  # reported on the query; the run goes on
            self.send(QueryAnswered(query.query_id, None, f"{type(e).__name__}: {e}"))

    def adopt(self, loop: Any) -> None:
        """The loop is built: stops and queries reach it from now on (StopRequested if one came first)."""
        with self._cond:
            self.loop = loop
            if self.stopping:
                raise StopRequested

    def wait_while_paused(self) -> bool:
        """Block while the run is paused; True once a stop came."""
        with self._cond:
            self._cond.wait_for(lambda: not self._paused or self.stopping)
            return self.stopping

    def reset(self, request: ResetDue | SetupDue, number: int) -> bool:
        """core.interfaces.ResetGate.wait (and SetupGate.wait) over the pipe: the server records what a
        human is asked and answers once they say it is done."""
        with self._cond:
            self._opened = None
        self.send(ResetAsked(request, number))
        with self._cond:
            self._cond.wait_for(lambda: self._opened is not None or self.stopping)
            opened = self._opened
            if opened is None:
                return False
            if opened.status != "pending":  # asked for before a restart: done already, or cancelled
                return opened.status == "acknowledged"
            self._cond.wait_for(lambda: opened.reset_id in self._acknowledged or self.stopping)
            return opened.reset_id in self._acknowledged


class _PipeResetGate:
    def __init__(self, controls: _Controls) -> None:
        self._controls = controls

    def wait(self, request: ResetDue) -> bool:
        return self._controls.reset(request, self._controls.loop.human_resets + 1)


class _PipeSetupGate:
    """core.interfaces.SetupGate over the pipe: the operator (or "auto", for `auto_setup` runs) says the
    scene is set; a simulated robot then arranges it itself, as a simulated reset does (the loop checks
    the robot's reading either way)."""

    def __init__(self, controls: _Controls) -> None:
        self._controls = controls

    def wait(self, request: SetupDue) -> bool:
        if not self._controls.reset(request, 0):
            return False
        env = self._controls.loop.env
        if env.simulated:
            env.arrange(request.goal_state)
        return True


def _progress_sender(controls: _Controls) -> Callable[[str, int, int], None]:
    """build_loop's progress callback: sends progress (throttled), holds while paused, and ends demo
    generation or pretraining on a stop."""
    last = {"phase": None, "at": 0.0}

    def on_progress(phase: str, done: int, total: int) -> None:
        if controls.wait_while_paused():
            raise StopRequested
        now = time.monotonic()
        if phase == last["phase"] and done < total and now - last["at"] < PROGRESS_INTERVAL_S:
            return
        last.update(phase=phase, at=now)
        controls.send(Progress(phase, int(done), int(total)))

    return on_progress


def _watch_parent(parent: int) -> None:
    """End the worker when the server that started it is gone (its parent changes on a kill -9)."""
    while os.getppid() == parent:
        time.sleep(WATCHDOG_S)
    os._exit(3)


def _send_poses(controls: _Controls, loop: Any, rate_hz: float) -> None:
    """The kitchen's pose at the 3D view's rate (a torn read between steps is drawn and replaced; a
    robot's env poses a kitchen as the robot last reported, at each read of `data`)."""
    while True:
        time.sleep(1.0 / rate_hz)
        data = loop.env.data
        controls.send(Pose(data.geom_xpos.copy(), data.geom_xmat.copy(), data.qpos.copy(),
                           int(loop.current_state), loop.commanded_goal))


def _report_robot(controls: _Controls, env: Any) -> None:
    """A robot run's link and live reading, for the console (app/robot/remote_env.py)."""
    from app.robot.remote_env import robot_report

    while True:
        controls.send(RobotReport(robot_report(env)))
        time.sleep(ROBOT_REPORT_S)


def main(conn: Channel, spec: RunSpec, parent: int) -> None:
    """The worker process's entry point (multiprocessing, spawn). Ctrl-C in the server's terminal
    reaches the whole process group: the worker ignores it and stops when the server, shutting down,
    asks it to (at an episode boundary, checkpointed)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent,), name="watchdog", daemon=True).start()
    serve(conn, spec)


def serve(conn: Channel, spec: RunSpec) -> None:
    """Train the run, answering the server's messages meanwhile, and report how it ended."""
    controls = _Controls(conn)
    threading.Thread(target=controls.listen, name="controls", daemon=True).start()
    try:
        ended = _train(controls, spec)
    except StopRequested:
        ended = Ended("stopped")
    except Exception as e:  # the run fails with its error; the server goes on
        import traceback

        traceback.print_exc()
        ended = Ended("failed", f"{type(e).__name__}: {e}")
    controls.send(ended)


def _loop_event(event: Event, state: LoopState, k: int) -> LoopEvent:
    """An event as it crosses the pipe: an episode's states become its compact replay trajectory."""
    trajectory = episode_trajectory(event, k)
    if trajectory is not None:
        return LoopEvent(replace(event, states=None), state, trajectory)
    return LoopEvent(event, state)


def _train(controls: _Controls, spec: RunSpec) -> Ended:
    import torch

    from app.assembly import build_loop
    from core.config import RunConfig

    torch.set_num_threads(spec.torch_threads)
    loop = build_loop(RunConfig.model_validate(spec.config), spec.work_dir, _PipeResetGate(controls),
                      cache_dir=spec.cache_dir, on_progress=_progress_sender(controls), resume_from=spec.resume_from,
                      robot=spec.robot, setup_gate=_PipeSetupGate(controls), cores=spec.cores)
    try:
        return _practise(controls, spec, loop)
    finally:
        if spec.robot is not None:
            loop.env.close()  # the robot's lease goes back at once, not when it expires


def _practise(controls: _Controls, spec: RunSpec, loop: Any) -> Ended:
    if spec.history is not None:  # the pretrained policy (cached), then on after the stored episodes
        loop.pretrain()
        history = spec.history
        loop.continue_after(history.episodes, history.human_resets, history.episodes_since_reset,
                            history.current_state, history.last_evaluation)
    controls.adopt(loop)
    controls.send(Built.of(loop))
    if spec.view_rate_hz:
        threading.Thread(target=_send_poses, args=(controls, loop, spec.view_rate_hz), name="poses",
                         daemon=True).start()
    if spec.robot is not None:
        threading.Thread(target=_report_robot, args=(controls, loop.env), name="robot", daemon=True).start()
    k = len(loop.task_space.elements)
    for event in loop.run():
        controls.send(_loop_event(event, LoopState.of(loop), k))
        controls.wait_while_paused()  # paused: no new episode starts until resume or stop (the loop ends then)
    return Ended("stopped" if controls.stopping else "finished")
