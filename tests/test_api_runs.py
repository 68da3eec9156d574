"""The REST API with FastAPI's TestClient against a real SQLite file and real small practice runs
(smoke preset, one element): episodes stored, a reset pending until acknowledged, 409 on a second
ack, validation and not-found answers, history pagination and filters, delete rules, planning and
long-horizon queries."""
from __future__ import annotations

import io
import json
import re
import threading
import time
import zipfile

import pytest
from fastapi.testclient import TestClient

from app.api.application import create_app
from app.viz.headless import viser_client
from tests.api_support import (SMOKE_RUN, WebhookReceiver, answered_query, demo_cache_dir, free_port, operator_headers,
                               settings_for, wait_for)

START_S = 180  # a run's worker process imports torch and MuJoCo and builds the run: slow on 2 loaded cores


@pytest.fixture
def client(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    with TestClient(create_app(settings), headers=operator_headers(settings)) as c:
        yield c


def _run(client: TestClient, run_id: int) -> dict:
    response = client.get(f"/api/runs/{run_id}")
    assert response.status_code == 200, response.text
    return response.json()


def _pending(client: TestClient, run_id: int) -> list[dict]:
    page = client.get("/api/resets", params={"status": "pending", "run_id": run_id}).json()
    return page["items"]


@pytest.fixture
def notified(tmp_path, tmp_path_factory):
    """A server whose DBAP_NOTIFY_URL is a local receiver; yields the client and the receiver."""
    receiver = WebhookReceiver()
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory),
                            notify_url=f"http://127.0.0.1:{receiver.server_port}/hook")
    with TestClient(create_app(settings), headers=operator_headers(settings)) as c:
        yield c, receiver
    receiver.shutdown()


def test_a_dead_receiver_never_holds_the_publisher():
    """Nothing listens at the URL: offering notifications returns at once (the bus's publisher, a
    run's pipe thread, never waits on the network); they are tried, given up, and stopping is quick."""
    from app.api.bus import EventBus
    from app.api.notify import Notifier

    bus, notifier = EventBus(), Notifier([], f"http://127.0.0.1:{free_port()}/hook", "http://127.0.0.1:8000/",
                                         retry_delays_s=(0.05,))
    bus.listen(notifier.offer)
    notifier.start()
    reset = {"id": 1, "run_id": 1, "episode": 2, "reason": None, "acknowledged_by": None}
    started = time.monotonic()
    for _ in range(50):
        bus.publish("reset_due", reset)
        bus.publish("episode_ended", {"run_id": 1})  # not a reset: not sent
    assert time.monotonic() - started < 0.5
    time.sleep(0.5)
    started = time.monotonic()
    notifier.stop()
    assert time.monotonic() - started < 3 and notifier.sent == 0


