"""The live event stream's response (GET /api/events): Server-Sent Events from a bus subscription,
with keep-alive comments, that ends quietly however its client leaves.

FastAPI's own SSE support (a generator endpoint with `EventSourceResponse`) runs the generator and
its keep-alive timer as two tasks joined by a one-item memory stream. When a client that had
stopped reading goes away, the timer's pending send meets the closed stream, and the request ends
in `Exception in ASGI application`: an ExceptionGroup of anyio's BrokenResourceError, a traceback
for every stalled stream closed (1,299 of them after a flood of 992). Here one async generator does
both inside the response's own task: a client that leaves cancels it where it waits, a client that
takes nothing for `stall_s` has its stream ended (`StallEnds`), and either way the stream's end is
one log line."""
from __future__ import annotations

import json
import logging
import time
from collections.abc import AsyncIterator

from fastapi.responses import StreamingResponse
from fastapi.sse import KEEPALIVE_COMMENT, format_sse_event
from starlette.types import Receive, Scope, Send

from app.api.bus import EventBus, Message, Subscription
from app.api.limits import StallEnds

log = logging.getLogger(__name__)

KEEPALIVE_S = 15.0  # a comment after this long without an event, so proxies keep the connection
RETRY_MS = 3000  # how soon a browser reconnects after the stream drops


class EventStream(StallEnds, StreamingResponse):
    """The messages of `subscription` (only run `run_id`'s, if given) as SSE, until the bus ends
    the subscription or the client leaves; the subscription is given back to `bus` either way."""

    media_type = "text/event-stream"

    def __init__(self, bus: EventBus, subscription: Subscription, run_id: int | None, client: str,
                 stall_s: float, keepalive_s: float = KEEPALIVE_S) -> None:
        self.bus, self.subscription, self.run_id, self.client = bus, subscription, run_id, client
        self.stall_s, self.keepalive_s = stall_s, keepalive_s
        self.began, self.why = time.monotonic(), "its client left"
        super().__init__(self._frames(), headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})

    def _wanted(self, message: Message) -> bool:
        return self.run_id is None or message.data.get("run_id") == self.run_id

    async def _frames(self) -> AsyncIterator[bytes]:
        """The stream's bytes: a first comment, then each wanted message, a keep-alive comment
        whenever nothing was sent for `keepalive_s`."""
        try:
            yield format_sse_event(comment="connected", retry=RETRY_MS)
            quiet_until = time.monotonic() + self.keepalive_s
            while True:
                try:
                    message = await self.subscription.next(max(0.0, quiet_until - time.monotonic()))
                except TimeoutError:
                    frame = KEEPALIVE_COMMENT
                else:
                    if message is None:  # the bus ended it: shutdown, or a client too far behind
                        self.why = "the server ended it"
                        return
                    if not self._wanted(message):
                        continue
                    frame = format_sse_event(data_str=json.dumps(message.data), event=message.event,
                                             id=str(message.id))
                yield frame
                quiet_until = time.monotonic() + self.keepalive_s
        finally:
            self.bus.unsubscribe(self.subscription)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:  # a stream ended for a stalled client leaves its generator suspended: close it now
            await self.body_iterator.aclose()  # type: ignore[attr-defined]

    def ended(self, stalled: bool) -> None:
        took = time.monotonic() - self.began
        if stalled:
            log.warning("ended the event stream of %s after %.0f s: it took nothing for %.0f s",
                        self.client, took, self.stall_s)
        else:
            log.info("the event stream of %s ended after %.0f s: %s", self.client, took, self.why)
