"""The viser views with the real kitchen env, the real task graph and a real viser server;
the browser test drives /usr/bin/chromium headless, offline."""
from __future__ import annotations

import io
import logging
import threading
import time
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from PIL import Image

from app.viz import PracticeViewer
from app.viz.client_view import ClientView
from app.viz.headless import viser_client
from app.viz.scene import HIGHLIGHT_RGB, geom_rgba
from core.density import entropy_bits
from core.events import EpisodeEnded, Evaluated, ResetDone, SetupDue
from core.graph import TaskGraph
from sim.elements import ELEMENTS
from sim.env import make_env

pytestmark = pytest.mark.timeout(120)


def _loop_like(elements: str) -> SimpleNamespace:
    """What the viewer reads of a PracticeLoop: env (MuJoCo model/data), graph, task space, states."""
    env = make_env(elements)
    k = len(env.task_space.elements)
    graph = TaskGraph.from_goal_sequence([0, 1, 0, 2, 0] if k == 2 else [0, 1, 3, 7, 3, 1, 0], 2 ** k)
    return SimpleNamespace(env=env, graph=graph, task_space=env.task_space, current_state=0, commanded_goal=None)


def _wait(viewer: PracticeViewer, condition, timeout: float = 10.0) -> None:
    """Let the update thread draw at least two frames after `condition` holds (or fail)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "viewer did not get there in time"
        time.sleep(0.02)
    frames = viewer.frames
    while viewer.frames < frames + 2:
        assert time.monotonic() < deadline, "update thread stalled"
        time.sleep(0.02)


@pytest.fixture
def viewer():
    v = PracticeViewer(port=0, rate_hz=30)
    v.start()
    yield v
    v.stop()


def _view(viewer: PracticeViewer, count: int = 1) -> ClientView:
    """The newest of `count` connected clients' views, once it has drawn its kitchen."""
    _wait(viewer, lambda: len(viewer.views) == count and viewer.views[-1].kitchen is not None)
    return viewer.views[-1]


@pytest.fixture
def watched(viewer):
    """A run watched, and one viser client (a tab opened on the plain address) showing it."""
    loop = _loop_like("slider,cabinet")
    viewer.watch("r1", loop)
    with viser_client(viewer.port):
        yield viewer, loop, _view(viewer)


def _scene_names(view: ClientView) -> set[str]:
    return {name for name, h in view.client.scene._handle_from_node_name.items() if not h._impl.removed}


def test_server_on_free_port_and_one_node_per_visual_geom_and_goal_state(watched):
    viewer, loop, view = watched
    model = loop.env.model
    visual = [g for g in range(model.ngeom) if model.geom_group[g] in (0, 1, 2)]
    assert viewer.port > 0 and viewer.port != 8080
    assert len(visual) == 118  # gymnasium-robotics 1.4.2 kitchen: floor, Franka and kitchen visuals
    names = _scene_names(view)
    assert {f"/kitchen/geom_{g}" for g in visual} <= names
    assert not any(n.startswith("/kitchen/geom_") and int(n.rsplit("_", 1)[1]) not in visual for n in names)
    assert sorted(n for n in names if n.startswith("/graph/states/")) == sorted(f"/graph/states/state_{g}" for g in range(4))
    assert [lab.text for lab in view.graph.labels] == [f"{g}: {loop.task_space.label(g)}" for g in range(4)]
    assert view.graph.labels[1].text == "1: slider open · cabinet closed"


def test_pose_update_moves_the_slider_door_and_nothing_static(watched):
    viewer, loop, view = watched
    model, data = loop.env.model, loop.env.data
    door = next(s for s in view.kitchen.element_slots["slider"])
    counter = next(s for s, g in enumerate(view.kitchen.geom_ids)
                   if model.body(model.geom_bodyid[g]).name == "counters")
    before_door = view.kitchen.nodes[door].position.copy()
    before_counter = view.kitchen.nodes[counter].position.copy()
    data.qpos[ELEMENTS["slider"].qpos] = 0.3
    mujoco.mj_forward(model, data)
    expected = np.array(data.geom_xpos[view.kitchen.geom_ids[door]])
    _wait(viewer, lambda: True)
    after = view.kitchen.nodes[door].position
    assert np.linalg.norm(after - before_door) == pytest.approx(0.3, abs=0.01)  # the slide moves along one axis
    np.testing.assert_allclose(after, expected, atol=1e-6)
    np.testing.assert_array_equal(view.kitchen.nodes[counter].position, before_counter)


