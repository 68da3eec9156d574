"""Operator auth: tokens made by `dbap token create`, stored hashed; every state-changing
route answers 401 without a valid bearer token; reads are open unless DBAP_AUTH_READS; revoked
tokens stop working; the server binds to loopback by default."""
from __future__ import annotations

import sqlite3

import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from app.api.application import create_app
from app.commands.cli import app as cli
from app.config import Settings
from tests.api_support import SMOKE_RUN, demo_cache_dir, settings_for


def _create(db_url: str, name: str) -> str:
    result = CliRunner().invoke(cli, ["token", "create", name, "--db", db_url])
    assert result.exit_code == 0, result.output
    return result.stdout.strip().splitlines()[-1]


@pytest.fixture
def settings(tmp_path, tmp_path_factory) -> Settings:
    return settings_for(tmp_path, demo_cache_dir(tmp_path_factory))


def test_token_cli_stores_only_a_hash_and_revokes(settings):
    token = _create(settings.db_url, "alice")
    assert len(token) >= 40 and " " not in token
    again = CliRunner().invoke(cli, ["token", "create", "alice", "--db", settings.db_url])
    assert again.exit_code != 0 and "already has a token" in again.output
    bad = CliRunner().invoke(cli, ["token", "create", "no spaces", "--db", settings.db_url])
    assert bad.exit_code != 0 and "NAME" in bad.output
    nowhere = CliRunner().invoke(cli, ["token", "create", "alice", "--db", "not a url"])
    assert nowhere.exit_code != 0 and "--db" in nowhere.output and "Traceback" not in nowhere.output
    listed = CliRunner().invoke(cli, ["token", "list", "--db", settings.db_url])
    assert listed.stdout.startswith("alice\t")

    raw = (settings.db_url.removeprefix("sqlite:///"))
    with sqlite3.connect(raw) as db:
        dump = "\n".join(db.iterdump())
    assert "alice" in dump and token not in dump  # the token itself is never stored

    with TestClient(create_app(settings)) as client:
        headers = {"Authorization": f"Bearer {token}"}
        assert client.post("/api/runs/1/stop", headers=headers).status_code == 404  # past auth: no such run
        revoked = CliRunner().invoke(cli, ["token", "revoke", "alice", "--db", settings.db_url])
        assert revoked.exit_code == 0
        refused = client.post("/api/runs/1/stop", headers=headers)
        assert refused.status_code == 401 and "not valid" in refused.json()["detail"]
    assert CliRunner().invoke(cli, ["token", "revoke", "alice", "--db", settings.db_url]).exit_code != 0


def test_every_state_change_needs_a_valid_token(settings):
    token = _create(settings.db_url, "bob")
    app = create_app(settings)
    mutating = [(method.upper(), path) for path, operations in app.openapi()["paths"].items()
                for method in operations if method != "get" and path != "/api/runs/{run_id}/plan"]
    assert len(mutating) >= 7  # start, pause, resume, stop, delete, ack, long-horizon
    with TestClient(app) as client:
        for method, path in mutating:
            url = path.replace("{run_id}", "1").replace("{reset_id}", "1")
            missing = client.request(method, url, json=SMOKE_RUN)
            assert missing.status_code == 401, (method, path, missing.text)
            assert "dbap token create" in missing.json()["detail"]
            assert missing.headers["www-authenticate"] == "Bearer"
            wrong = client.request(method, url, json=SMOKE_RUN, headers={"Authorization": "Bearer not-a-token"})
            assert wrong.status_code == 401 and "not valid" in wrong.json()["detail"]
            basic = client.request(method, url, json=SMOKE_RUN, headers={"Authorization": "Basic Ym9iOmJvYg=="})
            assert basic.status_code == 401
        assert client.get("/api/runs").json()["total"] == 0  # nothing was started
        created = client.post("/api/runs", json={**SMOKE_RUN, "episodes": 1, "auto_reset": True},
                              headers={"Authorization": f"Bearer {token}"})
        assert created.status_code == 201, created.text
        # reads are open by default (the server binds to loopback), and so is planning (it changes nothing)
        assert client.get(f"/api/runs/{created.json()['id']}").status_code == 200
        client.post(f"/api/runs/{created.json()['id']}/stop", headers={"Authorization": f"Bearer {token}"})


def test_reads_can_require_the_token_too(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory), auth_reads=True)
    token = _create(settings.db_url, "carol")
    with TestClient(create_app(settings)) as client:
        closed = client.get("/api/runs")
        assert closed.status_code == 401 and "DBAP_AUTH_READS" in closed.json()["detail"]
        assert client.get("/api/runs", headers={"Authorization": f"Bearer {token}"}).status_code == 200
        assert client.get("/api/runs", params={"access_token": token}).status_code == 200  # EventSource's way
        assert client.get("/api/runs", params={"access_token": "nope"}).status_code == 401
        # a state change never takes its credential from the URL
        assert client.post("/api/runs", json=SMOKE_RUN, params={"access_token": token}).status_code == 401
        assert client.get("/").status_code == 200  # the UI itself loads, to ask for the token


def test_binds_to_loopback_by_default(monkeypatch):
    monkeypatch.delenv("DBAP_HOST", raising=False)
    assert Settings().host == "127.0.0.1"
    assert Settings().auth_reads is False
