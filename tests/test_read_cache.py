"""The shared answers of GET /api/runs/{id} and GET /api/runs (app/api/read_cache.py): an ETag and
304 while nothing changed, 200 with the change once the server stored one (an episode, a name),
one build for many readers, never an answer built before a change served after it, clock fields
no older than the cache's age bound."""
from __future__ import annotations

import asyncio
import threading
import time

import pytest
from fastapi.testclient import TestClient

from app.api.application import create_app
from app.api.bus import EventBus
from app.api.read_cache import ReadCache, etag_of
from app.runs.messages import LoopEvent, LoopState
from app.runs.recorder import Recorder
from storage import runs as run_store
from storage.db import make_engine, make_session_factory, upgrade
from storage.models import utcnow
from tests.api_support import operator_headers, settings_for
from tests.episode_rows import finished_run, tiny_episode

CONFIG = {"elements": ["slider"], "preset": "smoke", "episodes": 10, "reset_every": 5, "seed": 0}


@pytest.fixture
def served(tmp_path):
    """A server (no worker needed) with one finished run of 3 episodes; yields the client, the app
    and the run's id. Its cache keeps answers for a minute unless a test says otherwise."""
    settings = settings_for(tmp_path, tmp_path / "cache")
    engine = make_engine(settings.db_url)
    upgrade(engine)
    with make_session_factory(engine).begin() as session:
        run_id = finished_run(session, CONFIG, [tiny_episode(i) for i in (1, 2, 3)])
    engine.dispose()
    app = create_app(settings)
    with TestClient(app, headers=operator_headers(settings)) as client:
        app.state.read_cache = ReadCache(app.state.bus, ttl_s=60)
        yield client, app, run_id


def _store_episode(app, run_id: int, index: int) -> None:
    """An episode stored and published as the server does with a worker's report."""
    Recorder(app.state.sessions, app.state.bus).event(run_id, LoopEvent(tiny_episode(index), LoopState(1, [])))


def test_an_unchanged_run_is_304_and_a_new_episode_makes_it_200(served):
    client, app, run_id = served
    first = client.get(f"/api/runs/{run_id}")
    assert first.status_code == 200 and first.json()["episodes"] == 3
    tag = first.headers["etag"]
    assert tag == etag_of(first.content) and first.headers["cache-control"] == "no-cache"

    again = client.get(f"/api/runs/{run_id}", headers={"If-None-Match": tag})
    assert again.status_code == 304 and again.content == b"" and again.headers["etag"] == tag
    assert client.get(f"/api/runs/{run_id}", headers={"If-None-Match": f'"other", W/{tag}'}).status_code == 304
    assert client.get(f"/api/runs/{run_id}", headers={"If-None-Match": '"other"'}).status_code == 200

    _store_episode(app, run_id, 4)
    changed = client.get(f"/api/runs/{run_id}", headers={"If-None-Match": tag})
    assert changed.status_code == 200 and changed.json()["episodes"] == 4
    assert changed.headers["etag"] != tag
    assert client.get(f"/api/runs/{run_id}", headers={"If-None-Match": changed.headers["etag"]}).status_code == 304


def test_the_answer_is_the_models_and_the_same_after_a_rebuild(served):
    """A cached answer has the fields the route's model gives; a rebuild of an unchanged finished run
    (its clock fields stand still) has the same bytes, so the browser's tag still holds."""
    client, app, run_id = served
    first = client.get(f"/api/runs/{run_id}")
    body = first.json()
    assert body["id"] == run_id and body["status"] == "finished" and body["phase"] == "finished"
    assert body["config"]["elements"] == ["slider"] and body["pending_reset"] is None
    app.state.read_cache = ReadCache(app.state.bus, ttl_s=0)  # every request rebuilds
    assert client.get(f"/api/runs/{run_id}", headers={"If-None-Match": first.headers["etag"]}).status_code == 304


def test_many_readers_share_one_build_until_the_bus_publishes(served):
    client, app, run_id = served
    cache = app.state.read_cache
    for _ in range(20):
        assert client.get(f"/api/runs/{run_id}").status_code == 200
    assert cache.builds == 1
    app.state.bus.publish("progress", {"run_id": run_id})
    client.get(f"/api/runs/{run_id}")
    assert cache.builds == 2


