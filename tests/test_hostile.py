"""Hostile input: every endpoint answers nonsense with a clear 4xx and a message — never a
500, never a run started by a request it should have refused. Real app, real SQLite file."""
from __future__ import annotations

import pytest
from fastapi import HTTPException
from fastapi.testclient import TestClient

from app.api import limits
from app.api.application import create_app
from tests.api_support import SMOKE_RUN, demo_cache_dir, operator_headers, settings_for


@pytest.fixture
def client(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    with TestClient(create_app(settings), headers=operator_headers(settings)) as c:
        yield c


def _refused(response, status: int, *words: str) -> dict:
    assert response.status_code == status, response.text
    body = response.json()
    assert isinstance(body["detail"], str) and body["detail"]
    for word in words:
        assert word in body["detail"], (word, body["detail"])
    return body


def test_run_configs_out_of_bounds_are_refused_by_field(client):
    cases = {
        "episodes": ({"episodes": 10**9}, "less than or equal to 100000"),
        "reset_every": ({"reset_every": 0}, "greater than or equal to 1"),
        "checkpoint_every": ({"checkpoint_every": -1}, "greater than or equal to 0"),
        "seed": ({"seed": -5}, "greater than or equal to 0"),
        "elements": ({"elements": ["slider"] * 6}, "at most 5"),
        "preset": ({"preset": "huge"}, "'smoke', 'quick' or 'paper'"),
        "dataset": ({"dataset": "x" * 5000}, "at most 4096"),
    }
    for field, (change, message) in cases.items():
        body = _refused(client.post("/api/runs", json={**SMOKE_RUN, **change}), 422, field, message)
        assert body["errors"][0]["loc"] == ["body", field] and body["errors"][0]["msg"]
    wrong_type = _refused(client.post("/api/runs", json={**SMOKE_RUN, "episodes": "many"}), 422, "episodes")
    assert wrong_type["errors"][0]["type"] == "int_type"
    # strict: neither a boolean nor a numeric string is a count, though lax pydantic would take both
    for field, value in (("checkpoint_every", True), ("episodes", "10"), ("auto_reset", 1), ("seed", 0.0)):
        _refused(client.post("/api/runs", json={**SMOKE_RUN, field: value}), 422, field)
    _refused(client.post("/api/runs", json={**SMOKE_RUN, "episodes": 3.5}), 422, "episodes")
    _refused(client.post("/api/runs", json={**SMOKE_RUN, "sudo": True}), 422, "sudo", "Extra inputs")
    _refused(client.post("/api/runs", json=[SMOKE_RUN]), 422)
    _refused(client.post("/api/runs", content=b"{not json", headers={"Content-Type": "application/json"}), 422,
             "JSON")
    for path in ("/nonexistent/demos.npz", "/tmp", "bad\x00path"):
        _refused(client.post("/api/runs", json={**SMOKE_RUN, "dataset": path}), 422, "dataset")
    assert client.get("/api/runs").json()["total"] == 0  # none of it started anything


def test_pagination_ids_and_headers_are_bounded(client):
    for params, word in (({"limit": 10**6}, "limit"), ({"limit": 0}, "limit"), ({"offset": -1}, "offset"),
                         ({"offset": 2**40}, "offset"), ({"limit": "ten"}, "limit"), ({"status": "x" * 100}, "status")):
        _refused(client.get("/api/runs", params=params), 422, word)
        assert client.get("/api/resets", params=params).status_code == 422
    for path in ("/api/runs/0", "/api/runs/-3", f"/api/runs/{2**70}", "/api/runs/abc", "/api/runs/1.5/graph",
                 "/api/runs/%0B6/evaluations", "/api/runs/%206", "/api/runs/+6", "/api/runs/6_0"):
        _refused(client.get(path), 422, "run_id")
    _refused(client.get("/api/runs", params={"limit": " 5"}), 422, "limit", "decimal digits")
    _refused(client.get("/api/runs/1/episodes", params={"limit": 5000}), 422, "limit")
    _refused(client.get("/api/resets", params={"run_id": 0}), 422, "run_id")
    _refused(client.post(f"/api/runs/1/resets/{2**70}/ack"), 422, "reset_id")
    _refused(client.get("/api/events", headers={"Last-Event-ID": "yesterday"}), 422, "last-event-id")
    _refused(client.get("/api/runs/7"), 404, "run 7 does not exist")


def test_goal_ids_must_name_the_runs_goal_states(client):
    run_id = client.post("/api/runs", json={**SMOKE_RUN, "episodes": 1, "auto_reset": True}).json()["id"]
    try:
        # one element: goal states 0 and 1 only (the schema's bound is the 5-element maximum, 31)
        _refused(client.post(f"/api/runs/{run_id}/plan", json={"start": 0, "goal": 2}), 422, "goal",
                 "0..1")
        _refused(client.post(f"/api/runs/{run_id}/long-horizon", json={"start": 3, "goal": 0}), 422, "start")
        _refused(client.post(f"/api/runs/{run_id}/plan", json={"start": 0, "goal": 99}), 422, "goal")
        _refused(client.post(f"/api/runs/{run_id}/plan", json={"start": -1, "goal": 0}), 422, "start")
        _refused(client.post(f"/api/runs/{run_id}/plan", json={"start": 0, "goal": 1, "via": 3}), 422, "via")
        _refused(client.post(f"/api/runs/{run_id}/plan", json={"start": "zero", "goal": 1}), 422, "start")
        _refused(client.post(f"/api/runs/{run_id}/plan", json={"start": False, "goal": 1}), 422, "start")
        _refused(client.post(f"/api/runs/{run_id}/plan", json={}), 422, "start", "goal")
    finally:
        client.post(f"/api/runs/{run_id}/stop")


def test_oversized_bodies_are_refused_before_they_are_read(client):
    huge = b'{"elements": ["' + b"x" * 200_000 + b'"]}'
    _refused(client.post("/api/runs", content=huge, headers={"Content-Type": "application/json"}), 413,
             "larger than 65536")

    def chunks():  # no Content-Length: the limit counts what streams in
        for _ in range(100):
            yield b"x" * 4096

    _refused(client.post("/api/runs", content=chunks(), headers={"Content-Type": "application/json"}), 413)
    _refused(client.post("/api/runs", content=b"{}", headers={"Content-Type": "application/json",
                                                              "Content-Length": "999999999"}), 413)
    assert client.get("/api/runs").json()["total"] == 0


def test_no_page_may_frame_the_dashboard(client):
    """Every answer, the page, the API, the docs, an error and a refused host alike, tells the browser
    that no page may frame it (clickjacking: a decoy over an invisible run page's Stop)."""
    for path, headers in (("/", {}), ("/app.js", {}), ("/api/runs", {}), ("/api/runs/999", {}), ("/docs", {}),
                          ("/api/runs", {"host": "evil.example"})):
        answer = client.get(path, headers=headers)
        assert answer.headers["x-frame-options"] == "DENY", path
        assert answer.headers["content-security-policy"] == "frame-ancestors 'none'", path


def test_a_rate_counts_each_client_and_all_and_forgets_idle_ones(monkeypatch):
    """The replay links' rate (app/api/limits.py): a quarter of a minute's worth at once per client,
    refilled as the minute goes, one bucket for all; a flood of new addresses cannot grow its table."""
    now = [1000.0]
    monkeypatch.setattr(limits.time, "monotonic", lambda: now[0])
    rate = limits.Rate("replays asked for", per_minute=8, overall_per_minute=1_000_000)
    rate.take("a")
    rate.take("a")
    with pytest.raises(HTTPException) as refused:
        rate.take("a")
    assert refused.value.status_code == 429 and refused.value.headers["Retry-After"] == "8"
    rate.take("b")  # another client has its own bucket
    now[0] += 7.5  # one request's worth at 8 a minute
    rate.take("a")
    for n in range(3 * limits.IDLE_CLIENTS):
        rate.take(f"address 10.0.{n // 256}.{n % 256}")
        now[0] += 1.0  # each bucket is full again after 15 s
    assert len(rate._clients) <= limits.IDLE_CLIENTS + 1
    overall = limits.Rate("replays asked for", per_minute=100, overall_per_minute=4)
    overall.take("x")
    with pytest.raises(HTTPException, match="4 a minute in all"):
        overall.take("y")


def test_an_api_path_with_the_wrong_method_is_405_not_the_web_uis_404(client):
    """The browser UI is mounted at /, but not over /api/: a GET on a POST-only route names the
    methods it takes (405 with Allow), an unknown API path is a JSON 404, and the UI is still served."""
    wrong = client.get("/api/notifications/test")
    assert wrong.status_code == 405 and "POST" in wrong.headers["allow"]
    missing = client.get("/api/no-such-thing")
    assert missing.status_code == 404 and missing.json() == {"detail": "Not Found"}
    page = client.get("/")
    assert page.status_code == 200 and "<html" in page.text.lower()
    assert client.get("/app.js").status_code == 200
