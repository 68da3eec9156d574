"""Caps on what one client may hold open at once: exports being downloaded and live event streams.

A response that streams holds something for as long as its client reads (an export its temporary
zip and a file handle, an event stream a queue on the bus), and a client that never reads holds it
for ever. So each kind has a number of slots per client address (and for exports, in all); a request
beyond them gets `429 Too Many Requests` with `Retry-After`, and the slot is given back once its
response has been sent or its client has gone (a FastAPI dependency with `yield`, whose exit runs
after the response, disconnects included). A download whose client takes nothing for `stall_s`
is ended (`StallingFileResponse`), so a reader that never reads gives its slot back too."""
from __future__ import annotations

import logging
import threading
from collections import Counter
from typing import Any

import anyio
from fastapi import HTTPException, Request
from fastapi.responses import FileResponse
from starlette.types import Message, Receive, Scope, Send

log = logging.getLogger(__name__)


class Slots:
    """At most `per_client` held at once by one client address, and `overall` by all clients."""

    def __init__(self, what: str, per_client: int, overall: int, retry_after_s: int) -> None:
        self.what, self.per_client, self.overall, self.retry_after_s = what, per_client, overall, retry_after_s
        self._held: Counter[str] = Counter()
        self._lock = threading.Lock()

    def take(self, client: str) -> None:
        """Hold a slot for `client`, or HTTPException 429 naming the cap it met."""
        with self._lock:
            if self._held[client] >= self.per_client:
                cap = f"{self.per_client} per client"
            elif sum(self._held.values()) >= self.overall:
                cap = f"{self.overall} in all"
            else:
                self._held[client] += 1
                return
        raise HTTPException(429, f"too many {self.what} open at once ({cap}); finish one, or try again "
                                 f"in {self.retry_after_s} s", headers={"Retry-After": str(self.retry_after_s)})

    def give_back(self, client: str) -> None:
        with self._lock:
            self._held[client] -= 1
            if self._held[client] <= 0:
                del self._held[client]


def client_of(request: Request) -> str:
    """The address a cap counts by (the peer's; a proxy in front makes every client one)."""
    return request.client.host if request.client is not None else "unknown"


class _Stalled(Exception):
    pass


class StallingFileResponse(FileResponse):
    """A FileResponse that ends the download when its client has taken no bytes for `stall_s` (the
    server's socket buffer stays full): the connection is closed and the response's dependencies
    end, giving back its slot and deleting its file."""

    def __init__(self, *args: Any, stall_s: float, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.stall_s = stall_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        async def send_or_give_up(message: Message) -> None:
            try:
                with anyio.fail_after(self.stall_s):
                    await send(message)
            except TimeoutError:
                raise _Stalled from None

        try:
            await super().__call__(scope, receive, send_or_give_up)
        except _Stalled:  # uvicorn closes a connection whose response was not completed
            log.warning("ended the download of %s: its client took nothing for %.0f s", self.path, self.stall_s)