def test_commanded_goal_highlights_its_target_element_with_a_ghost(watched):
    viewer, loop, view = watched
    kitchen = view.kitchen
    loop.commanded_goal = 1  # slider open, from state 0: the slider is the target
    _wait(viewer, lambda: True)
    slider, cabinet = kitchen.element_slots["slider"], kitchen.element_slots["cabinet"]
    assert all(tuple(kitchen.nodes[s].color) == HIGHLIGHT_RGB for s in slider)
    base = [tuple(int(c) for c in np.round(255 * geom_rgba(loop.env.model, int(kitchen.geom_ids[s]))[:3])) for s in cabinet]
    assert [tuple(kitchen.nodes[s].color) for s in cabinet] == base
    assert len(kitchen._ghost_nodes) == len(slider)
    ghost_shift = kitchen._ghost_nodes[0].position - kitchen.nodes[slider[0]].position
    assert np.linalg.norm(ghost_shift) == pytest.approx(ELEMENTS["slider"].open, abs=0.01)  # drawn at θ_open
    assert tuple(view.graph.nodes[1].color) == HIGHLIGHT_RGB
    loop.commanded_goal, loop.current_state = 2, 2  # reached: nothing left to move
    _wait(viewer, lambda: True)
    assert all(tuple(kitchen.nodes[s].color) != HIGHLIGHT_RGB for s in slider + cabinet)
    assert kitchen._ghost_nodes == []


