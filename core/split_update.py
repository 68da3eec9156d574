"""An agent's update made on two cores: its two halves (IQL.update_halves) on two processes that share
the networks' memory, the same arithmetic as the update in one process, bit for bit.

Pretraining is the longest phase of a first run (60,000 updates of the quick preset, 495 s of 863 s on
one core) and its updates are matrix products that one core runs near its limit. Two torch threads in one
process also use a second core (149 quick updates a second against 88 on one thread, split 156;
results/first_run.json), but they sum in another order, so their run is not the one-core run and cannot
share its pretrained cache; a split is that run bit for bit. IQL's update is three
losses made from the networks as they were before it: the critic's, which reads the value, and the
value's and the actor's, which read the target critic. So this process makes the critic's half and a
helper process the value's and the actor's, each from the same batch, with every network's weights in
shared memory. Two barriers keep the one order that matters: both halves' gradients are made before
either half writes a network the other reads, and both halves' writes are done before the next batch.

The helper has no replay buffer and draws no random number: this process samples each batch, as the
serial loop does, and copies it into a shared batch. Its statistics come back through shared memory
after every update; its optimizers' moments, which it made itself, by `sync` (before a checkpoint) and
`close`.
"""
from __future__ import annotations

import io
import multiprocessing
import os
import queue
import threading
from collections.abc import Callable
from typing import Any

import torch

POLL_S = 1.0  # how often a waiting side checks that the other is still there
MAX_STATS = 32  # room for the helper's statistics of one update
UPDATE, SYNC, STOP = 0, 1, 2  # what the helper is woken for


class HelperGone(RuntimeError):
    """The other process of a split update ended while this one waited for it."""


def _wait(sem: Any, alive: Callable[[], bool], who: str) -> None:
    """Acquire `sem`, checking every POLL_S that `alive()` still holds (a pause may last hours)."""
    while not sem.acquire(timeout=POLL_S):
        if not alive():
            raise HelperGone(f"the {who} of a split update ended while the other waited for it")


def _optimizers(agent) -> dict[str, torch.optim.Optimizer]:
    """The optimizers of the helper's half: the only state it makes outside the shared memory."""
    return {name: part for name, part in agent.parts().items()
            if isinstance(part, torch.optim.Optimizer) and name != "critic_optim"}


def _optimizer_bytes(agent) -> bytes:
    """As bytes: tensors sent as shared memory need their sender alive until they are opened."""
    state = io.BytesIO()
    torch.save({name: optim.state_dict() for name, optim in _optimizers(agent).items()}, state)
    return state.getvalue()


def _helper(inbox: Any, outbox: Any, to_helper: Any, to_main: Any, command: Any, parent: int) -> None:
    """The helper's loop: woken for an update (the second half on the shared batch, between the two
    barriers, its statistics into shared memory), a sync (its optimizers' state to the outbox) or the
    end (the same, then it returns). It also returns when its parent is gone."""
    agent, batch, stats_out, online, threads = inbox.get()
    torch.set_num_threads(threads)  # the caller's: a matrix product's rounding depends on its threads
    to_main.release()  # received: the sender's tensors are all in shared memory now
    half = agent.update_halves(online)[1]
    alive = lambda: os.getppid() == parent  # noqa: E731
    keys_sent = False
    try:
        while True:
            _wait(to_helper, alive, "process that samples")
            if command.value != UPDATE:
                outbox.put(_optimizer_bytes(agent))
                if command.value == STOP:
                    return
                continue
            write, values = half(batch)
            to_main.release()  # this half has read the networks and made its gradients
            _wait(to_helper, alive, "process that samples")  # and so has the other
            write()
            stats_out[:len(values)] = torch.stack([v.detach().double() for v in values.values()])
            if not keys_sent:
                outbox.put(list(values))
                keys_sent = True
            to_main.release()
    except HelperGone:
        return


