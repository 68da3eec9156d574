"""The live event stream (Server-Sent Events) the browser listens to instead of polling."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header

from app.api.deps import BusDep, Digits, RunFilter, SettingsDep, StreamSlotDep
from app.api.event_stream import EventStream
from app.api.schemas import Message

router = APIRouter(tags=["events"])
SSE_ITEM = {"type": "object", "properties": {"data": {"type": "string"}, "event": {"type": "string"},
                                             "id": {"type": "string"}, "retry": {"type": "integer", "minimum": 0}}}


@router.get("/events", response_class=EventStream, status_code=200,
            responses={200: {"content": {"text/event-stream": {"itemSchema": SSE_ITEM}}, "description": "the events"},
                       429: {"model": Message, "description": "too many streams open, from this client or in all "
                                                              "(Retry-After)"}})
async def events(bus: BusDep, client: StreamSlotDep, settings: SettingsDep, run_id: RunFilter = None,
                 last_event_id: Annotated[int | None, Header(ge=0, le=2**62), Digits] = None) -> EventStream:
    """Events named episode_ended, reset_due, reset_acknowledged, evaluation, run_status, progress,
    pretrained, checkpoint, long_horizon, run_deleted; `data` is JSON with a `run_id`. `?run_id=`
    keeps one run's; a reconnecting EventSource's Last-Event-ID replays what it missed (recent ones).
    At most `max_streams_per_client` open at once per client (its operator token, else its address)
    and `max_streams` in all: 429 beyond. A stream whose client takes nothing for `stream_stall_s`
    is ended."""
    return EventStream(bus, bus.subscribe(last_event_id), run_id, client, settings.stream_stall_s)
