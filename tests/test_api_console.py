"""The operator's console over the API, on a real SQLite file with FastAPI's TestClient: who a token
signs in (GET /api/me), naming and annotating a run (PATCH /api/runs/{id}), a run's phase, elapsed
time and estimate as app/runs/phases.py computes them, and /docs served from local assets."""
from __future__ import annotations

import re
from datetime import timedelta

import pytest
from fastapi.testclient import TestClient

from app.api.application import create_app
from app.runs.phases import ended_progress, measured_costs, progress_fields, timing, with_pause
from storage import runs as run_store
from storage.db import make_engine, make_session_factory
from storage.models import Run, utcnow
from storage.tokens import local_operator_name
from tests.api_support import SMOKE_RUN, demo_cache_dir, operator_headers, settings_for


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    """A server with two runs stored (no worker trains them) and an operator token for "carol"."""
    tmp = tmp_path_factory.mktemp("console")
    settings = settings_for(tmp, demo_cache_dir(tmp_path_factory))
    headers = operator_headers(settings, "carol")
    engine = make_engine(settings.db_url)
    with make_session_factory(engine).begin() as s:
        ids = [run_store.create_run(s, {**SMOKE_RUN, "selector": "graph_search"}).id for _ in range(2)]
        for run_id in ids:
            run_store.transition(s, run_id, "stopped")
    engine.dispose()
    with TestClient(create_app(settings)) as client:
        yield client, headers, ids


def test_me_names_the_operator_of_a_valid_token_only(console):
    client, headers, _ = console
    assert client.get("/api/me", headers=headers).json() == {"name": "carol"}
    assert client.get("/api/me").status_code == 401
    wrong = client.get("/api/me", headers={"Authorization": "Bearer not-a-token"})
    assert wrong.status_code == 401 and "not valid" in wrong.json()["detail"]


def test_a_run_is_named_and_annotated(console):
    client, headers, (first, second) = console
    named = client.patch(f"/api/runs/{first}", json={"name": "  slider baseline ", "notes": "door sticks"},
                         headers=headers)
    assert named.status_code == 200, named.text
    assert (named.json()["name"], named.json()["notes"]) == ("slider baseline", "door sticks")
    # only the fields sent change; an empty string clears one
    assert client.patch(f"/api/runs/{first}", json={"notes": ""}, headers=headers).json()["notes"] is None
    assert client.get(f"/api/runs/{first}").json()["name"] == "slider baseline"
    listed = {r["id"]: r["name"] for r in client.get("/api/runs").json()["items"]}
    assert listed == {first: "slider baseline", second: None}

    assert client.patch(f"/api/runs/{first}", json={"name": "x"}).status_code == 401
    too_long = client.patch(f"/api/runs/{first}", json={"name": "n" * 101}, headers=headers)
    assert too_long.status_code == 422 and too_long.json()["detail"].startswith("name: ")
    assert client.patch(f"/api/runs/{first}", json={"notes": "n" * 4001}, headers=headers).status_code == 422
    assert client.patch(f"/api/runs/{first}", json={"status": "finished"}, headers=headers).status_code == 422
    assert client.patch("/api/runs/999", json={"name": "x"}, headers=headers).status_code == 404
    assert client.get(f"/api/runs/{first}").json()["status"] == "stopped"


def test_docs_are_served_from_this_server_only(console):
    client, _, _ = console
    page = client.get("/docs")
    assert page.status_code == 200
    sources = re.findall(r'(?:src|href)="([^"]+)"', page.text)
    assert sources and all(s.startswith("/") for s in sources), sources  # no other host
    for source in sources:
        assert client.get(source).status_code == 200, source
    assert "https://" not in re.sub(r"https://[^\"']*swagger[^\"']*LICENSE[^\"']*", "", page.text)


def _run(status: str, **fields) -> Run:
    return Run(status=status, config={"episodes": 10}, **{"episodes": 0, "stop_requested": False, **fields})


def test_phase_follows_status_and_the_workers_stage():
    now = utcnow()
    assert timing(_run("queued"))["phase"] == "queued"
    assert timing(_run("running", started_at=now))["phase"] == "starting"  # the worker process starts
    demos = progress_fields(None, "demos", 10, 40, now - timedelta(seconds=20))
    demos = progress_fields(demos, "demos", 30, 40, now - timedelta(seconds=10))  # the phase goes on: same start
    shown = timing(_run("running", started_at=now - timedelta(seconds=60), progress=demos), now)
    assert shown["phase"] == "demos" and shown["phase_progress"] == {"done": 30, "total": 40, "phase": "demos"}
    assert shown["elapsed_s"] == pytest.approx(60)
    assert shown["eta_s"] == pytest.approx(10 * 20 / 20)  # 20 toggles in 20 s, 10 to go
    waiting = timing(_run("waiting_for_reset", started_at=now, progress=demos), now)
    assert (waiting["phase"], waiting["eta_s"]) == ("waiting_for_reset", None)  # not moving: no estimate
    assert timing(_run("running", stop_requested=True, started_at=now))["phase"] == "stopping"
    practising = progress_fields(demos, "practising", 0, 10, now)  # a new phase starts its own clock
    assert practising["since"] == now.isoformat() and practising["done_since"] == 0
    assert timing(_run("running", started_at=now, progress=practising), now)["eta_s"] is None  # no pace yet
    ended = timing(_run("finished", started_at=now - timedelta(seconds=5), finished_at=now, progress=practising))
    assert ended == {"phase": "finished", "elapsed_s": 5.0, "eta_s": None, "phase_progress": None}


