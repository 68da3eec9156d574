"""Schema changes: a database an older version wrote — here one at revision 0001, filled
with plain SQL as that version's server wrote it — opens with the current app, which upgrades it to
the newest revision at start-up and keeps every row."""
from __future__ import annotations

import json
from datetime import UTC, datetime

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from fastapi.testclient import TestClient
from sqlalchemy import text

from app.api.application import create_app
from storage.db import alembic_config, make_engine, upgrade
from storage.models import Base
from tests.api_support import demo_cache_dir, operator_headers, settings_for

CONFIG = {"elements": ["slider"], "reset_every": 2, "episodes": 3, "seed": 0, "preset": "smoke",
          "selector": "graph_search", "auto_reset": False, "dataset": None}  # as 0001's server stored it


def _fill_at_0001(url: str) -> None:
    engine = make_engine(url)
    upgrade(engine, "0001")
    with engine.begin() as conn:
        assert conn.execute(text("SELECT version_num FROM alembic_version")).scalar() == "0001"
        conn.execute(text("INSERT INTO runs (id, status, config, created_at, episodes, human_resets, stop_requested) "
                          "VALUES (1, 'finished', :config, '2026-12-01 10:00:00', 3, 1, 0), "
                          "(2, 'running', :config, '2026-12-01 11:00:00', 1, 0, 0)"), {"config": json.dumps(CONFIG)})
        for index in (1, 2, 3):
            conn.execute(text(
                'INSERT INTO episodes (run_id, "index", commanded_goal, start_state, end_state, reached, ret, steps, '
                "entropy, density, human_resets, env_steps, updates, wall_s, created_at) VALUES "
                "(1, :i, 1, 0, 1, 1, 1.0, 12, 0.5, '[1, 1]', 0, :steps, :i, 0.1, '2026-12-01 10:00:01')"),
                {"i": index, "steps": 12 * index})
        conn.execute(text("INSERT INTO resets (run_id, number, status, episode, episodes_since_last, requested_at, "
                          "acknowledged_at, acknowledged_by) VALUES "
                          "(1, 1, 'acknowledged', 2, 2, '2026-12-01 10:00:02', '2026-12-01 10:00:05', 'operator')"))
    engine.dispose()


def test_a_0001_database_opens_upgraded_with_its_rows(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory))
    _fill_at_0001(settings.db_url)
    with TestClient(create_app(settings)) as client:  # start-up applies the newer migrations
        runs = client.get("/api/runs").json()
        assert runs["total"] == 2
        old = client.get("/api/runs/1").json()
        assert (old["status"], old["episodes"], old["human_resets"], old["config"]["elements"]) == ("finished", 3, 1,
                                                                                                   ["slider"])
        episodes = client.get("/api/runs/1/episodes").json()["items"]
        assert [(e["index"], e["env_steps"]) for e in episodes] == [(1, 12), (2, 24), (3, 36)]
        assert [(e["flagged"], e["note"]) for e in episodes] == [(False, None)] * 3  # 0004's columns
        assert client.get("/api/runs/1/episodes/1").json()["trajectory"] is None  # recorded before replays
        reset = client.get("/api/resets", params={"run_id": 1}).json()["items"][0]
        assert (reset["status"], reset["acknowledged_by"]) == ("acknowledged", "operator")
        assert datetime.fromisoformat(reset["acknowledged_at"]) == datetime(2026, 12, 1, 10, 0, 5, tzinfo=UTC)
        assert client.get("/api/runs/2").json()["status"] == "interrupted"  # the old process died mid-run
        assert client.get("/api/runs/1/density").json()["entropy"] == [0.5, 0.5, 0.5]

    engine = make_engine(settings.db_url)
    with engine.connect() as conn:
        head = ScriptDirectory.from_config(alembic_config(engine)).get_current_head()
        assert head != "0001" and conn.execute(text("SELECT version_num FROM alembic_version")).scalar() == head
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
    engine.dispose()
    headers = operator_headers(settings, "upgraded")  # the new revision's table works on the old database
    with TestClient(create_app(settings), headers=headers) as client:
        assert client.delete("/api/runs/1").status_code == 204
        assert client.get("/api/runs").json()["total"] == 1
