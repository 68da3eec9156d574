"""Practice with an actor beside its learner (PracticeSettings.actor_learner): the env is stepped with
a published copy of the policy while the updates it owes are made on a thread of their own.

In the serial loop (the paper's) the robot stands still while an episode's updates run: 100 updates of
the quick preset after a 200-step episode, 1.3 s at 75 updates/s on one core. Split, as SERL's actor
and learner nodes are, the actor goes on to its next episode at once and acts with the weights the
learner last published (SERL's learner publishes every `steps_per_update` updates, we every
`publish_every`), and the learner makes exactly the updates the serial loop would (`updates_per_step`
of every learning step), waiting when it has made them all. The actor waits only where the learner is more than `max_lag`
updates behind (about one episode's worth), so the policy that acts is at most an episode old and the
results stay comparable with the serial loop's; before an evaluation, a checkpoint or the end the
learner catches up (`drain`), so those see every update the serial loop would have made.

Threads, not processes: torch releases the GIL inside its kernels and MuJoCo inside mj_step (a Python
loop ran on through a 1.7 s mj_step call in another thread), and the
actor's part on a robot is a few ms of a 80 ms control period. In simulation the two share the GIL
for their Python (measured on 2 cores: the actor alone 478 steps/s, beside a learner 132; the
learner 75 updates/s either way).
"""
from __future__ import annotations

import copy
import threading
import time
from collections.abc import Callable

import numpy as np
import torch

from core.agents.common import act_with


class PublishedPolicy:
    """The actor's copy of the agent's acting network, refreshed by `publish` (an in-place copy of
    the learner's weights, ~0.1 ms), sampling from a generator of its own so that acting and the
    learner's sampled targets never share a stream."""

    def __init__(self, agent, seed: int) -> None:
        self._source = agent.acting_actor
        self._net = copy.deepcopy(self._source).requires_grad_(False)
        self._lock = threading.Lock()
        self.generator = torch.Generator(device=agent.device).manual_seed(seed)

    def publish(self) -> None:
        with torch.no_grad(), self._lock:
            for mine, theirs in zip(self._net.state_dict().values(), self._source.state_dict().values()):
                mine.copy_(theirs)

    def act(self, x: np.ndarray) -> np.ndarray:
        with self._lock:
            return act_with(self._net, x, False, self.generator)


class BackgroundLearner:
    """A thread that makes the updates practice owes (`owe`), one `update()` at a time, publishing
    the policy every `publish_every`; `drain` waits until none are owed. An error in an update is
    raised again in the actor's thread at its next `owe` or `drain`."""

    def __init__(self, update: Callable[[], object], policy: PublishedPolicy, max_lag: int,
                 publish_every: int = 10) -> None:
        self._update, self._policy = update, policy
        self._max_lag, self._publish_every = max(1, max_lag), max(1, publish_every)
        self._owed = 0
        self._closed = False
        self._error: BaseException | None = None
        self._changed = threading.Condition()
        self.waited_s = 0.0  # how long the actor waited on the learner (beyond max_lag, or in drain)
        self._thread = threading.Thread(target=self._run, name="learner", daemon=True)
        self._thread.start()

    def owe(self, updates: int) -> None:
        """Hand the learner `updates` more updates; returns at once unless it is over `max_lag` behind."""
        with self._changed:
            self._raise()
            self._owed += updates
            self._changed.notify_all()
        self._wait_until(lambda: self._owed <= self._max_lag)

    def drain(self) -> None:
        """Wait until every owed update is made and published."""
        self._wait_until(lambda: self._owed == 0)

    def close(self) -> None:
        """Stop the thread; updates still owed are not made (a stopped run's last ones)."""
        with self._changed:
            self._closed = True
            self._changed.notify_all()
        self._thread.join()

    def _wait_until(self, done: Callable[[], bool]) -> None:
        start = time.monotonic()
        with self._changed:
            while not done() and self._error is None and not self._closed:
                self._changed.wait()
            self.waited_s += time.monotonic() - start
            self._raise()

    def _raise(self) -> None:
        if self._error is not None:
            raise RuntimeError("the learner thread failed") from self._error

    def _run(self) -> None:
        made = 0
        while True:
            with self._changed:
                while self._owed == 0 and not self._closed:
                    self._changed.wait()
                if self._closed:
                    return
            try:
                self._update()
                made += 1
                if made % self._publish_every == 0 or self._owed == 1:
                    self._policy.publish()
            except BaseException as error:  # noqa: BLE001 - handed to the actor's thread
                with self._changed:
                    self._error = error
                    self._changed.notify_all()
                return
            with self._changed:
                self._owed -= 1
                self._changed.notify_all()
