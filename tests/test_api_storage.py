"""storage/ on a real SQLite file: the migrations build the models' schema, the pragmas hold, a reset
is acknowledged once under concurrent acks, episodes are never stored twice, and start-up recovery
turns a dead process's active runs into interrupted ones."""
from __future__ import annotations

import threading

import pytest

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import text

from storage import records, resets
from storage import runs as run_store
from storage.db import alembic_config, make_engine, make_session_factory, upgrade
from storage.models import RUN_STATUSES, Base
from storage.resets import AckResult

CONFIG = {"elements": ["slider"], "preset": "smoke", "episodes": 4, "reset_every": 2}


def _db(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path}/nested/dir/dbap.sqlite")  # the directory is created
    upgrade(engine)
    return engine, make_session_factory(engine)


def _episode(index: int) -> dict:
    return {"episode": index, "commanded_goal": 1, "start_state": 0, "end_state": 1, "reached": True, "ret": 1.0,
            "steps": 10, "entropy": 0.5, "density": [1, 1], "human_resets": 0, "env_steps": 10 * index,
            "updates": index, "wall_s": 0.1}


def test_migrations_match_models_and_pragmas_hold(tmp_path):
    engine, _ = _db(tmp_path)
    upgrade(engine)  # idempotent: a second start-up finds the schema at head
    with engine.connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
        head = ScriptDirectory.from_config(alembic_config(engine)).get_current_head()
        assert conn.execute(text("SELECT version_num FROM alembic_version")).scalar() == head


def test_status_changes_follow_the_transition_table(tmp_path):
    _, sessions = _db(tmp_path)
    with sessions.begin() as s:
        run_id = run_store.create_run(s, CONFIG).id
        assert not run_store.transition(s, run_id, "paused")  # a queued run has nothing to pause
        assert run_store.transition(s, run_id, "running") and run_store.transition(s, run_id, "finished")
        assert not any(run_store.transition(s, run_id, to) for to in RUN_STATUSES)  # finished is final
        s.expire_all()
        assert run_store.get_run(s, run_id).status == "finished"
        with pytest.raises(ValueError, match="cannot go from"):
            run_store.transition(s, run_id, "queued", only_from=("finished",))


def test_concurrent_acks_acknowledge_once(tmp_path):
    engine, sessions = _db(tmp_path)
    with sessions.begin() as s:
        run_id = run_store.create_run(s, CONFIG).id
        assert run_store.transition(s, run_id, "running") and run_store.transition(s, run_id, "waiting_for_reset")
    for number in range(1, 11):
        with sessions.begin() as s:
            reset_id = resets.request_reset(s, run_id, number, episode=2 * number, episodes_since_last=2).id
        barrier, results = threading.Barrier(4), []

        def ack(who: str) -> None:
            barrier.wait()
            with sessions.begin() as s:
                results.append(resets.acknowledge(s, run_id, reset_id, by=who))

        threads = [threading.Thread(target=ack, args=(f"op{i}",)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(r.value for r in results) == ["acknowledged"] + ["not_pending"] * 3
    with sessions() as s:
        acked, total = resets.list_resets(s, offset=0, limit=100, status="acknowledged")
        assert total == 10 and all(r.acknowledged_at is not None and r.acknowledged_by for r in acked)
        assert resets.acknowledge(s, run_id, 10_000, by="op") is AckResult.NOT_FOUND
        assert resets.acknowledge(s, run_id + 1, reset_id, by="op") is AckResult.NOT_FOUND  # another run's id
        # asking again for the same (run, number) — a resumed run — finds the row, never a second one
        again = resets.request_reset(s, run_id, 10, episode=20, episodes_since_last=2)
        assert again.id == reset_id and again.status == "acknowledged"


def test_episodes_never_stored_twice_and_delete_cascades(tmp_path):
    engine, sessions = _db(tmp_path)
    with sessions.begin() as s:
        run_id = run_store.create_run(s, CONFIG).id
    for index in (1, 2, 2, 3, 1):
        with sessions.begin() as s:
            records.record_episode(s, run_id, _episode(index))
    with sessions.begin() as s:
        rows, total = records.list_episodes(s, run_id, offset=0, limit=10)
        assert total == 3 and [e.index for e in rows] == [1, 2, 3]
        records.set_graph_edges(s, run_id, [{"source": 0, "target": 1, "demo_count": 2, "practice_count": 0,
                                              "in_graph": True}])
        records.set_graph_edges(s, run_id, [{"source": 0, "target": 1, "demo_count": 2, "practice_count": 3,
                                              "in_graph": True}])
        assert [(e.demo_count, e.practice_count) for e in records.graph_edges(s, run_id)] == [(2, 3)]
        assert records.record_evaluation(s, run_id, 3, 0.5, 1.0, [{"start": 0, "goal": 1, "success": True,
                                                                   "path": [0, 1], "subgoals": [1], "path_length": 1}])
        assert records.record_evaluation(s, run_id, 3, 0.9, 1.0, []) is None
        run_store.delete_run(s, run_store.get_run(s, run_id))
    with engine.connect() as conn:
        for table in ("episodes", "graph_edges", "evaluations", "evaluation_tasks"):
            assert conn.execute(text(f"SELECT count(*) FROM {table}")).scalar() == 0, table


def test_start_up_recovery_interrupts_dead_runs(tmp_path):
    _, sessions = _db(tmp_path)
    with sessions.begin() as s:
        ids = {status: run_store.create_run(s, CONFIG).id
               for status in ("queued", "running", "waiting_for_reset", "paused", "finished")}
        for status, run_id in ids.items():
            run_store.update_run(s, run_id, status=status)
    with sessions.begin() as s:
        assert sorted(run_store.mark_dead_runs_interrupted(s)) == sorted(
            ids[k] for k in ("running", "waiting_for_reset", "paused"))
    with sessions() as s:
        status = {k: run_store.get_run(s, v).status for k, v in ids.items()}
    assert status == {"queued": "queued", "running": "interrupted", "waiting_for_reset": "interrupted",
                      "paused": "interrupted", "finished": "finished"}
