"""The in-process event bus: worker threads publish, SSE subscribers on the asyncio loop receive.

Each subscriber owns an asyncio queue fed through `call_soon_threadsafe`, so publishing never blocks
a training thread and never touches the event loop's state from another thread. A short history of
recent messages lets a reconnecting browser (EventSource's Last-Event-ID) catch up on what it missed.
A subscriber that falls too far behind is dropped (its stream ends; the browser reconnects)."""
from __future__ import annotations

import asyncio
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

HISTORY = 1000  # messages kept for reconnecting clients
QUEUE_LIMIT = 1000  # undelivered messages per subscriber before it is dropped


@dataclass(frozen=True)
class Message:
    id: int  # increases by one per message, process-wide
    event: str  # SSE event name: episode_ended, reset_due, run_status, ...
    data: dict[str, Any]


class Subscription:
    """One listener's queue; read it (`next`) on the event loop that created it."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._queue: asyncio.Queue[Message | None] = asyncio.Queue()

    def _put(self, message: Message | None) -> None:
        if message is not None and self._queue.qsize() >= QUEUE_LIMIT:
            message = None  # too slow a reader: end its stream rather than grow without bound
        self._queue.put_nowait(message)

    def deliver(self, message: Message | None) -> None:
        """Thread-safe: hand the message to the subscriber's loop (None ends the stream)."""
        try:
            self._loop.call_soon_threadsafe(self._put, message)
        except RuntimeError:  # the loop is closed: the client is gone
            pass

    async def next(self, timeout_s: float) -> Message | None:
        """The next message, None once the stream has ended; TimeoutError after `timeout_s` without
        one (an event stream sends its keep-alive then)."""
        return await asyncio.wait_for(self._queue.get(), timeout_s)


class EventBus:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subscribers: set[Subscription] = set()
        self._history: deque[Message] = deque(maxlen=HISTORY)
        self._listeners: list[Callable[[Message], None]] = []
        self._next_id = 1

    @property
    def version(self) -> int:
        """How many messages have been published: a cached read (app/api/read_cache.py) built at
        another count may be stale. It moves on before any subscriber or listener gets the message."""
        return self._next_id - 1

    def listen(self, listener: Callable[[Message], None]) -> None:
        """Call `listener` with every message, in the publishing thread: it must only queue it
        (app/api/notify.py's Notifier does)."""
        with self._lock:
            self._listeners.append(listener)

    def publish(self, event: str, data: dict[str, Any]) -> Message:
        with self._lock:
            message = Message(self._next_id, event, data)
            self._next_id += 1
            self._history.append(message)
            subscribers, listeners = list(self._subscribers), list(self._listeners)
        for subscriber in subscribers:
            subscriber.deliver(message)
        for listener in listeners:
            listener(message)
        return message

    def subscribe(self, last_event_id: int | None = None) -> Subscription:
        """Call on the event loop. With `last_event_id`, the retained messages after it come first."""
        subscription = Subscription(asyncio.get_running_loop())
        with self._lock:
            if last_event_id is not None:
                for message in self._history:
                    if message.id > last_event_id:
                        subscription._put(message)
            self._subscribers.add(subscription)
        return subscription

    def unsubscribe(self, subscription: Subscription) -> None:
        with self._lock:
            self._subscribers.discard(subscription)

    def close(self) -> None:
        """End every stream (server shutdown), so open SSE responses finish."""
        with self._lock:
            subscribers, self._subscribers = list(self._subscribers), set()
        for subscriber in subscribers:
            subscriber.deliver(None)
