"""`PracticeViewer`: one viser server showing practice runs — the live kitchen, the task graph and
the practice curves — where every connected client (browser tab) picks its own run or replay.

Each client gets a `ClientView` (app/viz/client_view.py) built with viser's per-client scene and
GUI handles, so what one tab picks, replays or scrubs changes nothing in another. A client's
address says what it opens with: the web UI's links connect viser's client to
`ws://<viser>/runs/<id>` (a run) or `ws://<viser>/replays/<run>/<episode>` (an episode's replay),
through viser's own `?websocket=` parameter; a plain address shows the newest live run (else the
newest run) and follows the next one that starts, and every picker lists the live runs first. A
replay is built for the tab that asks for it, when it connects, from the `replays` source (the
server's: the episode as stored, app/api/replays.py): the API's replay link is a GET that only
redirects, so following it, or an `<img>` flood of it from another site, changes no viewer's state.

Cost: every tab frame is server CPU (1.5-2.5 ms), so all tabs together get at most `draws_per_s`
frames a second (60: four tabs at 15 Hz; eight at 7.5 Hz each), and at most `max_tabs` (8) tabs
get a view at all; a tab past them is told so.

Threads: the practice loop steps MjData in its worker thread and calls `on_event` there; the
viewer's own update thread wakes when a view is due (each at its own rate), copies the MjData pose
arrays of the run that view shows and sends only the geoms that moved. `on_event` only appends to
lists and snapshots the graph's edges (a few hundred bytes per episode), so the practice thread
never waits on a socket. Whatever one view's frame raises is logged once (per view and kind of
failure) and that view draws again at its next time: no tab can stop the thread for the others.
"""
from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any
from urllib.parse import quote, unquote, urlsplit

import viser

from app.viz.client_view import ClientView, ShownRun
from app.viz.replay import OfferedReplay

log = logging.getLogger(__name__)
# What the 3D view may cost, however many tabs are open (docs/viz.md "Cost per extra tab"): each tab
# at 15 Hz costs the server about 20 ms of CPU a second, so DRAWS_PER_S frames a second over all tabs
# bound the view to about 110 ms/s (measured with 8 tabs); with more tabs than DRAWS_PER_S / 15 each
# is drawn less often. A tab past MAX_TABS gets no scene, only a line that says so.
DRAWS_PER_S = 60.0
MAX_TABS = 8
FULL = "**{n} tabs have the 3D view open**, the most it serves at once: close one and reload this tab."
# The replay of episode `index` of run `run_id` as a tab opens it, or None (no such episode, no trajectory).
ReplaySource = Callable[[str, int], OfferedReplay | None]
REPLAY_PATH = re.compile(r"^/replays/([^/]+)/([1-9][0-9]{0,17})$")


