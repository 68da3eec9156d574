"""The server's human reset (paper, Algorithm 2: a reset every `reset_every` episodes), asked of a
person through the browser: the gate records a pending reset, announces it, and blocks the run's
worker thread until the operator acknowledges it or the run stops."""
from __future__ import annotations

import threading
from typing import TYPE_CHECKING

from core.events import ResetDue

if TYPE_CHECKING:
    from app.jobs import JobRunner


class ServerResetGate:
    """core.interfaces.ResetGate for served runs: the reset is asked of a person, through the UI."""

    def __init__(self, runner: JobRunner, run_id: int, auto_reset: bool) -> None:
        self._runner, self._run_id, self._auto = runner, run_id, auto_reset
        self._cond = threading.Condition()
        self._acknowledged: set[int] = set()
        self._cancelled = False
        self.waiting_for: int | None = None  # id of the reset the worker is blocked on

    def wait(self, request: ResetDue) -> bool:
        reset = self._runner.open_reset(self._run_id, request)
        if reset.status != "pending":  # asked for before a restart: done already, or the run was stopped
            return reset.status == "acknowledged"
        with self._cond:
            self.waiting_for = reset.id
        if self._auto:
            self._runner.acknowledge(self._run_id, reset.id, by="auto")
        with self._cond:
            self._cond.wait_for(lambda: reset.id in self._acknowledged or self._cancelled)
            self.waiting_for = None
            return reset.id in self._acknowledged

    def acknowledged(self, reset_id: int) -> None:
        with self._cond:
            self._acknowledged.add(reset_id)
            self._cond.notify_all()

    def cancel(self) -> None:
        with self._cond:
            self._cancelled = True
            self._cond.notify_all()
