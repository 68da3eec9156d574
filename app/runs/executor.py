"""What the scheduler needs of a run's worker, wherever it executes: the `Worker` protocol, the
callbacks it reports through, and the constants both executors keep to.

`DBAP_EXECUTOR` picks the executor (app/runs/scheduler.py `make_executor`): `local`, the default, a
child process of the server (app/runs/local_executor.py); `ray`, a Ray actor on a cluster
(app/runs/ray_executor.py). Either is a `Worker`: the runner starts it, sends it messages, ends it,
and is told each message the worker reports (on a reader thread of the worker's) and, once, that the
worker is gone — with what to call its end should it have said nothing (it died). This module
imports neither executor, so each of them can import it.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from app.runs.messages import RunSpec, ToServer, ToWorker

EXIT_WAIT_S = 10.0  # a worker that reported Ended gets this long to exit before it is ended

OnMessage = Callable[[ToServer], None]
OnExit = Callable[[str], None]  # called once, with how the worker died should it not have reported Ended


class Worker(Protocol):
    """One run's worker, wherever it executes."""

    def start(self) -> None: ...

    @property
    def pid(self) -> int | None: ...  # its process id on the machine that runs it, once known

    def send(self, message: ToWorker) -> None: ...  # never raises: a gone worker's exit is reported

    def end(self) -> None: ...  # end it now, whatever it does

    def join(self, timeout_s: float) -> bool: ...  # True once its exit has been reported


WorkerFactory = Callable[[RunSpec, OnMessage, OnExit], Worker]


class ExecutorError(RuntimeError):
    """The configured executor cannot run workers (e.g. no Ray cluster at DBAP_RAY_ADDRESS)."""