def test_run_waits_for_reset_until_acknowledged(notified):
    """...and DBAP_NOTIFY_URL is told of the reset once, with an event_id, though its receiver failed
    the first POST (a 5xx: surely not delivered, so tried again); its acknowledgement needs no human
    and is not sent."""
    client, receiver = notified
    response = client.post("/api/runs", json=SMOKE_RUN)
    assert response.status_code == 201, response.text
    run = response.json()
    assert run["status"] in ("queued", "running") and run["config"]["elements"] == ["slider"]
    run_id = run["id"]

    reset = wait_for(lambda: _pending(client, run_id), "the first reset to become pending", START_S)[0]
    assert reset["run_id"] == run_id and reset["status"] == "pending" and reset["acknowledged_at"] is None
    assert reset["episode"] == 2 and reset["episodes_since_last"] == 2 and reset["number"] == 1
    assert reset["reason"] == "scheduled: every 2 episodes" and reset["waited_s"] >= 0
    due = wait_for(lambda: receiver.bodies and receiver.bodies[0], "the webhook to be told", 10)  # retried after 0.5 s
    page = f"http://127.0.0.1:8000/#/runs/{run_id}"
    assert due == {"event": "reset_due", "run_id": run_id, "reset_id": reset["id"], "episode": 2, "kind": "reset",
                   "reason": "scheduled: every 2 episodes", "acknowledged_by": None, "url": page,
                   "text": f"Reset needed: run #{run_id} waits after episode 2 (scheduled: every 2 episodes). {page}",
                   "event_id": f"reset_due:{reset['id']}"}
    run = _run(client, run_id)
    assert run["status"] == "waiting_for_reset" and run["pending_reset"]["id"] == reset["id"]
    assert run["pending_reset"]["reason"] == "scheduled: every 2 episodes"
    assert (run["phase"], run["phase_progress"], run["eta_s"]) == ("waiting_for_reset", {"done": 2, "total": 4, "phase": "practising"}, None)
    assert run["elapsed_s"] > 0
    episodes = client.get(f"/api/runs/{run_id}/episodes").json()
    assert episodes["total"] == 2 and [e["index"] for e in episodes["items"]] == [1, 2]
    time.sleep(1.0)  # the run really waits: no episode without the operator
    assert _run(client, run_id)["episodes"] == 2
    assert client.delete(f"/api/runs/{run_id}").status_code == 409  # not while it waits

    ack = client.post(f"/api/runs/{run_id}/resets/{reset['id']}/ack")
    assert ack.status_code == 200, ack.text
    assert ack.json()["status"] == "acknowledged" and ack.json()["acknowledged_by"] == "tester"  # the token's name
    again = client.post(f"/api/runs/{run_id}/resets/{reset['id']}/ack")
    assert again.status_code == 409  # the losing tab is told who won, and when
    assert re.search(r"already acknowledged by tester at \d{4}-\d\d-\d\dT", again.json()["detail"]), again.text
    time.sleep(0.5)  # an acknowledgement's notice would have come by now
    assert len(receiver.bodies) == 1 and receiver.refused == 1 and client.app.state.notifier.sent == 1

    run = wait_for(lambda: (r := _run(client, run_id))["status"] == "finished" and r, "the run to finish", 120)
    assert run["episodes"] == 4 and run["human_resets"] == 1 and run["pending_reset"] is None
    assert run["started_at"] and run["finished_at"] and run["success_rate"] is not None
    assert _pending(client, run_id) == []
    all_resets = client.get("/api/resets", params={"run_id": run_id}).json()
    assert all_resets["total"] == 1 and all_resets["items"][0]["acknowledged_at"]
    history = client.get(f"/api/runs/{run_id}/resets").json()
    assert history["total"] == 1 and history["items"][0]["acknowledged_by"] == "tester"
    assert history["items"][0]["waited_s"] >= 1.0  # the run waited (at least the second slept above)
    assert client.get(f"/api/runs/{run_id}/resets", params={"offset": 1}).json() == {"items": [], "total": 1}
    assert client.get("/api/runs/999/resets").status_code == 404
    assert (run["phase"], run["phase_progress"], run["eta_s"]) == ("finished", None, None)

    episodes = client.get(f"/api/runs/{run_id}/episodes", params={"offset": 1, "limit": 2}).json()
    assert episodes["total"] == 4 and [e["index"] for e in episodes["items"]] == [2, 3]
    replay = client.get(f"/api/runs/{run_id}/episodes/4").json()  # the worker sent each episode's replay
    frames = -(-(replay["steps"] + 1) // replay["trajectory"]["stride"])
    assert len(replay["trajectory"]["arm_qpos"]) in (frames, frames + 1)
    assert replay["trajectory"]["commanded_goal"] == replay["commanded_goal"]
    export = client.get(f"/api/runs/{run_id}/export", params={"checkpoint": "true"})
    assert export.status_code == 200, export.text
    with zipfile.ZipFile(io.BytesIO(export.content)) as archive:  # the latest checkpoint's files come along
        names = archive.namelist()
        assert {"checkpoint/ep_000004/agent.pt", "checkpoint/ep_000004/replay.npz", "checkpoint/ep_000004/state.json",
                "resets.jsonl", "episodes.jsonl"} <= set(names)
        assert json.loads(archive.read("checkpoint/ep_000004/state.json"))["episode"] == 4
        assert len(archive.read("episodes.jsonl").splitlines()) == 4
        assert json.loads(archive.read("resets.jsonl"))["acknowledged_by"] == "tester"
    density = client.get(f"/api/runs/{run_id}/density").json()
    assert density["episodes"] == [1, 2, 3, 4] and len(density["entropy"]) == 4
    assert density["max_entropy"] == 1.0 and sum(density["density"]) == 4
    assert all(0.0 <= h <= 1.0 for h in density["entropy"])
    graph = client.get(f"/api/runs/{run_id}/graph").json()
    assert [n["id"] for n in graph["nodes"]] == [0, 1] and all(n["label"] for n in graph["nodes"])
    assert {(e["source"], e["target"]) for e in graph["edges"] if e["demo_count"]} == {(0, 1), (1, 0)}
    assert graph["current_state"] == run["current_state"] and graph["commanded_goal"] == run["commanded_goal"]
    evaluations = client.get(f"/api/runs/{run_id}/evaluations").json()
    assert evaluations["total"] == 1 and evaluations["items"][0]["episode"] == 4
    assert {(t["start"], t["goal"]) for t in evaluations["items"][0]["tasks"]} == {(0, 1), (1, 0)}

    plan = client.post(f"/api/runs/{run_id}/plan", json={"start": 0, "goal": 1})
    assert plan.status_code == 200 and plan.json()["subgoals"] == [1] and plan.json()["path_length"] == 1
    assert client.post(f"/api/runs/{run_id}/plan", json={"start": 1, "goal": 1}).json()["subgoals"] == []
    out_of_range = client.post(f"/api/runs/{run_id}/plan", json={"start": 0, "goal": 2})
    assert out_of_range.status_code == 422 and "0..1" in out_of_range.json()["detail"]

    done = answered_query(client, run_id, 1, 0, "the long-horizon query")
    assert done["status"] == "done", done["error"]
    assert isinstance(done["success"], bool) and done["path"][0] == 1 and done["subgoals"][-1] == 0
    assert done["path_length"] == len(done["subgoals"]) and done["finished_at"]
    assert client.get(f"/api/runs/{run_id}/long-horizon/999").status_code == 404

    assert client.delete(f"/api/runs/{run_id}").status_code == 204
    assert client.get(f"/api/runs/{run_id}").status_code == 404
    assert client.get("/api/resets", params={"run_id": run_id}).json()["total"] == 0


def test_bad_input_and_unknown_ids(client):
    bad = client.post("/api/runs", json={**SMOKE_RUN, "elements": ["spoon"]})
    assert bad.status_code == 422 and "unknown element" in bad.json()["detail"]
    assert bad.json()["errors"][0]["loc"] == ["body", "elements"]
    for body, word in (({**SMOKE_RUN, "reset_every": 0}, "reset_every"), ({**SMOKE_RUN, "colour": "red"}, "colour"),
                       ({**SMOKE_RUN, "dataset": "/no/such/demos.npz"}, "dataset"),
                       ({**SMOKE_RUN, "learner": "ppo"}, "learner"), ({**SMOKE_RUN, "demo_fraction": 2.0}, "demo_fraction"),
                       ({**SMOKE_RUN, "retry_action": "random"}, "retry_action"),
                       ({**SMOKE_RUN, "learner": "awac", "anchor_weight": 1.0}, "anchor_weight"),
                       ({**SMOKE_RUN, "preset": "paper", "anchor_weight": 1.0}, "anchor_weight")):  # paper's AWAC
        response = client.post("/api/runs", json=body)
        assert response.status_code == 422 and word in response.json()["detail"], response.text
    assert client.get("/api/runs").json() == {"items": [], "total": 0}  # nothing was started
    for method, url in (("GET", "/api/runs/42"), ("GET", "/api/runs/42/episodes"), ("GET", "/api/runs/42/graph"),
                        ("GET", "/api/runs/42/density"), ("GET", "/api/runs/42/evaluations"),
                        ("POST", "/api/runs/42/pause"), ("POST", "/api/runs/42/stop"), ("DELETE", "/api/runs/42"),
                        ("POST", "/api/runs/42/resets/1/ack")):
        response = client.request(method, url)
        assert response.status_code == 404 and "42" in response.json()["detail"], (method, url, response.text)
    assert client.post("/api/runs/42/plan", json={"start": 0, "goal": 1}).status_code == 404
    assert client.get("/api/runs", params={"status": "sleeping"}).status_code == 422
    assert client.get("/api/runs", params={"limit": 0}).status_code == 422
    assert client.get("/api/runs/0").status_code == 422
    assert client.get("/api/info").json()["viser"] is False


def test_queue_history_pause_stop_and_delete(client):
    """One run trains (max_concurrent_runs=1), the others queue; history pages and filters; a run
    paused while it waits for a reset stays put after the ack until resumed."""
    long_run = {**SMOKE_RUN, "episodes": 500}
    ids = [client.post("/api/runs", json=long_run).json()["id"] for _ in range(3)]
    running = wait_for(lambda: client.get("/api/runs", params={"status": "running"}).json()["items"], "a running run")
    assert [r["id"] for r in running] == [ids[0]]
    queued = client.get("/api/runs", params={"status": "queued"}).json()
    assert queued["total"] == 2 and [r["id"] for r in queued["items"]] == [ids[2], ids[1]]  # newest first
    assert {r["phase"] for r in queued["items"]} == {"queued"}
    first_page = client.get("/api/runs", params={"limit": 2}).json()
    second_page = client.get("/api/runs", params={"limit": 2, "offset": 2}).json()
    assert first_page["total"] == second_page["total"] == 3
    assert [r["id"] for r in first_page["items"] + second_page["items"]] == ids[::-1]
    assert client.post(f"/api/runs/{ids[1]}/pause").status_code == 409  # queued: nothing to pause

    reset = wait_for(lambda: _pending(client, ids[0]), "the first reset", START_S)[0]
    paused = client.post(f"/api/runs/{ids[0]}/pause").json()
    assert paused["status"] == paused["phase"] == "paused" and paused["pending_reset"]["id"] == reset["id"]
    assert client.post(f"/api/runs/{ids[0]}/resets/{reset['id']}/ack").status_code == 200
    time.sleep(2.0)  # acknowledged, but paused: the reset happens and no episode starts
    run = _run(client, ids[0])
    assert run["status"] == "paused" and run["episodes"] == 2 and run["human_resets"] == 1
    assert client.post(f"/api/runs/{ids[0]}/resume").json()["status"] == "running"
    wait_for(lambda: _run(client, ids[0])["episodes"] > 2, "the resumed run to practice", 120)
    answered = answered_query(client, ids[0], 1, 0,  # the worker's policy
                              "the training run's worker to answer the long-horizon query")
    assert answered["status"] == "done", answered["error"]
    assert answered["path"][0] == 1 and answered["path_length"] == len(answered["subgoals"])

    stopped = client.post(f"/api/runs/{ids[2]}/stop").json()
    assert stopped["status"] == "stopped"  # a queued run stops at once
    assert client.post(f"/api/runs/{ids[2]}/stop").status_code == 409
    assert client.post(f"/api/runs/{ids[2]}/resume").status_code == 409
    assert client.post(f"/api/runs/{ids[0]}/stop").json()["stop_requested"] is True
    wait_for(lambda: _run(client, ids[0])["status"] == "stopped", "the training run to stop", 120)
    assert _pending(client, ids[0]) == []  # a reset it asked for meanwhile is cancelled, not left pending
    wait_for(lambda: _run(client, ids[1])["status"] == "running", "the queued run to take the free slot", 60)
    assert client.delete(f"/api/runs/{ids[1]}").status_code == 409
    client.post(f"/api/runs/{ids[1]}/stop")
    assert client.delete(f"/api/runs/{ids[2]}").status_code == 204
    assert client.get("/api/runs").json()["total"] == 2



def test_view_link_opens_the_run_in_a_new_viser_tab_only(tmp_path, tmp_path_factory):
    """The run page's "3D view" link: 307 to the viser port, whose client connects on the run's path
    and shows it there (by the name the operator gave it); the GET changes no tab already open;
    404 with a message for an unknown run, or on a server started --no-viser."""
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory)).model_copy(
        update={"viser": True, "viser_port": free_port()})
    with TestClient(create_app(settings), headers=operator_headers(settings)) as c:
        viewer = c.app.state.viewer
        run_id = c.post("/api/runs", json=SMOKE_RUN).json()["id"]
        with viser_client(viewer.port, "/runs/999"):  # a tab open on another run, still without a scene
            wait_for(lambda: len(viewer.views) == 1, "the tab to connect", 30)
            wait_for(lambda: _run(c, run_id)["episodes"] >= 1, "the run to practise", START_S)
            response = c.get(f"/api/runs/{run_id}/view", follow_redirects=False)
            assert response.status_code == 307
            port = viewer.port
            assert response.headers["location"] == f"http://127.0.0.1:{port}/?websocket=ws://127.0.0.1:{port}/runs/{run_id}"
            assert viewer.views[0].shown is None  # the open tab keeps what it showed
            with viser_client(port, f"/runs/{run_id}"):  # the tab the link opens
                wait_for(lambda: len(viewer.views) == 2 and viewer.views[1].shown == str(run_id), "the new tab", 30)
                assert c.patch(f"/api/runs/{run_id}", json={"name": "picked by name"}).status_code == 200
                assert viewer.views[1].picker.value == f"run {run_id} · picked by name"  # viser's picker names it
        # the configured address, whatever host the request named
        response = c.get(f"/api/runs/{run_id}/view", follow_redirects=False, headers={"host": "localhost"})
        assert response.headers["location"].startswith(f"http://127.0.0.1:{viewer.port}/?websocket=")
        assert c.get("/api/runs/999/view", follow_redirects=False).status_code == 404
        c.post(f"/api/runs/{run_id}/stop")
    settings_off = settings_for(tmp_path / "off", demo_cache_dir(tmp_path_factory))
    with TestClient(create_app(settings_off), headers=operator_headers(settings_off)) as c:
        run_id = c.post("/api/runs", json=SMOKE_RUN).json()["id"]
        response = c.get(f"/api/runs/{run_id}/view", follow_redirects=False)
        assert response.status_code == 404 and "--no-viser" in response.json()["detail"]
        c.post(f"/api/runs/{run_id}/stop")


