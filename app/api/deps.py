"""Dependencies of the API routes, as `Annotated` aliases (FastAPI full-stack template style).

`OperatorDep` guards every route that changes state: it checks the bearer token (app/api/auth.py, tokens
from `dbap token create`) and gives the token's name, which the reset record shows as "acknowledged by".

A request's database session ends when its route function returns, before the response is sent
(`scope="function"`), so a client that reads slowly, or never, holds no connection of the pool: the
routes build their answer inside the function. `ExportDep` and `StreamSlotDep` hold a slot of their
client's (app/api/limits.py) until the response has been sent instead; `ReplayRateDep` counts a
replay link against its client's rate."""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path as FilePath  # fastapi's Path is the URL parameter
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from pydantic import BeforeValidator
from sqlalchemy.orm import Session, sessionmaker

from app.api.auth import require_operator, signed_in_as
from app.api.bus import EventBus
from app.api.limits import Slots
from app.config import Settings
from app.runs.errors import RunNotFound
from app.runs.long_horizon import LongHorizonQueries
from app.runs.scheduler import JobRunner
from storage import runs as run_store
from storage.models import Run

ID_MAX = 2**62  # beyond SQLite's integer range a lookup would fail instead of answering 404


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.sessions() as session:
        yield session


def client_of(request: Request) -> str:
    """Who a cap counts a request as: its operator where it carries a valid token (an operator's
    scripts on several addresses are one client), else its peer address (a proxy in front makes
    every anonymous client one)."""
    operator = signed_in_as(request)
    if operator is not None:
        return f"operator {operator}"
    return f"address {request.client.host if request.client is not None else 'unknown'}"


@contextmanager
def _slot(request: Request, slots: Slots) -> Iterator[str]:
    """A slot of `slots` held for the request's client (given) until the block ends."""
    client = client_of(request)
    slots.take(client)
    try:
        yield client
    finally:
        slots.give_back(client)


def hold_export(request: Request) -> Iterator[list[FilePath]]:
    """An export slot of the request's client (429 beyond the cap) while its zip is sent, and a list
    of files the route made for the response, deleted once it has been sent or the client left."""
    files: list[FilePath] = []
    with _slot(request, request.app.state.export_slots):
        try:
            yield files
        finally:
            for path in files:
                path.unlink(missing_ok=True)


def hold_stream(request: Request) -> Iterator[str]:
    """An event-stream slot of the request's client (429 beyond the caps) while the stream is open;
    gives the client, for the stream's log line."""
    with _slot(request, request.app.state.stream_slots) as client:
        yield client


def count_replay(request: Request) -> None:
    """One replay link of the request's client against the replay rate (429 beyond it)."""
    request.app.state.replay_rate.take(client_of(request))


def get_sessions(request: Request) -> sessionmaker[Session]:
    """The session factory, for a route that must end its transaction before it is done (an export)."""
    return request.app.state.sessions


def get_runner(request: Request) -> JobRunner:
    return request.app.state.runner


def get_queries(request: Request) -> LongHorizonQueries:
    return request.app.state.queries


def get_bus(request: Request) -> EventBus:
    return request.app.state.bus


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def stored_run(session: Session, run_id: int) -> Run:
    """The run's row, or RunNotFound (answered 404)."""
    run = run_store.get_run(session, run_id)
    if run is None:
        raise RunNotFound(f"run {run_id} does not exist")
    return run


SessionDep = Annotated[Session, Depends(get_session, scope="function")]
SessionsDep = Annotated[sessionmaker[Session], Depends(get_sessions)]
ExportDep = Annotated[list[FilePath], Depends(hold_export)]
StreamSlotDep = Annotated[str, Depends(hold_stream)]
ReplayRateDep = Annotated[None, Depends(count_replay)]
RunnerDep = Annotated[JobRunner, Depends(get_runner)]
QueriesDep = Annotated[LongHorizonQueries, Depends(get_queries)]
BusDep = Annotated[EventBus, Depends(get_bus)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
OperatorDep = Annotated[str, Depends(require_operator)]


def _decimal(value: object) -> object:
    """Ids and counts in a URL are plain ASCII digits. FastAPI's lax int parsing would also take " 6",
    "\\x0b6", "+6" or "6_0" as 6 — requests the OpenAPI schema calls invalid, so they get a 422 here."""
    if isinstance(value, str) and not (value.isascii() and value.isdigit()):
        raise ValueError("must be a non-negative integer written in decimal digits")
    return value


Digits = BeforeValidator(_decimal)
RunId = Annotated[int, Path(ge=1, le=ID_MAX, description="run id"), Digits]
EpisodeIndex = Annotated[int, Path(ge=1, le=ID_MAX, description="1-based practice episode number"), Digits]
ResetId = Annotated[int, Path(ge=1, le=ID_MAX, description="reset id"), Digits]
JobId = Annotated[int, Path(ge=1, le=ID_MAX, description="long-horizon query id"), Digits]
RunFilter = Annotated[int | None, Query(ge=1, le=ID_MAX, description="only this run's"), Digits]
Offset = Annotated[int, Query(ge=0, le=2**31), Digits]
Limit = Annotated[int, Query(ge=1, le=1000), Digits]
