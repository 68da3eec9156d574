"""Episode replay: a real rollout in the real kitchen made compact, stored through storage/ on a
real SQLite file, served by the API (TestClient) with the operator's flag and note, and played in a
real viser server's kitchen with its play / pause and scrubber controls."""
from __future__ import annotations

import io
import json
import time
import zipfile

import numpy as np
import pytest
import websockets.asyncio.server as ws_server
from fastapi.testclient import TestClient

from app.api.application import create_app
from app.runs.trajectories import MAX_FRAMES, STEP_S, Trajectory, episode_trajectory
from app.viz import PracticeViewer
from app.viz.headless import viser_client
from app.viz.replay import EpisodeReplay, OfferedReplay
from core.events import EpisodeEnded
from sim.env import make_env
from storage import resets
from storage.db import make_engine, make_session_factory, upgrade
from tests.api_support import demo_cache_dir, free_port, operator_headers, settings_for, wait_for
from tests.episode_rows import finished_run, random_episode, renumbered

ELEMENTS = ["slider", "cabinet"]
STEPS = 200  # T, the appendix's episode length


def _stored_run(db_url: str, episode: EpisodeEnded) -> int:
    """A finished two-episode run in the database at `db_url`: `episode` with its trajectory, then a
    copy renumbered 2."""
    engine = make_engine(db_url)
    upgrade(engine)
    with make_session_factory(engine).begin() as s:
        run_id = finished_run(s, {"elements": ELEMENTS, "preset": "smoke", "episodes": 2},
                              [episode, renumbered(episode, 2)])
    engine.dispose()
    return run_id


@pytest.fixture(scope="module")
def episode() -> EpisodeEnded:
    """A full-length episode of a random policy toward goal 3, as the practice loop emits it."""
    return random_episode(ELEMENTS, steps=STEPS)


def test_a_trajectory_keeps_the_poses_in_a_few_kilobytes(episode):
    assert episode.states.shape == (STEPS + 1, 24 + 4 * len(ELEMENTS))
    assert "states" not in episode.to_dict()  # JSON consumers get the figures only
    trajectory = episode_trajectory(episode, len(ELEMENTS))
    assert trajectory.frames.dtype == np.float32 and trajectory.frames.shape[1] == 9 + len(ELEMENTS)
    assert len(trajectory.frames) <= MAX_FRAMES and trajectory.stride == 3
    np.testing.assert_array_equal(trajectory.frames[-1], np.r_[episode.states[-1, :9], episode.states[-1, 24:26]])
    np.testing.assert_array_equal(trajectory.arm[1], episode.states[3, :9])
    stored = trajectory.to_bytes()
    assert len(stored) < 4096, len(stored)
    again = Trajectory.from_bytes(trajectory.stride, stored)
    np.testing.assert_array_equal(again.frames, trajectory.frames)
    assert make_env(ELEMENTS).dt == pytest.approx(STEP_S)


@pytest.fixture(scope="module")
def api(tmp_path_factory, episode):
    """A real SQLite file holding one run with two episodes, written as the server writes them:
    episode 1 with its trajectory, episode 2 without one (an older server's)."""
    tmp_path = tmp_path_factory.mktemp("replay-api")
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    run_id = _stored_run(settings.db_url, episode)
    with TestClient(create_app(settings)) as client:
        yield client, operator_headers(settings), run_id


def test_the_api_serves_an_episode_with_its_trajectory(api, episode):
    client, _, run_id = api
    detail = client.get(f"/api/runs/{run_id}/episodes/1").json()
    assert (detail["index"], detail["steps"], detail["flagged"], detail["note"]) == (1, STEPS, False, None)
    trajectory = detail["trajectory"]
    assert trajectory["commanded_goal"] == 3 and trajectory["elements"] == ELEMENTS
    assert trajectory["stride"] == 3 and trajectory["step_s"] == pytest.approx(0.08)
    assert len(trajectory["arm_qpos"]) == len(trajectory["element_qpos"]) == 68
    np.testing.assert_allclose(trajectory["element_qpos"][-1], episode.states[-1, 24:26], rtol=1e-6)
    assert client.get(f"/api/runs/{run_id}/episodes/2").json()["trajectory"] is None
    missing = client.get(f"/api/runs/{run_id}/episodes/3")
    assert missing.status_code == 404 and missing.json()["detail"] == f"run {run_id} has no episode 3"
    assert client.get("/api/runs/999/episodes/1").json()["detail"] == "run 999 does not exist"
    assert client.get(f"/api/runs/{run_id}/episodes/0").status_code == 422
    replay = client.get(f"/api/runs/{run_id}/episodes/1/replay", follow_redirects=False)
    assert replay.status_code == 404 and "3D view is off" in replay.json()["detail"]


