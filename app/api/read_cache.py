"""The hot reads' answers, serialized once and shared by every client: `GET /api/runs/{id}` and
`GET /api/runs`, which every open dashboard tab asks again whenever the event stream says something
changed (and while it is down, every 2 s).

An answer is the JSON bytes of its response model, built in the thread pool (a database session,
the model, pydantic's own serializer) and kept with its ETag, a hash of those bytes. It stays good
while nothing has been published on the event bus since it was built and for `TTL_S` at most:
every change the server stores is published after it is committed (app/runs/recorder.py), so the
bus's message count says whether anything may have changed; the age bound covers the answer's
clock-derived fields (`elapsed_s`, `eta_s`, a pending reset's `waited_s`) and a write that
published nothing. A build started before a message was published is kept under the count it saw,
so it is stale as soon as it is stored; requests that miss together share one build.

The answer carries `ETag` and `Cache-Control: no-cache`, so a browser keeps it and asks again with
`If-None-Match` (fetch's default cache mode does so by itself); a request whose tag is the current
answer's gets `304 Not Modified` with no body. Everything here runs on the event loop: a hit
touches neither the thread pool nor the database."""
from __future__ import annotations

import asyncio
import hashlib
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass

from fastapi import Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel
from sqlalchemy.orm import Session

from app.api.bus import EventBus

TTL_S = 0.5  # the oldest an answer is given: its clock-derived fields are at most this much behind
MAX_ENTRIES = 256  # answers kept (least recently used dropped): runs pages and list pages
CACHE_CONTROL = "no-cache"  # keep it, but ask again (If-None-Match) before every use
CONDITIONAL = {304: {"description": "Not Modified: `If-None-Match` names the current answer's ETag (no body)"}}


@dataclass(frozen=True)
class Answer:
    body: bytes
    etag: str
    version: int  # the bus's message count when its build began
    made: float  # time.monotonic() then

    def response(self, if_none_match: str | None) -> Response:
        headers = {"ETag": self.etag, "Cache-Control": CACHE_CONTROL}
        if if_none_match is not None and _matches(if_none_match, self.etag):
            return Response(status_code=304, headers=headers)
        return Response(self.body, media_type="application/json", headers=headers)


def _matches(if_none_match: str, etag: str) -> bool:
    """If-None-Match's weak comparison (RFC 9110 §13.1.2): `*`, or any listed tag equal to `etag`
    once a `W/` prefix is dropped."""
    tags = [t.strip() for t in if_none_match.split(",")]
    return "*" in tags or etag in (t.removeprefix("W/") for t in tags)


def etag_of(body: bytes) -> str:
    return f'"{hashlib.blake2b(body, digest_size=12).hexdigest()}"'


class ReadCache:
    """Answers by key (a route and its parameters), good while `bus` has published nothing since
    their build began and for `ttl_s`."""

    def __init__(self, bus: EventBus, ttl_s: float = TTL_S, max_entries: int = MAX_ENTRIES) -> None:
        self.bus, self.ttl_s, self.max_entries = bus, ttl_s, max_entries
        self._answers: OrderedDict[Hashable, Answer] = OrderedDict()
        self._building: dict[tuple[Hashable, int], asyncio.Future[Answer]] = {}
        self.builds = 0  # how many answers were built (the tests count them)

    def _current(self, key: Hashable) -> Answer | None:
        answer = self._answers.get(key)
        if answer is None:
            return None
        if answer.version != self.bus.version or time.monotonic() - answer.made > self.ttl_s:
            del self._answers[key]
            return None
        self._answers.move_to_end(key)
        return answer

    async def answer(self, key: Hashable, build: Callable[[], bytes]) -> Answer:
        """The current answer for `key`, else one made by `build()` (blocking: it runs in the thread
        pool, once for every request that misses meanwhile at the same bus count)."""
        if (answer := self._current(key)) is not None:
            return answer
        version = self.bus.version
        pending = self._building.get((key, version))
        if pending is None:
            pending = asyncio.ensure_future(self._build(key, version, build))
            self._building[(key, version)] = pending
            pending.add_done_callback(lambda _: self._building.pop((key, version), None))
        return await asyncio.shield(pending)

    async def _build(self, key: Hashable, version: int, build: Callable[[], bytes]) -> Answer:
        made = time.monotonic()
        body = await run_in_threadpool(build)
        self.builds += 1
        answer = Answer(body, etag_of(body), version, made)
        self._answers[key] = answer
        self._answers.move_to_end(key)
        while len(self._answers) > self.max_entries:
            self._answers.popitem(last=False)
        return answer


def read_cache(request: Request) -> ReadCache:
    """The app's cache, made on first use for the event bus the app's lifespan made (a new bus, as
    a restarted app has, gets a new cache). Called on the event loop only."""
    state = request.app.state
    cache: ReadCache | None = getattr(state, "read_cache", None)
    if cache is None or cache.bus is not state.bus:
        cache = state.read_cache = ReadCache(state.bus)
    return cache


async def cached(request: Request, key: Hashable, make: Callable[[Session], BaseModel]) -> Response:
    """The response to a read whose answer is `make(session)`'s JSON, from the cache (304 where the
    request's If-None-Match names it)."""
    sessions = request.app.state.sessions

    def build() -> bytes:
        with sessions() as session:
            return make(session).model_dump_json().encode()

    answer = await read_cache(request).answer(key, build)
    return answer.response(request.headers.get("if-none-match"))