def test_events_feed_curves_graph_and_path(watched):
    viewer, loop, view = watched
    density = [0, 0, 0, 0]
    for episode, (start, end) in enumerate([(0, 1), (1, 3), (3, 2), (2, 0)], start=1):
        loop.graph.add_practice_transition(start, end)
        density[end] += 1
        viewer.on_event("r1", EpisodeEnded(episode, end, start, end, True, -3.0, 80, entropy_bits(density),
                                           list(density), episode // 3, 80 * episode, 80 * episode, 1.0))
    viewer.on_event("r1", ResetDone(4, 2))
    viewer.on_event("r1", Evaluated(4, 0.5, 2.0).to_dict())  # dicts (replayed from storage) work too
    viewer.show_path("r1", [0, 1, 3])
    _wait(viewer, lambda: True)
    episodes, entropy, ceiling = view.curves.entropy.data
    np.testing.assert_array_equal(episodes, [1, 2, 3, 4])
    assert entropy[-1] == pytest.approx(2.0) and set(ceiling) == {2.0}  # log2(2^2)
    np.testing.assert_array_equal(view.curves.success.data[1], [0.5])
    np.testing.assert_array_equal(view.curves.resets.data[1], [0, 0, 1, 1, 2])
    arrows = [h for n, h in view.client.scene._handle_from_node_name.items()
              if n.startswith("/graph/edges/") and not h._impl.removed]
    assert sum(len(h.points) for h in arrows) == len(loop.graph.edges()) == 6
    labels = {n: h for n, h in view.client.scene._handle_from_node_name.items()
              if n.startswith("/graph/edge_counts/") and not h._impl.removed}
    edge = next(e for e in loop.graph.edges() if (e["source"], e["target"]) == (0, 1))
    assert labels["/graph/edge_counts/0_1"].text == (f"d{edge['demo_count']} p{edge['practice_count']} "
                                                     f"p̂ {edge['p_hat']:.2f}")
    assert view.graph._path_node is not None and len(view.graph._path_node.points) == 2
    assert "entropy 2.00 / 2 bits" in view.status.content


ROBOT_LINK = {"name": "kitchen", "robot_id": "kitchen-sim", "session_id": "a1b2c3d4e5", "simulated": False,
              "control_rate_hz": 12.5, "state": "connected", "since": "2025-01-01T14:02:05+00:00",
              "rtt_p50_ms": 1.25, "rtt_p99_ms": 3.5, "steps": 40, "reads": 0,
              "reading": [{"element": "slider", "value": 0.01, "open": False},
                          {"element": "cabinet", "value": 0.0, "open": False}]}


def test_a_robot_runs_link_and_pending_setup_show_beside_its_kitchen(watched):
    """The robot line names the robot, its link and round trip; a pending setup marks the goal state to
    set on the graph and the elements to move in the kitchen, until it is acknowledged."""
    viewer, loop, view = watched
    assert not view.robot_line.visible  # a run in process has no robot line
    viewer.robot_link("r1", ROBOT_LINK)
    _wait(viewer, lambda: view.robot_line.visible)
    assert "**Robot kitchen** (kitchen-sim)" in view.robot_line.content
    assert "link connected since 14:02:05 UTC" in view.robot_line.content
    assert "round trip 1.2 / 3.5 ms" in view.robot_line.content
    assert view.graph.target is None
    viewer.setup("r1", SetupDue(episode=3, goal_state=1, label="slider open · cabinet closed", attempt=2, reading=0,
                                reason="the robot reads slider closed · cabinet closed, not slider open · cabinet closed"))
    _wait(viewer, lambda: view.graph.target == 1)
    assert "**Set the scene to: slider open · cabinet closed** — the robot reads slider closed · cabinet closed" \
        in view.robot_line.content
    assert "asked again: the robot reads slider closed" in view.robot_line.content
    assert "/graph/setup/cage" in _scene_names(view)
    slider = view.kitchen.element_slots["slider"]
    assert all(tuple(view.kitchen.nodes[s].color) == HIGHLIGHT_RGB for s in slider)  # the element to move
    assert len(view.kitchen._ghost_nodes) == len(slider)  # where it goes
    viewer.robot_link("r1", {**ROBOT_LINK, "reads": 1, "state": "unreachable"})  # the human moved it
    _wait(viewer, lambda: "✓" in view.robot_line.content)
    assert "link **unreachable**" in view.robot_line.content
    assert all(tuple(view.kitchen.nodes[s].color) != HIGHLIGHT_RGB for s in slider)
    viewer.setup("r1", None)  # acknowledged
    _wait(viewer, lambda: view.graph.target is None)
    assert "Set the scene" not in view.robot_line.content
    assert "/graph/setup/cage" not in _scene_names(view)
    viewer.robot_link("r9", ROBOT_LINK)  # a run the viewer does not watch: ignored
    viewer.setup("r9", None)


def test_run_picker_switches_the_shown_run(watched):
    viewer, _, view = watched
    viewer.watch("r2", _loop_like("slider,cabinet,knob"))
    assert view.picker.options == ("run r1", "run r2") and view.shown == "r1"
    viewer.rename("r2", "three elements")  # PATCH /api/runs/{id} names it: the picker lists it by its name
    assert view.picker.options == ("run r1", "run r2 · three elements")
    view.picker.value = "run r2 · three elements"  # what a click in the GUI does
    _wait(viewer, lambda: view.graph is not None and len(view.graph.nodes) == 8)
    assert view.shown == "r2"
    assert "knob" in view.kitchen.element_slots
    with pytest.raises(ValueError, match="goal states 0..7"):
        viewer.show_path("r2", [0, 8])
    viewer.forget("r2")
    _wait(viewer, lambda: view.graph is not None and len(view.graph.nodes) == 4)
    assert view.shown == "r1"


def test_every_client_shows_its_own_run_and_picks_alone(watched):
    """Two tabs, two runs: what one tab picks changes nothing in the other (viser's per-client
    scene and GUI), and a tab opened for a run not watched yet says so, then shows it once it is."""
    viewer, _, first = watched
    viewer.watch("r2", _loop_like("slider,cabinet,knob"))
    with viser_client(viewer.port, viewer.run_path("r2")), viser_client(viewer.port, viewer.run_path("r3")):
        _wait(viewer, lambda: len(viewer.views) == 3 and viewer.views[1].kitchen is not None)
        second, waiting = viewer.views[1:]
        assert (first.shown, second.shown, waiting.shown) == ("r1", "r2", None)
        assert len(second.graph.nodes) == 8 and len(first.graph.nodes) == 4
        assert second.picker.value == "run r2" and first.picker.value == "run r1"
        assert "Run r3** has no 3D scene yet" in waiting.status.content and waiting.kitchen is None
        second.picker.value = "run r1"  # a click in the second tab's picker
        _wait(viewer, lambda: second.graph is not None and len(second.graph.nodes) == 4)
        first.picker.value = "run r2"
        _wait(viewer, lambda: first.graph is not None and len(first.graph.nodes) == 8)
        assert (first.shown, second.shown) == ("r2", "r1") and len(second.graph.nodes) == 4
        assert second.client.scene is not first.client.scene
        viewer.watch("r3", _loop_like("slider,cabinet"))  # its worker started
        _wait(viewer, lambda: waiting.kitchen is not None)
        assert waiting.shown == "r3" and (first.shown, second.shown) == ("r2", "r1")
        assert "**Run r3** — practising" in waiting.status.content
    _wait(viewer, lambda: len(viewer.views) == 1)  # the closed tabs' views are gone
    assert viewer.views == [first]
    assert viewer.link("http://127.0.0.1:8080/", viewer.run_path("7")) == (
        "http://127.0.0.1:8080/?websocket=ws://127.0.0.1:8080/runs/7")
    assert viewer.link("https://lab.example/viser/", "/runs/7") == (
        "https://lab.example/viser/?websocket=wss://lab.example/viser/runs/7")


def test_update_thread_survives_a_practice_thread_stepping_the_sim(watched, caplog):
    viewer, loop, view = watched
    view.rate_hz = 60.0
    stop, steps = threading.Event(), [0]

    def practice() -> None:
        rng = np.random.default_rng(0)
        while not stop.is_set():
            loop.env.step(rng.uniform(-1, 1, 9))
            steps[0] += 1

    with caplog.at_level(logging.ERROR, logger="app.viz.viewer"):
        worker = threading.Thread(target=practice)
        worker.start()
        frames = viewer.frames
        time.sleep(1.5)
        stop.set()
        worker.join()
    assert steps[0] > 20 and viewer.frames > frames + 20
    assert not [r for r in caplog.records if "frame failed" in r.getMessage()]


def test_a_tab_whose_frames_fail_is_logged_once_and_stops_no_other(watched, caplog):
    """Whatever one view's frame raises, every frame, is one log line with its traceback; the thread
    and the other tabs go on."""
    viewer, _, view = watched
    with viser_client(viewer.port):
        other = _view(viewer, 2)
        failed = []

        def broken(now: float) -> None:
            failed.append(now)
            raise RuntimeError("a torn read")

        view.frame = broken
        with caplog.at_level(logging.ERROR, logger="app.viz.viewer"):
            drawn = other.next_at
            _wait(viewer, lambda: len(failed) > 5 and other.next_at > drawn)
        logged = [r for r in caplog.records if "frame failed" in r.getMessage()]
        assert len(logged) == 1 and logged[0].exc_info is not None
        assert viewer._thread.is_alive()


def test_runs_watched_before_start_are_in_the_picker():
    viewer = PracticeViewer(port=0)
    viewer.watch("early", _loop_like("slider,cabinet"))
    viewer.start()
    try:
        with viser_client(viewer.port):
            view = _view(viewer)
            assert view.picker.options == ("run early",) and view.picker.value == "run early"
    finally:
        viewer.stop()


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="rate_hz"):
        PracticeViewer(rate_hz=0)
    with pytest.raises(RuntimeError, match="not started"):
        PracticeViewer().port


def _scene_colours(png: bytes) -> int:
    """Distinct colours in the 3D canvas, clear of the GUI panel: an empty viser scene gives 1 here
    (measured: plain white once the software-rendering notice is dismissed), the kitchen thousands."""
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))[200:700, 300:900]
    return len(np.unique(pixels.reshape(-1, 3), axis=0))


def test_headless_chromium_renders_the_kitchen_offline(watched):
    from app.viz.snapshot import capture

    viewer, _, view = watched
    shot = capture(viewer.url, settle_s=1.0, ready=lambda png: _scene_colours(png) > 2000, timeout_s=60.0)
    assert shot.blocked == []  # nothing asked for a host other than the viser server
    assert shot.requested and all(viewer.url in u for u in shot.requested)
    assert _scene_colours(shot.png) > 2000