def test_an_operator_flags_an_episode_and_filters_the_flagged(api):
    client, headers, run_id = api
    url = f"/api/runs/{run_id}/episodes/2"
    assert client.patch(url, json={"flagged": True}).status_code == 401  # a change needs the token
    for bad in ({"flagged": "yes"}, {"flagged": None}, {"note": "x" * 2001}, {"colour": "red"}, [True]):
        refused = client.patch(url, json=bad, headers=headers)
        assert refused.status_code == 422 and refused.json()["detail"], bad
    marked = client.patch(url, json={"flagged": True, "note": "arm hit the cabinet"}, headers=headers)
    assert marked.status_code == 200 and (marked.json()["flagged"], marked.json()["note"]) == (True, "arm hit the cabinet")
    flagged = client.get(f"/api/runs/{run_id}/episodes", params={"flagged": "true"}).json()
    assert flagged["total"] == 1 and flagged["items"][0]["index"] == 2
    assert [e["index"] for e in client.get(f"/api/runs/{run_id}/episodes?flagged=false").json()["items"]] == [1]
    kept = client.patch(url, json={"flagged": False}, headers=headers).json()  # the note stays
    assert (kept["flagged"], kept["note"]) == (False, "arm hit the cabinet")
    assert client.get(f"/api/runs/{run_id}/episodes", params={"flagged": "true"}).json()["total"] == 0
    assert client.patch(f"/api/runs/{run_id}/episodes/9", json={"flagged": True}, headers=headers).status_code == 404


def test_viser_plays_pauses_and_scrubs_a_replay(episode):
    """A replay plays in the tab that opens it, with its own copy of the kitchen: a second tab on the
    same replay scrubs alone, and deleting the run takes the replay away."""
    trajectory = episode_trajectory(episode, len(ELEMENTS))
    stored = {("1", 1)}  # the episodes the source holds (a deleted run's are gone)

    def source(run_id: str, index: int) -> OfferedReplay | None:
        return OfferedReplay(f"run {run_id} · episode {index} (replay)", EpisodeReplay(
            ELEMENTS, trajectory, 3, [], [1, 0, 0, 0]), run_id) if (run_id, index) in stored else None

    viewer = PracticeViewer(port=0, rate_hz=30, replays=source)
    viewer.start()
    try:
        path = viewer.replay_path("1", 1)
        with viser_client(viewer.port, path), viser_client(viewer.port, path):
            deadline = time.monotonic() + 20
            while len(viewer.views) < 2 or any(v.controls is None or v.controls.replay.frame < 3 for v in viewer.views):
                assert time.monotonic() < deadline, "the replay did not play"  # playing: a frame every 3 × 0.08 s
                time.sleep(0.05)
            view, other = viewer.views
            controls, replay = view.controls, view.controls.replay
            assert view.shown == "run 1 · episode 1 (replay)" and replay is not other.controls.replay
            controls.toggle()
            paused_at = replay.frame
            time.sleep(4 * replay.frame_s)
            assert replay.frame == paused_at and controls.button.label == "Play"
            controls.scrubber.value = 40
            np.testing.assert_allclose(replay.env.data.qpos[:9], trajectory.arm[40], atol=1e-6)
            theta = [replay.env.data.qpos[e.qpos] for e in replay.task_space.element_specs]
            np.testing.assert_allclose(theta, trajectory.elements[40], atol=1e-6)
            moved = viewer.frames
            while viewer.frames < moved + 2:
                time.sleep(0.02)
            np.testing.assert_allclose(view.kitchen._sent_pos, replay.env.data.geom_xpos[view.kitchen.geom_ids],
                                       atol=1e-4)  # the scene shows the scrubbed frame
            assert other.controls.playing and other.controls.replay.frame != 40  # the other tab plays on
            for sent, shown in ((10**9, replay.n_frames - 1), (-5, 0), (12, 12)):  # any number a client sends
                controls.scrubber.value = sent
                assert replay.frame == shown and controls.scrubber.value == shown, sent
            controls.scrubber.value = replay.n_frames - 1
            controls.toggle()  # at the end, play starts over
            assert replay.frame == 0 and controls.playing
            viewer.forget("1")  # run 1 deleted: its replay goes with it, in every tab
            stored.clear()
            assert view.controls is None and view.shown is None and other.replay is None
        with viser_client(viewer.port, path):  # and from the source too: a new tab finds nothing to play
            deadline = time.monotonic() + 20
            while not viewer.views:
                assert time.monotonic() < deadline, "the client did not connect"
                time.sleep(0.05)
            assert viewer.views[0].controls is None
    finally:
        viewer.stop()


