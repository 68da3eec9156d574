"""viser's front door: the plain address (http://127.0.0.1:8080/, what the README gives) opens the
live run, or the newest run when none is live, and follows the next run that starts; every picker
lists the live runs first. Real viser server, real websocket clients (app/viz/headless.py)."""
from __future__ import annotations

import pytest

from app.viz import PracticeViewer
from app.viz.headless import viser_client
from core.events import Finished
from tests.test_viz import _loop_like, _wait, viewer  # noqa: F401 - viewer: the fixture, shared

pytestmark = pytest.mark.timeout(600)


def _newest_view(viewer: PracticeViewer, count: int):
    _wait(viewer, lambda: len(viewer.views) == count and viewer.views[-1].kitchen is not None)
    return viewer.views[-1]


def test_the_plain_address_opens_the_live_run_not_the_oldest_finished(viewer):
    viewer.watch("1", _loop_like("slider,cabinet"))  # the oldest: finished
    viewer.on_event("1", Finished(summary={}))
    viewer.watch("2", _loop_like("slider,cabinet,knob"))  # trains now
    viewer.watch("3", _loop_like("slider,cabinet"))  # stopped since
    viewer.ended("3", "stopped")
    with viser_client(viewer.port):
        view = _newest_view(viewer, 1)
        assert view.shown == "2" and len(view.graph.nodes) == 8
        assert view.picker.options == ("run 2", "run 1", "run 3")  # live first, then the ended ones
        assert view.picker.value == "run 2" and "**Run 2** — practising" in view.status.content


def test_with_no_live_run_the_newest_opens_and_the_next_run_to_start_follows(viewer):
    viewer.watch("1", _loop_like("slider,cabinet"))
    viewer.watch("2", _loop_like("slider,cabinet"))
    for run in ("1", "2"):
        viewer.ended(run, "finished")
    with viser_client(viewer.port), viser_client(viewer.port):
        _wait(viewer, lambda: len(viewer.views) == 2 and all(v.kitchen is not None for v in viewer.views))
        following, picking = viewer.views
        assert following.shown == picking.shown == "2"  # the newest, none being live
        picking.picker.value = "run 1"  # its operator picks: this tab no longer follows
        _wait(viewer, lambda: picking.shown == "1")
        viewer.watch("3", _loop_like("slider,cabinet,knob"))  # a new run's worker starts
        _wait(viewer, lambda: following.graph is not None and len(following.graph.nodes) == 8)
        assert following.shown == "3" and picking.shown == "1"
        assert following.picker.options == ("run 3", "run 1", "run 2")
        viewer.watch("4", _loop_like("slider,cabinet"))  # a second live run: the tab stays on its live one
        _wait(viewer, lambda: len(following.picker.options) == 4)
        assert following.shown == "3"


def test_a_tab_opened_on_a_run_stays_on_it_when_another_starts(viewer):
    viewer.watch("1", _loop_like("slider,cabinet"))
    viewer.ended("1", "failed")
    with viser_client(viewer.port, viewer.run_path("1")):
        view = _newest_view(viewer, 1)
        viewer.watch("2", _loop_like("slider,cabinet"))
        _wait(viewer, lambda: len(view.picker.options) == 2)
        assert view.shown == "1" and view.picker.options == ("run 2", "run 1")
        assert "**Run 1** — failed" in view.status.content


def test_the_tabs_together_are_drawn_at_most_draws_per_s_and_a_tab_past_max_tabs_gets_no_view():
    """The view's cost is bounded however many tabs open: 2 tabs asking 30 Hz each share 20 frames
    a second; a third tab past max_tabs=2 gets a line that says so, no scene, no frames."""
    import time

    viewer = PracticeViewer(port=0, rate_hz=30, draws_per_s=20, max_tabs=2)
    viewer.start()
    try:
        viewer.watch("1", _loop_like("slider,cabinet"))
        with viser_client(viewer.port), viser_client(viewer.port):
            _wait(viewer, lambda: len(viewer.views) == 2 and all(v.kitchen is not None for v in viewer.views))
            with viser_client(viewer.port):
                _wait(viewer, lambda: len(viewer.turned_away) == 1)
                assert len(viewer.views) == 2
                drawn, started = viewer.draws, time.monotonic()
                time.sleep(3.0)
                per_s = (viewer.draws - drawn) / (time.monotonic() - started)
                assert 2 < per_s <= 22, per_s  # not 2 × 30
            _wait(viewer, lambda: not viewer.turned_away)
    finally:
        viewer.stop()


def test_the_servers_plain_viser_address_shows_the_run_that_trains(tmp_path, tmp_path_factory, monkeypatch):
    """`dbap serve`'s 3D view, real runs: one finished, then another training: a tab on the plain
    address shows the one that trains, and lists it first."""
    import websockets.asyncio.server as ws_server
    from fastapi.testclient import TestClient

    from app.api.application import create_app
    from tests.api_support import SMOKE_RUN, demo_cache_dir, free_port, operator_headers, settings_for, wait_for

    monkeypatch.setattr(ws_server, "serve", ws_server.serve)  # the app's viser guard, undone after the test
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory)).model_copy(
        update={"viser": True, "viser_port": free_port()})
    with TestClient(create_app(settings), headers=operator_headers(settings)) as client:
        viewer = client.app.state.viewer
        done = client.post("/api/runs", json={**SMOKE_RUN, "auto_reset": True}).json()["id"]
        wait_for(lambda: client.get(f"/api/runs/{done}").json()["status"] == "finished", "the first run to finish", 240)
        training = client.post("/api/runs", json={**SMOKE_RUN, "episodes": 400, "auto_reset": True}).json()["id"]
        wait_for(lambda: str(training) in viewer._watched(), "the second run's kitchen in the view", 240)
        try:
            with viser_client(viewer.port):
                _wait(viewer, lambda: len(viewer.views) == 1 and viewer.views[0].kitchen is not None, 60)
                view = viewer.views[0]
                assert view.shown == str(training)
                assert view.picker.options[0] == f"run {training}" and f"run {done}" in view.picker.options
                assert f"**Run {training}** — practising" in view.status.content
        finally:
            client.post(f"/api/runs/{training}/stop")
            wait_for(lambda: client.get(f"/api/runs/{training}").json()["status"] == "stopped", "the stop", 60)