class SplitUpdate:
    """`update(batch)` in place of `agent.update(batch, online)`, on this process and one helper.
    `sync()` brings the helper's optimizer state into `agent` (a checkpoint needs it), `close()` does
    and ends the helper, `abort()` only ends it."""

    def __init__(self, agent, batch: dict[str, torch.Tensor], online: bool = False) -> None:
        if not hasattr(agent, "update_halves"):
            raise ValueError(f"a {type(agent).__name__} update does not split in two (it has no update_halves)")
        self.agent, self.online = agent, online
        self._first = agent.update_halves(online)[0]
        # the batch every update is copied into, in shared memory, its shapes those of `batch`
        self._batch = {k: torch.empty_like(v).share_memory_() for k, v in batch.items()}
        self._stats = torch.zeros(MAX_STATS, dtype=torch.float64).share_memory_()
        self._keys: list[str] | None = None
        ctx = multiprocessing.get_context("spawn")  # spawn, not fork: torch's thread pool
        self._to_helper, self._to_main, self._command = ctx.Semaphore(0), ctx.Semaphore(0), ctx.Value("i", UPDATE)
        # kept on self: a queue collected here would take its lock with it before the helper opens it
        self._inbox, self._outbox = ctx.Queue(), ctx.Queue()
        self._process = ctx.Process(target=_helper, daemon=True, name="split-update",
                                    args=(self._inbox, self._outbox, self._to_helper, self._to_main, self._command,
                                          os.getpid()))
        self._process.start()
        # the tensors through a queue, not the spawn arguments (the semaphores only go those): pickled for
        # a queue they go as shared memory, the agent's weights moved into it in place, so this process's
        # optimizers and the helper's write the same memory
        self._inbox.put((agent, self._batch, self._stats, online, torch.get_num_threads()))
        self._lock = threading.Lock()  # one update, sync or close at a time
        self._closed = False
        # Until the helper has them, the queue's thread may be moving a weight into shared memory, so
        # nothing here reads or writes one before (a step made meanwhile would be lost with the old memory).
        self._wait()

    @property
    def helper_pid(self) -> int | None:
        return self._process.pid

    def _wait(self) -> None:
        _wait(self._to_main, self._process.is_alive, "helper process")

    def _receive(self) -> Any:
        while True:
            try:
                return self._outbox.get(timeout=POLL_S)
            except queue.Empty:
                if not self._process.is_alive():
                    raise HelperGone(f"the helper process of a split update ended (exit code "
                                     f"{self._process.exitcode})") from None

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One update on `batch` (the fields and shapes of the first): the critic's half here, the rest on
        the helper. Its statistics, both halves', as `agent.update` returns them."""
        with self._lock:
            for name, shared in self._batch.items():
                shared.copy_(batch[name])
            self._to_helper.release()  # the helper starts its half on the batch
            write, values = self._first(self._batch)
            self._wait()  # the helper's half has read every network it reads and made its gradients
            self._to_helper.release()  # and so has this one: the helper may write
            write()
            stats = self.agent.stats(values)
            self._wait()  # the helper's writes are done: the next batch may come
            if self._keys is None:
                self._keys = self._receive()
            self.agent.updates += 1
            return {**stats, **dict(zip(self._keys, self._stats[:len(self._keys)].tolist()))}

    def _pull(self, command: int) -> None:
        self._command.value = command
        self._to_helper.release()
        state = torch.load(io.BytesIO(self._receive()), weights_only=True)
        for name, optim in _optimizers(self.agent).items():
            optim.load_state_dict(state[name])

    def sync(self) -> None:
        """The helper's optimizer moments into `agent`'s optimizers, so its state_dict is whole."""
        with self._lock:
            self._pull(SYNC)
            self._command.value = UPDATE

    def close(self) -> None:
        """`sync`, then end the helper. A second call does nothing."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._pull(STOP)
            finally:
                self._process.join(timeout=10)
                if self._process.is_alive():
                    self._process.kill()

    def abort(self) -> None:
        """End the helper without its state (the update loop failed or was stopped)."""
        self._closed = True
        self._process.kill()
        self._process.join(timeout=10)