def test_the_replay_link_changes_no_viewer_and_is_rate_limited(tmp_path, tmp_path_factory, episode, monkeypatch):
    """GET …/replay (which any page's `<img>` can send) only redirects: it builds no replay (no
    kitchen) and changes no viewer; the tab that follows it builds its own from the stored episode.
    Per client (its token, else its address) and in all, the links are rate-limited (bursts of 2 and 3 here)."""
    monkeypatch.setattr(ws_server, "serve", ws_server.serve)  # the app's viser guard, undone after the test
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory), replays_per_minute=8,
                            replays_per_minute_in_all=12).model_copy(update={"viser": True, "viser_port": free_port()})
    run_id = _stored_run(settings.db_url, episode)
    built = []
    original = EpisodeReplay.__init__
    monkeypatch.setattr(EpisodeReplay, "__init__", lambda self, *a, **k: (built.append(1), original(self, *a, **k))[1])
    headers = operator_headers(settings)
    with TestClient(create_app(settings)) as client:
        viewer = client.app.state.viewer
        link = client.get(f"/api/runs/{run_id}/episodes/1/replay", follow_redirects=False)
        assert link.status_code == 307 and link.headers["location"].endswith(f"/replays/{run_id}/1")
        assert client.get(f"/api/runs/{run_id}/episodes/2/replay").status_code == 404  # no trajectory
        refused = client.get(f"/api/runs/{run_id}/episodes/1/replay", follow_redirects=False)
        assert refused.status_code == 429 and refused.headers["retry-after"].isdigit()
        assert "a minute per client" in refused.json()["detail"]
        assert client.get(f"/api/runs/{run_id}/episodes/1/replay", headers=headers,
                          follow_redirects=False).status_code == 307  # an operator's token is a client of its own
        overall = client.get(f"/api/runs/{run_id}/episodes/1/replay", headers=headers, follow_redirects=False)
        assert overall.status_code == 429 and "in all" in overall.json()["detail"]
        assert built == [] and viewer.views == []  # nothing built, no viewer changed
        with viser_client(viewer.port, viewer.replay_path(str(run_id), 1)):
            wait_for(lambda: viewer.views and viewer.views[0].controls, "the tab to build its replay", 30)
            (view,) = viewer.views
            assert view.shown == f"run {run_id} · episode 1 (replay)" and view.controls.replay.n_frames == 68
            assert built == [1]


def test_the_export_zips_what_the_run_recorded(api):
    client, headers, run_id = api
    for index, note in ((1, "first"), (2, "arm hit the cabinet")):
        client.patch(f"/api/runs/{run_id}/episodes/{index}", json={"note": note}, headers=headers)
    engine = make_engine(client.app.state.settings.db_url)
    with make_session_factory(engine).begin() as s:  # an auto-reset run's reset, acknowledged at once
        reset = resets.request_reset(s, run_id, 1, 2, 2, "scheduled: every 2 episodes")
        resets.acknowledge(s, run_id, reset.id, "auto")
    engine.dispose()
    client.patch(f"/api/runs/{run_id}", json={"name": "slider / cabinet: baseline?"}, headers=headers)
    response = client.get(f"/api/runs/{run_id}/export")
    assert response.status_code == 200 and response.headers["content-type"] == "application/zip"
    assert f'filename="dbap-run-{run_id}-slider-cabinet-baseline.zip"' in response.headers["content-disposition"]
    with zipfile.ZipFile(io.BytesIO(response.content)) as archive:
        files = sorted(archive.namelist())
        assert files == ["README.md", "config.json", "density.json", "episodes.jsonl", "evaluations.jsonl",
                         "faults.jsonl", "goal_states.json", "graph.json", "resets.jsonl", "resolved_config.json", "summary.json",
                         "trajectories.jsonl"]
        readme = archive.read("README.md").decode()
        assert all(f"| {name} |" in readme for name in files if name != "README.md")  # each file is described
        assert json.loads(archive.read("config.json"))["elements"] == ELEMENTS
        resolved = json.loads(archive.read("resolved_config.json"))
        assert resolved["practice"]["arm_home"] == "never" and resolved["preset"]["name"] == "smoke"
        assert resolved["practice"]["max_episode_steps"] == resolved["preset"]["max_episode_steps"]
        labels = json.loads(archive.read("goal_states.json"))
        assert [g["id"] for g in labels] == list(range(2 ** len(ELEMENTS)))
        summary = json.loads(archive.read("summary.json"))
        assert (summary["id"], summary["status"]) == (run_id, "finished")
        episodes = [json.loads(line) for line in archive.read("episodes.jsonl").splitlines()]
        assert [(e["index"], e["note"]) for e in episodes] == [(1, "first"), (2, "arm hit the cabinet")]
        trajectories = [json.loads(line) for line in archive.read("trajectories.jsonl").splitlines()]
        kept = {n: client.get(f"/api/runs/{run_id}/episodes/{n}").json()["trajectory"] for n in (1, 2)}
        assert [t["episode"] for t in trajectories] == [n for n, t in kept.items() if t is not None] == [1]
        assert {k: v for k, v in trajectories[0].items() if k != "episode"} == kept[1]  # as the API shows it
        assert json.loads(archive.read("density.json"))["episodes"] == [1, 2]
        assert archive.read("evaluations.jsonl") == b""
        (auto,) = [json.loads(line) for line in archive.read("resets.jsonl").splitlines()]
        assert auto["acknowledged_by"] == "auto" and 0 <= auto["waited_s"] < 5  # not null
    refused = client.get(f"/api/runs/{run_id}/export", params={"checkpoint": "true"})
    assert refused.status_code == 404 and refused.json()["detail"] == f"run {run_id} has no checkpoint on disk"
    assert client.get("/api/runs/999/export").status_code == 404
    assert not list((client.app.state.settings.data_dir / "exports").iterdir())  # each temporary zip is deleted