def test_plans_follow_the_runs_edge_weights_and_the_graph_shows_p_hat(client):
    """Two stored runs with one square task graph in which practice keeps failing 0 → 1: the unit-weight
    run plans through it, the learned-weight run around it, from the p̂ stored with each edge."""
    from core.config import RunConfig
    from core.graph import TaskGraph
    from storage import records
    from storage import runs as run_store
    from storage.db import make_engine, make_session_factory

    graph = TaskGraph.from_goal_sequence([0, 1, 3, 2, 0, 2, 3, 1, 0] * 4, 4, weights="learned")
    for _ in range(3):
        graph.add_practice_command(0, 1, reached=False)
    sessions = make_session_factory(make_engine(client.app.state.settings.db_url))
    ids = {}
    for weights in ("unit", "learned"):
        config = RunConfig(elements=["slider", "cabinet"], preset="smoke", graph_weights=weights)
        with sessions.begin() as s:
            run = run_store.create_run(s, config.model_dump(mode="json"))
            run_store.transition(s, run.id, "finished")
            run_store.update_run(s, run.id, goal_labels=[str(g) for g in range(4)])
            records.set_graph_edges(s, run.id, graph.edges())
            ids[weights] = run.id
    plans = {w: client.post(f"/api/runs/{i}/plan", json={"start": 0, "goal": 3}).json() for w, i in ids.items()}
    assert plans["unit"]["subgoals"] == [1, 3] and plans["learned"]["subgoals"] == [2, 3] == graph.plan(0, 3)
    with sessions.begin() as s:  # a run whose graph never leaves 0 ⇄ 1
        cut = run_store.create_run(s, RunConfig(elements=["slider", "cabinet"], preset="smoke").model_dump(mode="json")).id
        run_store.transition(s, cut, "finished")
        run_store.update_run(s, cut, goal_labels=[str(g) for g in range(4)])
        records.set_graph_edges(s, cut, TaskGraph.from_goal_sequence([0, 1, 0], 4).edges())
    unreachable = client.post(f"/api/runs/{cut}/plan", json={"start": 0, "goal": 3})
    executed = client.post(f"/api/runs/{cut}/long-horizon", json={"start": 0, "goal": 3})
    assert unreachable.status_code == executed.status_code == 409  # no job is started toward it
    assert executed.json()["detail"] == unreachable.json()["detail"] and "3" in executed.json()["detail"]
    edges = client.get(f"/api/runs/{ids['learned']}/graph").json()["edges"]
    assert {(e["source"], e["target"]): e["p_hat"] for e in edges}[(0, 1)] == pytest.approx(5 / 9, abs=1e-6)
