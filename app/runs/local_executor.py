"""The local executor (`DBAP_EXECUTOR=local`, the default): each run's worker (app/runs/worker.py) is a
child process of the server started with the `spawn` method (a fresh interpreter: no lock or thread
of the server's is inherited), reporting over a pipe. It keeps the `Worker` contract of
app/runs/executor.py.
"""
from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading

from app.runs import worker
from app.runs.executor import EXIT_WAIT_S, OnExit, OnMessage
from app.runs.messages import Ended, RunSpec, ToWorker

log = logging.getLogger(__name__)

KILL_AFTER_S = 2.0  # after SIGTERM, SIGKILL a worker that still runs this much later


def _exit_reason(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


class LocalWorker:
    """One run's worker process."""

    def __init__(self, spec: RunSpec, on_message: OnMessage, on_exit: OnExit) -> None:
        self._on_message, self._on_exit = on_message, on_exit
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._send_lock = threading.Lock()
        self._child = child
        # Not daemonic, so it may start processes of its own (play on every core, sim.demos.generate_play);
        # it ends with the server all the same: the server ends it at shutdown, and its watchdog when the
        # server dies (app.runs.worker.main).
        self._process = context.Process(target=worker.main, args=(child, spec, os.getpid()),
                                        name=f"dbap-run-{spec.run_id}", daemon=False)
        self._reader = threading.Thread(target=self._read, name=f"run-{spec.run_id}-reader", daemon=True)

    def start(self) -> None:
        """Start the process and read what it reports (separate from __init__, so the owner holds the
        handle before the first message arrives)."""
        self._process.start()
        self._child.close()  # only the worker holds its end now: the pipe reports EOF when the worker dies
        self._reader.start()

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def send(self, message: ToWorker) -> None:
        """Tell the worker; a worker that is already gone is not an error (its exit is reported)."""
        try:
            with self._send_lock:
                self._conn.send(message)
        except (BrokenPipeError, EOFError, OSError):
            pass

    def end(self) -> None:
        """SIGTERM now, SIGKILL if it still runs `KILL_AFTER_S` later."""
        if self._process.is_alive():
            self._process.terminate()
            killer = threading.Timer(KILL_AFTER_S, self._kill)
            killer.daemon = True
            killer.start()

    def _kill(self) -> None:
        if self._process.is_alive():
            self._process.kill()

    def join(self, timeout_s: float) -> bool:
        """Wait until the worker's exit has been reported; True if it was."""
        self._reader.join(timeout_s)
        return not self._reader.is_alive()

    def _read(self) -> None:
        try:
            while True:
                message = self._conn.recv()
                try:
                    self._on_message(message)
                except Exception:  # a bad message must not leave the run without an owner
                    log.exception("handling %s from worker %s failed", type(message).__name__, self.pid)
                if isinstance(message, Ended):
                    break
        except (EOFError, OSError):
            pass  # the worker is gone
        except Exception:  # a message torn by the worker's death
            log.exception("reading from worker %s failed", self.pid)
        self._process.join(EXIT_WAIT_S)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        self._conn.close()
        self._on_exit(f"the run's worker process ended unexpectedly ({_exit_reason(self._process.exitcode)})")