def test_the_runs_list_changes_with_a_rename(served):
    client, app, run_id = served
    page = client.get("/api/runs")
    assert page.status_code == 200 and [r["id"] for r in page.json()["items"]] == [run_id]
    tag = page.headers["etag"]
    assert client.get("/api/runs", headers={"If-None-Match": tag}).status_code == 304
    assert client.get("/api/runs", params={"status": "running"}).json() == {"items": [], "total": 0}

    assert client.patch(f"/api/runs/{run_id}", json={"name": "renamed"}).status_code == 200
    renamed = client.get("/api/runs", headers={"If-None-Match": tag})
    assert renamed.status_code == 200 and renamed.json()["items"][0]["name"] == "renamed"
    assert client.get(f"/api/runs/{run_id}").json()["name"] == "renamed"


def test_a_missing_run_is_404_each_time_and_a_deleted_one_at_once(served):
    client, app, run_id = served
    assert client.get("/api/runs/999").status_code == 404
    assert client.get("/api/runs/999").status_code == 404
    assert client.get(f"/api/runs/{run_id}").status_code == 200
    assert client.delete(f"/api/runs/{run_id}").status_code == 204
    assert client.get(f"/api/runs/{run_id}").status_code == 404


def test_clock_fields_are_no_older_than_the_age_bound(served):
    """A run under way: its elapsed time moves on between answers the age bound apart."""
    client, app, _ = served
    with app.state.sessions.begin() as session:
        run_id = run_store.create_run(session, CONFIG).id
        run_store.transition(session, run_id, "running", started_at=utcnow())
    app.state.read_cache = ReadCache(app.state.bus, ttl_s=0.2)
    first = client.get(f"/api/runs/{run_id}").json()["elapsed_s"]
    assert client.get(f"/api/runs/{run_id}").json()["elapsed_s"] == first  # within the bound: the same answer
    time.sleep(0.3)
    assert client.get(f"/api/runs/{run_id}").json()["elapsed_s"] > first


def test_a_build_under_way_when_the_bus_publishes_is_not_kept():
    """The build read the database before the change was published: the next request builds again,
    and requests that missed together got one build."""
    async def scenario() -> tuple[int, list[bytes]]:
        bus = EventBus()
        cache = ReadCache(bus, ttl_s=60)
        reading, publish = threading.Event(), threading.Event()
        seen = []

        def build() -> bytes:
            reading.set()
            publish.wait(5)
            seen.append(bus.version)
            return b'{"v": %d}' % len(seen)

        waiting = [asyncio.ensure_future(cache.answer("k", build)) for _ in range(5)]
        await asyncio.get_running_loop().run_in_executor(None, reading.wait, 5)
        bus.publish("run_status", {"id": 1})
        publish.set()
        answers = await asyncio.gather(*waiting)
        assert cache.builds == 1 and len({a.body for a in answers}) == 1
        after = await cache.answer("k", lambda: b'{"v": "fresh"}')
        return cache.builds, [after.body]

    builds, bodies = asyncio.run(scenario())
    assert builds == 2 and bodies == [b'{"v": "fresh"}']


def test_the_run_pages_other_reads_change_with_a_stored_episode(served):
    """The task graph, the density curve and the evaluations the run page reads with the run: 304
    while nothing was stored, the new episode's figures once it was."""
    client, app, run_id = served
    paths = [f"/api/runs/{run_id}/graph", f"/api/runs/{run_id}/density", f"/api/runs/{run_id}/evaluations"]
    tags = {}
    for path in paths:
        first = client.get(path)
        assert first.status_code == 200, first.text
        tags[path] = first.headers["etag"]
        assert client.get(path, headers={"If-None-Match": tags[path]}).status_code == 304
    assert client.get(paths[1]).json()["episodes"] == [1, 2, 3]
    assert client.get("/api/runs/999/graph").status_code == 404

    _store_episode(app, run_id, 4)
    density = client.get(paths[1], headers={"If-None-Match": tags[paths[1]]})
    assert density.status_code == 200 and density.json()["episodes"] == [1, 2, 3, 4]
    assert density.json()["density"] == [4, 1]


def test_the_export_writes_the_graph_and_density_the_routes_show(served):
    """The export builds the same graph and density as the (cached) routes, from its own session."""
    import io
    import json
    import zipfile

    client, _, run_id = served
    exported = client.get(f"/api/runs/{run_id}/export")
    assert exported.status_code == 200, exported.text
    with zipfile.ZipFile(io.BytesIO(exported.content)) as archive:
        names = {n.rsplit("/", 1)[-1]: n for n in archive.namelist()}
        density = json.loads(archive.read(names["density.json"]))
        graph = json.loads(archive.read(names["graph.json"]))
    assert density == client.get(f"/api/runs/{run_id}/density").json()
    assert graph == client.get(f"/api/runs/{run_id}/graph").json()