class PracticeViewer:
    """A viser server for watched practice runs. `start()` serves http://host:port; `watch()`
    registers a run, `on_event()` feeds it events; every client's own run picker chooses what it shows."""

    def __init__(self, port: int = 8080, host: str = "127.0.0.1", rate_hz: float = 15.0,
                 ghost: bool = True, replays: ReplaySource | None = None, draws_per_s: float = DRAWS_PER_S,
                 max_tabs: int = MAX_TABS) -> None:
        if not 0.5 <= rate_hz <= 60.0:
            raise ValueError(f"rate_hz must be within [0.5, 60], got {rate_hz}")
        self.host, self.requested_port, self.rate_hz, self.ghost = host, port, float(rate_hz), ghost
        self._replays = replays
        self.draws_per_s, self.max_tabs = float(draws_per_s), int(max_tabs)
        self.turned_away: dict[int, viser.ClientHandle] = {}  # tabs past max_tabs: a line, no view
        self.server: viser.ViserServer | None = None
        self.frames = 0  # update-thread passes (tests wait on it)
        self.frame_cpu_s = 0.0  # CPU time the update thread spent drawing (bench/bench_viz_overhead.py)
        self.draws = 0  # tab frames drawn, over all tabs (bench/bench_viz_overhead.py --tabs)
        self._runs: dict[str, ShownRun] = {}
        self._watch_count = 0  # ShownRun.watched: which run the viewer began watching last
        self._views: dict[int, ClientView] = {}
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        self.server = viser.ViserServer(host=self.host, port=self.requested_port, label="dbap practice",
                                        verbose=False)
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = (2.6, -2.9, 2.5)
        self.server.initial_camera.look_at = (1.2, 0.6, 1.3)
        self.server.on_client_connect(self._connected)
        self.server.on_client_disconnect(self._disconnected)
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
        self._views.clear()

    @property
    def port(self) -> int:
        """The port actually bound (differs from the requested one when that was taken or 0)."""
        if self.server is None:
            raise RuntimeError("the viewer is not started")
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def views(self) -> list[ClientView]:
        """The connected clients' views, oldest first."""
        with self._lock:
            return list(self._views.values())

    # -- clients --------------------------------------------------------------------------------
    def _connected(self, client: viser.ClientHandle) -> None:
        """A tab connected (or reconnected): give it its own view of what its address asks for
        (past `max_tabs`, only a line that says the view is full)."""
        with self._lock:
            full = len(self._views) >= self.max_tabs
            if full:
                self.turned_away[client.client_id] = client
        if full:
            client.gui.add_markdown(FULL.format(n=self.max_tabs))
            log.warning("viser tab %s turned away: %d tabs have the 3D view open", client.client_id, self.max_tabs)
            return
        path = _socket_path(self.server, client)
        replay = self._replay_at(path)
        wanted = path[len("/runs/"):] if path.startswith("/runs/") and len(path) > len("/runs/") else None
        view = ClientView(client, self._watched, self.rate_hz, self.ghost, wanted=wanted, replay=replay)
        with self._lock:
            self._views[client.client_id] = view

    def _replay_at(self, path: str) -> OfferedReplay | None:
        """The replay a tab connected on `/replays/<run>/<episode>` asked for, built for it alone (a
        kitchen of its own); None for another path, or an episode the source does not know."""
        match = REPLAY_PATH.match(path)
        if match is None or self._replays is None:
            return None
        try:
            return self._replays(unquote(match.group(1)), int(match.group(2)))
        except Exception:  # a database that cannot answer now: the tab opens on the runs instead
            log.exception("the replay of %s could not be built", path)
            return None

    def _disconnected(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._views.pop(client.client_id, None)
            self.turned_away.pop(client.client_id, None)

    def _watched(self) -> dict[str, ShownRun]:
        with self._lock:
            return dict(self._runs)

    def _refresh_views(self, forgotten: str | None = None) -> None:
        for view in self.views:
            try:
                view.forget(forgotten) if forgotten is not None else view.refresh_picker()
            except Exception:  # a client that just went away must not fail the runner's call
                log.exception("viser client view update failed")

    # -- runs -----------------------------------------------------------------------------------
    def watch(self, run_id: str, loop_like: Any) -> None:
        """Register a run (anything with .env.model/.env.data/.graph/.task_space); it joins every
        tab's run picker, and a tab opened for this run (`/runs/<id>`) shows it at once."""
        with self._lock:
            self._watch_count += 1
            shown = ShownRun.of(str(run_id), loop_like)
            shown.watched = self._watch_count
            self._runs.pop(str(run_id), None)  # a resumed run is watched anew: the newest
            self._runs[str(run_id)] = shown
        self._refresh_views()

    def ended(self, run_id: str, outcome: str) -> None:
        """A run's worker is gone (finished, stopped, failed or interrupted): the run stays in the
        pickers, after the live ones, and tabs that follow the newest live run move on."""
        run = self._run(run_id)
        if run is None or run.status == "replay":
            return
        run.status = outcome
        run.version += 1
        self._refresh_views()

    def forget(self, run_id: str) -> None:
        """Drop a run (ended or deleted) and the replays of its episodes that tabs show; tabs that
        showed it fall back to another watched run."""
        run_id = str(run_id)
        with self._lock:
            self._runs.pop(run_id, None)
        self._refresh_views(forgotten=run_id)

    def _run(self, run_id: str) -> ShownRun | None:
        """The watched run `run_id`, or None (the runner tells of runs the viewer may not watch)."""
        with self._lock:
            return self._runs.get(str(run_id))

    def rename(self, run_id: str, name: str | None) -> None:
        """The operator named the run: the pickers list it by that name (unknown runs are ignored)."""
        with self._lock:
            run = self._runs.get(str(run_id))
            if run is None:
                return
            run.name = name
        self._refresh_views()

    @staticmethod
    def replay_path(run_id: str, index: int) -> str:
        """The socket path of a tab that opens playing episode `index` of run `run_id` (`link(path)`)."""
        return f"/replays/{quote(str(run_id), safe='')}/{int(index)}"

    @staticmethod
    def run_path(run_id: str) -> str:
        """The socket path of a tab that opens showing `run_id` (`link(path)`)."""
        return f"/runs/{quote(str(run_id), safe='')}"

    @staticmethod
    def link(base_url: str, path: str) -> str:
        """The address of viser's page at `base_url` whose client connects on `path` (viser's client
        takes its websocket address from `?websocket=`)."""
        parts = urlsplit(base_url)
        scheme = "wss" if parts.scheme == "https" else "ws"
        socket = f"{scheme}://{parts.netloc}{parts.path.rstrip('/')}{path}"
        return f"{parts.scheme}://{parts.netloc}{parts.path or '/'}?websocket={quote(socket, safe=':/')}"

    def on_event(self, run_id: str, event: Any) -> None:
        """Feed one core.events event (or its to_dict()) of a watched run; unknown runs are ignored."""
        d = event.to_dict() if hasattr(event, "to_dict") else dict(event)
        run = self._run(run_id)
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
        if kind == "Finished":
            self._refresh_views()  # listed after the live runs now; a following tab moves on

    def robot_link(self, run_id: str, report: dict[str, Any]) -> None:
        """A robot run's link as its worker reports it, about once a second (app/robot/remote_env.py
        `robot_report`): its name, link state, round trips and the robot's own reading. Only the view's
        robot line and setup marks redraw for it, never the graph or the curves."""
        run = self._run(run_id)
        if run is not None:
            run.robot = dict(report)
            run.robot_version += 1

    def setup(self, run_id: str, request: Any) -> None:
        """A robot run waits for a human to set its scene to an evaluation task's start state (a
        core.events.SetupDue or its to_dict()), or, with None, no longer does."""
        run = self._run(run_id)
        if run is None:
            return
        d = request.to_dict() if hasattr(request, "to_dict") else request
        run.setup = None if d is None else {key: d.get(key) for key in ("goal_state", "label", "reason", "attempt")}
        run.robot_version += 1

    def show_path(self, run_id: str, path: Sequence[int]) -> None:
        """Draw a long-horizon query's path (goal states visited, start first) on the task graph."""
        run = self._run(run_id)
        if run is None:
            raise KeyError(f"run {run_id} is not watched by the viewer")
        n = int(run.loop.task_space.n_goals)
        if any(not 0 <= int(g) < n for g in path):
            raise ValueError(f"path {list(path)} leaves the goal states 0..{n - 1}")
        run.path = [int(g) for g in path]
        run.version += 1

    # -- drawing (update thread only) -----------------------------------------------------------
    def _run_updates(self) -> None:
        while not self._stop.is_set():
            started, now = time.thread_time(), time.monotonic()
            views = self.views
            for view in views:
                if now >= view.next_at:
                    self._draw(view, now)
            self.frame_cpu_s += time.thread_time() - started
            self.frames += 1
            wake = min((view.next_at for view in views), default=now + 1.0 / self.rate_hz)
            self._stop.wait(max(0.0, wake - time.monotonic()))

    def _draw(self, view: ClientView, now: float) -> None:
        """One frame of one view, and when its next is due. A torn read, a run torn down or a tab
        gone mid-frame must not stop the thread: the failure is logged the first time it happens
        to this view, and the view is drawn again at its next time."""
        self.draws += 1
        try:
            view.frame(now)
        except Exception as e:
            kind = f"{type(e).__name__}: {e}"[:200]
            if kind not in view.failures:
                view.failures.add(kind)
                log.exception("viser frame failed (logged once for this tab)")
        # each tab at its own rate, all of them together at most draws_per_s frames a second
        period = max(view.period_s, len(self._views) / self.draws_per_s)
        view.next_at = max(view.next_at + period, now)


def _socket_path(server: viser.ViserServer | None, client: viser.ClientHandle) -> str:
    """The path the client's websocket connected on ("/" for a plain address). viser keeps the
    handshake request of each live connection; the path is the only thing a tab's address can
    tell the server before the tab's first message."""
    try:
        connection = server._websock_server._live_connections[client.client_id]  # type: ignore[union-attr]
        return urlsplit(connection.request.path).path or "/"
    except (AttributeError, KeyError):
        return "/"
