"""Runs as Ray actors (`DBAP_EXECUTOR=ray`): for a lab whose runs outgrow one machine, each run's
worker (app/runs/worker.py) trains in an actor on a Ray cluster, `DBAP_RAY_ADDRESS` (unset: a local Ray).

The contract is the `Worker` protocol's (app/runs/executor.py), as for a local worker: the server
stores, then publishes, every message the worker reports; stop, pause, resume, reset
acknowledgements and long-horizon queries reach it; `end` kills the actor; an actor that dies is
reported gone, and its run fails with the reason. The actor holds the worker's two queues: the
server collects what the worker sent with a blocking call (`collect`, at most `COLLECT_S` long) and
delivers its own messages one call each, in order (a threaded actor may run concurrent calls out of
order, so deliveries go one at a time).
An actor is owned by the server's Ray driver: when the server dies, Ray ends its actors.

The cluster's nodes need dbap importable (the same version as the server) and the server's data
folder (DBAP_DATA_DIR: run folders, checkpoints; DBAP_CACHE_DIR; the datasets) at the same paths.
"""
from __future__ import annotations

import logging
import os
import queue
import threading
from typing import Any

import ray
from ray.exceptions import RayError

from app.runs import worker
from app.runs.executor import EXIT_WAIT_S, ExecutorError, OnExit, OnMessage
from app.runs.messages import Ended, RunSpec, ToServer, ToWorker

log = logging.getLogger(__name__)

COLLECT_S = 0.5  # one collect call waits at most this long for the worker's next message
# A Ray this process starts runs its workers at a niceness 15 above its own by default: on a busy
# machine an actor then gets next to no CPU (a smoke run took minutes to start). Ours train at the server's.
LOCAL_NICENESS = ("RAY_worker_niceness", "0")


def connect(address: str | None) -> None:
    """Join the cluster at `address` (None: the one RAY_ADDRESS names, else a new local Ray), unless
    this process already did (tests start a local Ray of their own)."""
    if ray.is_initialized():
        return
    os.environ.setdefault(LOCAL_NICENESS[0], LOCAL_NICENESS[1])
    try:
        ray.init(address=address)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise ExecutorError(f"DBAP_RAY_ADDRESS={address}: cannot connect to a Ray cluster ({e})") from None


class _Queues:
    """app.runs.worker.Channel over two queues inside the actor (the server's end is the actor's methods)."""

    def __init__(self) -> None:
        self.to_server: queue.Queue[ToServer] = queue.Queue()
        self.to_worker: queue.Queue[ToWorker] = queue.Queue()

    def send(self, message: ToServer) -> None:
        self.to_server.put(message)

    def recv(self) -> ToWorker:
        return self.to_worker.get()


@ray.remote(max_concurrency=4)  # train, collect, deliver and pid run side by side
class RunActor:
    def __init__(self) -> None:
        self._queues = _Queues()

    def pid(self) -> int:
        return os.getpid()

    def train(self, spec: RunSpec) -> None:
        """The whole run (returns once the worker reported Ended)."""
        worker.serve(self._queues, spec)

    def deliver(self, message: ToWorker) -> None:
        self._queues.to_worker.put(message)

    def collect(self) -> list[ToServer]:
        """What the worker sent since the last call: waits up to COLLECT_S for the first message."""
        try:
            found = [self._queues.to_server.get(timeout=COLLECT_S)]
        except queue.Empty:
            return []
        while True:
            try:
                found.append(self._queues.to_server.get_nowait())
            except queue.Empty:
                return found


def _death(error: BaseException) -> str:
    """An actor's death as one line (Ray's messages run to many)."""
    first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    return f"the run's Ray actor died ({type(error).__name__}: {first})"


class RayWorker:
    """One run's worker as a Ray actor, asking for as many CPUs as the run has torch threads."""

    def __init__(self, spec: RunSpec, on_message: OnMessage, on_exit: OnExit) -> None:
        self._spec, self._on_message, self._on_exit = spec, on_message, on_exit
        self._actor: Any = None  # RunActor's handle, once started
        self._training: Any = None  # the ObjectRef of its train call
        self._pid: int | None = None
        self._outbox: queue.Queue[ToWorker | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, name=f"run-{spec.run_id}-ray-reader", daemon=True)
        self._sender = threading.Thread(target=self._deliver, name=f"run-{spec.run_id}-ray-sender", daemon=True)

    def start(self) -> None:
        self._actor = RunActor.options(num_cpus=self._spec.torch_threads).remote()
        self._training = self._actor.train.remote(self._spec)
        self._reader.start()
        self._sender.start()

    @property
    def pid(self) -> int | None:
        return self._pid

    def send(self, message: ToWorker) -> None:
        self._outbox.put(message)

    def end(self) -> None:
        """Kill the actor now (it is not restarted); nothing once its exit was reported (a stop's timer
        may fire after the server has left Ray, and a Ray call then would start a Ray of its own)."""
        if self._reader.is_alive():
            ray.kill(self._actor)

    def join(self, timeout_s: float) -> bool:
        self._reader.join(timeout_s)
        return not self._reader.is_alive()

    def _deliver(self) -> None:
        """Messages to the worker one at a time, in the order sent; ends when the reader is done."""
        while (message := self._outbox.get()) is not None:
            try:
                ray.get(self._actor.deliver.remote(message))
            except RayError:
                pass  # the actor is gone: its exit is reported by the reader

    def _read(self) -> None:
        death = "the run's Ray actor ended without a word"
        try:
            self._pid = ray.get(self._actor.pid.remote())
            ended = False
            while not ended:
                for message in ray.get(self._actor.collect.remote()):
                    try:
                        self._on_message(message)
                    except Exception:  # a bad message must not leave the run without an owner
                        log.exception("handling %s from Ray actor %s failed", type(message).__name__, self._pid)
                    ended = ended or isinstance(message, Ended)
            ray.wait([self._training], timeout=EXIT_WAIT_S)
        except RayError as e:
            death = _death(e)
        except Exception as e:  # a message the server cannot read
            log.exception("reading from Ray actor %s failed", self._pid)
            death = f"the run's Ray actor could not be read ({type(e).__name__}: {e})"
        ray.kill(self._actor)  # an ended actor still holds its CPUs until killed
        self._outbox.put(None)
        self._on_exit(death)
