"""Clients that stop reading: exports whose downloader never reads hold no database connection (the
API keeps answering), exports and event streams are capped per client (its operator token, else its
address) and in all, however many addresses a flood comes from (429 with Retry-After), a slot comes
back when its client leaves, and a stream whose client stalls or leaves ends in one log line, not a
traceback. A real uvicorn server on a real SQLite file, raw sockets with a 2 KB receive buffer as
the stalled readers."""
from __future__ import annotations

import logging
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
from tests.api_support import (demo_cache_dir, live_app, live_server, operator_headers, settings_for, stalled_get,
                               status_of, wait_for)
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


def test_event_streams_are_capped_in_all_and_an_operator_counts_once_across_addresses(tmp_path, cache):
    """A flood spread over loopback addresses (every 127/8 address is this machine) meets the overall
    cap; a token's streams count as its operator's, from whichever address, not as the address's."""
    settings = settings_for(tmp_path, cache, max_streams_per_client=2, max_streams=5)
    token = operator_headers(settings)["Authorization"].removeprefix("Bearer ")
    with live_server(settings) as base:
        opened: list = []

        def stream(source: str, signed_in: bool = False) -> int:
            opened.append(stalled_get(base, f"/api/events{f'?access_token={token}' if signed_in else ''}", source))
            return status_of(opened[-1])

        try:
            assert [stream("127.0.0.2") for _ in range(3)] == [200, 200, 429]  # 2 per address
            assert [stream("127.0.0.2", signed_in=True), stream("127.0.0.3", signed_in=True),
                    stream("127.0.0.4", signed_in=True)] == [200, 200, 429]  # 2 per operator, whatever the address
            assert [stream("127.0.0.5"), stream("127.0.0.6")] == [200, 429]  # 5 in all
            refused = httpx.get(f"{base}/api/events", timeout=30)
            assert refused.status_code == 429 and refused.headers["retry-after"].isdigit()
            assert "5 in all" in refused.json()["detail"]
            assert httpx.get(f"{base}/api/runs", timeout=30).status_code == 200
        finally:
            for sock in opened:
                sock.close()


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage() + (" TRACEBACK" if record.exc_info else ""))


def test_streams_whose_clients_stall_or_leave_end_in_one_line_each(tmp_path, cache):
    """Two streams that never read while 7 MB of events fill their sockets are ended after the stall
    limit; two more are closed by their clients with their sockets full. Each ends in one line of
    the stream's log, none in uvicorn's "Exception in ASGI application" (FastAPI's SSE keep-alive
    met the closed stream: anyio's BrokenResourceError), and every slot comes back."""
    settings = settings_for(tmp_path, cache, stream_stall_s=1.0)
    records = _Records()
    loggers = [logging.getLogger(name) for name in ("uvicorn.error", "app.api.event_stream")]
    for logger in loggers:
        logger.addHandler(records)
        logger.setLevel(logging.INFO)
    try:
        with live_app(settings) as (base, app):
            stalled = [stalled_get(base, "/api/events") for _ in range(2)]
            assert [status_of(sock) for sock in stalled] == [200, 200]
            for _ in range(900):  # 8 KB each: more than the sockets' buffers hold
                app.state.bus.publish("run_status", {"run_id": 1, "padding": "x" * 8000})
            wait_for(lambda: app.state.stream_slots.held == 0, "the stalled streams to be ended", 60)
            leaving = [stalled_get(base, "/api/events") for _ in range(2)]
            assert [status_of(sock) for sock in leaving] == [200, 200]
            for _ in range(900):
                app.state.bus.publish("run_status", {"run_id": 1, "padding": "x" * 8000})
            time.sleep(0.5)
            for sock in stalled + leaving:
                sock.close()
            wait_for(lambda: app.state.stream_slots.held == 0, "the closed streams' slots to come back", 30)
            wait_for(lambda: len(records.lines) >= 4, "a line for each stream", 30)
    finally:
        for logger in loggers:
            logger.removeHandler(records)
    assert not [line for line in records.lines if "Exception in ASGI" in line or "TRACEBACK" in line], records.lines
    assert sum("took nothing for 1 s" in line for line in records.lines) == 2, records.lines
    assert sum("event stream of address 127.0.0.1" in line for line in records.lines) == 4, records.lines
