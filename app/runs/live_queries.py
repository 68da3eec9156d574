"""Long-horizon queries on a training run's live policy: asked of its worker, which answers with a
snapshot of the policy beside practice (app/runs/worker.py), and waited on by the asker
(app/runs/long_horizon.py) as a Future. Once the worker is gone, every query still waiting fails
and new ones are refused, so no asker waits on a worker that will never answer."""
from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from app.runs.errors import RunConflict
from app.runs.messages import Query, QueryAnswered


class LiveQueries:
    """One worker's queries in flight, by id; `send` delivers a query to the worker."""

    def __init__(self, send: Callable[[Query], None]) -> None:
        self._send = send
        self._lock = threading.Lock()
        self._next = 1
        self._waiting: dict[int, Future[dict[str, Any]]] = {}
        self._closed = False

    def ask(self, start: int, goal: int) -> Future[dict[str, Any]] | None:
        """Send the query; its answer comes as the Future's result (None: the worker is gone)."""
        with self._lock:
            if self._closed:
                return None
            query = Query(self._next, start, goal)
            self._next += 1
            future: Future[dict[str, Any]] = Future()
            self._waiting[query.query_id] = future
        self._send(query)
        return future

    def answer(self, message: QueryAnswered) -> None:
        """The worker's answer: the query's result, or its error as a RuntimeError."""
        with self._lock:
            future = self._waiting.pop(message.query_id, None)
        if future is None:
            return
        if message.error is None:
            future.set_result(message.result)
        else:
            future.set_exception(RuntimeError(message.error))

    def close(self, reason: str) -> None:
        """The worker is gone: the queries still waiting fail with RunConflict(`reason`)."""
        with self._lock:
            self._closed = True
            waiting, self._waiting = self._waiting, {}
        for future in waiting.values():
            future.set_exception(RunConflict(reason))
