"""Clients that stop reading: exports whose downloader never reads hold no database connection (the
API keeps answering), exports and event streams are capped per client (429 with Retry-After), and a
slot comes back when its client leaves. A real uvicorn server on a real SQLite file, raw sockets
with a 2 KB receive buffer as the stalled readers."""
from __future__ import annotations

import os
import time
from pathlib import Path

import httpx
import pytest

from app.runs.messages import LoopState
from app.runs.recorder import store_event
from storage import records
from storage import runs as run_store
from storage.db import make_engine, make_session_factory, upgrade
from tests.api_support import demo_cache_dir, live_server, settings_for, stalled_get, status_of, wait_for
from tests.episode_rows import tiny_episode

CHECKPOINT_BYTES = 8 * 1024 * 1024  # more than the kernel buffers of a stalled reader and the server's socket
POOL = 15  # SQLAlchemy's QueuePool for a file: 5 connections plus 10 overflow


def _run_with_checkpoint(settings, tmp_path: Path) -> int:
    """A finished run of 20 episodes with an 8 MB checkpoint on disk."""
    engine = make_engine(settings.db_url)
    upgrade(engine)
    checkpoint = tmp_path / "checkpoints" / "ep_000020"
    checkpoint.mkdir(parents=True)
    (checkpoint / "replay.npz").write_bytes(os.urandom(CHECKPOINT_BYTES))
    with make_session_factory(engine).begin() as s:
        run_id = run_store.create_run(s, {"elements": ["slider"], "episodes": 20}).id
        run_store.transition(s, run_id, "running")
        for i in range(1, 21):
            store_event(s, run_id, tiny_episode(i), LoopState(1, []))
        records.record_checkpoint(s, run_id, 20, str(checkpoint))
        run_store.transition(s, run_id, "finished")
    engine.dispose()
    return run_id


@pytest.fixture
def cache(tmp_path_factory):
    return demo_cache_dir(tmp_path_factory)


def test_stalled_exports_hold_no_database_connection(tmp_path, cache):
    n = POOL + 1
    settings = settings_for(tmp_path, cache, max_exports_per_client=n, max_exports=n)
    run_id = _run_with_checkpoint(settings, tmp_path)
    exports = settings.data_dir / "exports"
    with live_server(settings) as base:
        readers = [stalled_get(base, f"/api/runs/{run_id}/export?checkpoint=true") for _ in range(n)]
        try:  # every zip written and being sent: each request is past its database reads
            wait_for(lambda: exports.is_dir() and len(list(exports.iterdir())) == n, f"{n} exports in flight", 60)
            for path in (f"/api/runs/{run_id}", "/api/runs", f"/api/runs/{run_id}/episodes"):
                began = time.monotonic()
                answer = httpx.get(base + path, timeout=30)
                assert answer.status_code == 200 and time.monotonic() - began < 3.0, (path, answer.text)
            refused = httpx.get(f"{base}/api/runs/{run_id}/export", timeout=30)
            assert refused.status_code == 429 and refused.headers["retry-after"].isdigit(), refused.text
            assert f"{n} per client" in refused.json()["detail"]
        finally:
            for sock in readers:
                sock.close()
        # The readers gone, their slots and temporary zips go too, and an export answers again.
        wait_for(lambda: not list(exports.iterdir()), "the stalled exports' files to be deleted", 30)
        answer = httpx.get(f"{base}/api/runs/{run_id}/export", timeout=30)
        assert answer.status_code == 200 and answer.content[:2] == b"PK"


def test_exports_and_event_streams_are_capped_per_client(tmp_path, cache):
    settings = settings_for(tmp_path, cache, max_exports_per_client=2, max_exports=4, max_streams_per_client=3)
    run_id = _run_with_checkpoint(settings, tmp_path)
    with live_server(settings) as base:
        held = [stalled_get(base, f"/api/runs/{run_id}/export?checkpoint=true") for _ in range(2)]
        streams = [stalled_get(base, "/api/events") for _ in range(3)]
        try:
            assert [status_of(s) for s in held + streams] == [200] * 5
            statuses = []
            for path in (f"/api/runs/{run_id}/export", "/api/events"):
                answer = httpx.get(base + path, timeout=30)
                statuses.append(answer.status_code)
                assert answer.headers["retry-after"].isdigit() and "too many" in answer.json()["detail"]
            assert statuses == [429, 429]
            assert httpx.get(f"{base}/api/runs/{run_id}", timeout=30).status_code == 200
        finally:
            for sock in held + streams:
                sock.close()
        # A stream whose client left gives its slot back.
        def streams_again() -> bool:
            with httpx.stream("GET", f"{base}/api/events", timeout=30) as answer:
                return answer.status_code == 200
        wait_for(streams_again, "an event stream to be accepted again", 30, every_s=0.5)


def test_a_download_whose_client_takes_nothing_is_ended(tmp_path, cache):
    settings = settings_for(tmp_path, cache, max_exports_per_client=1, export_stall_s=1.0)
    run_id = _run_with_checkpoint(settings, tmp_path)
    exports = settings.data_dir / "exports"
    with live_server(settings) as base:
        reader = stalled_get(base, f"/api/runs/{run_id}/export?checkpoint=true")
        try:
            assert status_of(reader) == 200
            assert httpx.get(f"{base}/api/runs/{run_id}/export", timeout=30).status_code == 429
            # Its socket still open, the stalled download is ended: its file goes, its slot comes back.
            wait_for(lambda: not list(exports.iterdir()), "the stalled export to be ended", 30)
            assert httpx.get(f"{base}/api/runs/{run_id}/export", timeout=30).status_code == 200
            reader.settimeout(30)
            while reader.recv(65536):  # what the server had sent, then the end: it closed the connection
                pass
        finally:
            reader.close()