def test_pauses_stop_the_clock_and_leave_the_estimate():
    """Paused 60 s in the demos: the run reads paused in the demos at 10 / 40, its elapsed time stands
    still while paused, and after the resume neither the elapsed time, the phase's pace nor the run's
    duration once it ends counts the pause."""
    t = utcnow()
    at = lambda s: t + timedelta(seconds=s)  # noqa: E731
    demos = progress_fields(progress_fields(None, "demos", 0, 40, at(-80)), "demos", 10, 40, at(-70))
    paused = with_pause(demos, paused=True, now=at(-60))
    for later in (0, 30):
        shown = timing(_run("paused", started_at=at(-100), progress=paused), at(later))
        assert shown["phase"] == "paused" and shown["phase_progress"] == {"done": 10, "total": 40, "phase": "demos"}
        assert shown["elapsed_s"] == pytest.approx(40) and shown["eta_s"] is None
    resumed = with_pause(paused, paused=False, now=at(0))
    assert resumed["paused_s"] == pytest.approx(60) and "paused_at" not in resumed
    going = progress_fields(resumed, "demos", 20, 40, at(10))
    shown = timing(_run("running", started_at=at(-100), progress=going), at(10))
    assert shown["elapsed_s"] == pytest.approx(50)
    assert shown["eta_s"] == pytest.approx(30)  # 20 toggles in the 30 s it moved (90 s less the pause), 20 to go
    practising = progress_fields(going, "practising", 0, 10, at(15))  # a new phase keeps the pause
    assert practising["paused_s"] == pytest.approx(60) and practising["paused_since"] == pytest.approx(60)
    ended = timing(_run("finished", started_at=at(-100), finished_at=at(20), progress=ended_progress(practising, at(20))))
    assert ended["elapsed_s"] == pytest.approx(60)  # 120 s from start to end, 60 of them paused
    stopped_paused = ended_progress(with_pause(practising, paused=True, now=at(16)), at(20))
    assert stopped_paused == {"paused_s": pytest.approx(64)}  # stopped while paused: the pause ends with the run
    assert ended_progress(None) is None


def test_the_local_operators_token_name_is_plain():
    assert local_operator_name("alice") == "alice"
    assert local_operator_name("DOMAIN\\bob smith") == "DOMAINbobsmith"
    assert local_operator_name("") == local_operator_name("__") == "operator"


def test_the_timed_phases_durations_outlive_the_run_and_give_each_presets_cost():
    """Play ran 600 s (a 60 s pause in it left out), pretraining 540 s: the finished run keeps both,
    and the cost of its preset is their median over the runs that ran them; a run whose play came
    from the cache (no demos phase) counts for pretraining only."""
    t = utcnow()
    at = lambda s: t + timedelta(seconds=s)  # noqa: E731
    demos = progress_fields(None, "demos", 0, 1500, at(0))
    demos = with_pause(progress_fields(demos, "demos", 700, 1500, at(300)), paused=True, now=at(300))
    demos = progress_fields(with_pause(demos, paused=False, now=at(360)), "demos", 1500, 1500, at(660))
    pretraining = progress_fields(demos, "pretraining", 0, 60_000, at(660))
    pretraining = progress_fields(pretraining, "pretraining", 60_000, 60_000, at(1200))
    practising = progress_fields(pretraining, "practising", 1, 200, at(1200))
    assert practising["took"] == {"demos": {"s": 600.0, "done": 1500}, "pretraining": {"s": 540.0, "done": 60_000}}
    ended = ended_progress(practising, at(2000))
    assert ended["took"] == practising["took"] and ended["paused_s"] == pytest.approx(60)
    unfinished = ended_progress(progress_fields(None, "demos", 10, 1500, at(0)), at(50))  # stopped in its play
    assert unfinished is None
    cached_play = ended_progress(progress_fields(progress_fields(None, "pretraining", 60_000, 60_000, at(0)),
                                                 "practising", 1, 200, at(500)), at(600))
    runs = [Run(id=3, config={"preset": "quick"}, progress=cached_play),
            Run(id=2, config={"preset": "quick"}, progress=ended),
            Run(id=1, config={"preset": "smoke"}, progress=None)]
    assert measured_costs(runs) == {"quick": {"demos_s": 600.0, "pretraining_s": 520.0, "runs": [2, 3]}}
