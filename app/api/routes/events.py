"""The live event stream (Server-Sent Events) the browser listens to instead of polling."""
from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Header
from fastapi.sse import EventSourceResponse, ServerSentEvent

from app.api.deps import BusDep, Digits, RunFilter, StreamSlotDep
from app.api.schemas import Message

router = APIRouter(tags=["events"])

RETRY_MS = 3000  # how soon a browser reconnects after the stream drops


@router.get("/events", response_class=EventSourceResponse,
            responses={429: {"model": Message, "description": "too many streams open from this client (Retry-After)"}})
async def events(bus: BusDep, _: StreamSlotDep, run_id: RunFilter = None,
                 last_event_id: Annotated[int | None, Header(ge=0, le=2**62), Digits] = None) -> AsyncIterator[ServerSentEvent]:
    """Events named episode_ended, reset_due, reset_acknowledged, evaluation, run_status, progress,
    pretrained, checkpoint, long_horizon, run_deleted; `data` is JSON with a `run_id`. `?run_id=`
    keeps one run's; a reconnecting EventSource's Last-Event-ID replays what it missed (recent ones).
    At most `max_streams_per_client` open at once per client address: 429 beyond."""
    subscription = bus.subscribe(last_event_id)
    try:
        yield ServerSentEvent(comment="connected", retry=RETRY_MS)
        async for message in subscription:
            if run_id is None or message.data.get("run_id") == run_id:
                yield ServerSentEvent(data=message.data, event=message.event, id=str(message.id))
    finally:
        bus.unsubscribe(subscription)
