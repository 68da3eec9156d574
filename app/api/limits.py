"""Caps on what clients may hold open or ask for: exports being downloaded, live event streams, and
episode replays asked for.

A response that streams holds something for as long as its client reads (an export its temporary
zip and a file handle, an event stream a queue on the bus and a keep-alive timer), and a client
that never reads holds it for ever. So each kind has a number of slots per client and in all: a
client is its operator (a request carrying a valid token), else its peer address, so a flood
spread over many addresses (127.0.0.0/8 is all loopback) still meets the overall cap. A request
beyond a cap gets `429 Too Many Requests` with `Retry-After`; the slot is given back once its
response has been sent or its client has gone (a FastAPI dependency with `yield`, whose exit runs
after the response, disconnects included). A response whose client takes nothing for `stall_s`
is ended (`StallEnds`), so a reader that never reads gives its slot back too.

Requests that answer at once but may be asked for in a flood (a replay link: an `<img>` tag on any
page can send it, no CORS needed) are rate-limited instead (`Rate`): a token bucket per client and
one for all clients."""
from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from typing import Any

import anyio
from fastapi import HTTPException
from fastapi.responses import FileResponse
from starlette.types import Message, Receive, Scope, Send

log = logging.getLogger(__name__)
IDLE_CLIENTS = 1024  # clients a Rate remembers before it forgets those whose bucket has filled again


def too_many(what: str, cap: str, retry_after_s: int, advice: str = "finish one, or try again") -> HTTPException:
    """The 429 a capped request gets, naming the cap it met and when to come back."""
    return HTTPException(429, f"too many {what} ({cap}); {advice} in {retry_after_s} s",
                         headers={"Retry-After": str(retry_after_s)})


class Slots:
    """At most `per_client` held at once by one client, and `overall` by all clients."""

    def __init__(self, what: str, per_client: int, overall: int, retry_after_s: int) -> None:
        self.what, self.per_client, self.overall, self.retry_after_s = what, per_client, overall, retry_after_s
        self._held: Counter[str] = Counter()
        self._lock = threading.Lock()

    def take(self, client: str) -> None:
        """Hold a slot for `client`, or HTTPException 429 naming the cap it met."""
        with self._lock:
            if self._held[client] >= self.per_client:
                cap = f"{self.per_client} per client"
            elif self._held.total() >= self.overall:
                cap = f"{self.overall} in all"
            else:
                self._held[client] += 1
                return
        raise too_many(f"{self.what} open at once", cap, self.retry_after_s)

    def give_back(self, client: str) -> None:
        with self._lock:
            self._held[client] -= 1
            if self._held[client] <= 0:
                del self._held[client]

    @property
    def held(self) -> int:
        """Slots held now, by all clients (the probes and tests read it)."""
        with self._lock:
            return self._held.total()


class _Bucket:
    """A token bucket refilled at `per_minute` a minute, holding a quarter of a minute's worth: a
    few requests at once (a human clicking), not a flood."""

    def __init__(self, per_minute: float) -> None:
        self.rate_s, self.burst = per_minute / 60.0, max(1.0, per_minute / 4)
        self.tokens, self.at = self.burst, time.monotonic()

    def refill(self, now: float) -> None:
        self.tokens = min(self.burst, self.tokens + (now - self.at) * self.rate_s)
        self.at = now

    def wait_s(self) -> int:
        """Whole seconds until the next token (what Retry-After says)."""
        return max(1, int((1.0 - self.tokens) / self.rate_s + 0.999))


class Rate:
    """At most `per_minute` requests a minute from one client and `overall_per_minute` from all
    clients together."""

    def __init__(self, what: str, per_minute: float, overall_per_minute: float) -> None:
        self.what, self.per_minute = what, per_minute
        self._overall = _Bucket(overall_per_minute)
        self._clients: dict[str, _Bucket] = {}
        self._lock = threading.Lock()

    def take(self, client: str) -> None:
        """Count one request of `client`, or HTTPException 429 with the seconds until it may ask again."""
        now = time.monotonic()
        with self._lock:
            bucket = self._clients.get(client) or self._remember(client, now)
            for b in (bucket, self._overall):
                b.refill(now)
            refused = next((b for b in (bucket, self._overall) if b.tokens < 1.0), None)
            if refused is None:
                bucket.tokens -= 1.0
                self._overall.tokens -= 1.0
                return
            cap = f"{refused.rate_s * 60:g} a minute {'per client' if refused is bucket else 'in all'}"
        raise too_many(self.what, cap, refused.wait_s(), advice="try again")

    def _remember(self, client: str, now: float) -> _Bucket:
        """A new client's bucket; past IDLE_CLIENTS, those that are full again are forgotten first
        (a full bucket is what a new one is), so a flood from many addresses cannot grow the table."""
        if len(self._clients) >= IDLE_CLIENTS:
            for key, b in list(self._clients.items()):
                b.refill(now)
                if b.tokens >= b.burst:
                    del self._clients[key]
        bucket = self._clients[client] = _Bucket(self.per_minute)
        return bucket


class _Stalled(Exception):
    pass


class StallEnds:
    """Mixed into a streaming response: the response ends when its client has taken no bytes for
    `stall_s` (the server's socket buffer stays full). The connection is then closed (uvicorn
    closes one whose response was not completed) and the response's dependencies end, giving back
    its slot; `ended` says how it ended, in one log line, no traceback."""

    stall_s: float

    def ended(self, stalled: bool) -> None:
        """Called once the response is over; `stalled`: ended here for its client's silence."""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        async def send_or_give_up(message: Message) -> None:
            try:
                with anyio.fail_after(self.stall_s):
                    await send(message)
            except TimeoutError:
                raise _Stalled from None

        try:
            await super().__call__(scope, receive, send_or_give_up)  # type: ignore[misc]
        except _Stalled:
            self.ended(stalled=True)
        else:
            self.ended(stalled=False)


class StallingFileResponse(StallEnds, FileResponse):
    """A FileResponse that ends the download when its client has taken no bytes for `stall_s`,
    deleting its file (app/api/deps.py `hold_export`)."""

    def __init__(self, *args: Any, stall_s: float, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.stall_s = stall_s

    def ended(self, stalled: bool) -> None:
        if stalled:
            log.warning("ended the download of %s: its client took nothing for %.0f s", self.path, self.stall_s)
