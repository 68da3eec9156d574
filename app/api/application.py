"""The supervisor app: REST API under /api, the live event stream, and the browser UI at /.

`create_app` builds everything from `Settings`; its lifespan brings the database schema up to date
(Alembic), recovers runs a dead process left behind (shown `interrupted`), and owns the JobRunner
whose worker processes train the runs."""
from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import TYPE_CHECKING, Any

from fastapi import Depends, FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from sqlalchemy.orm import Session, sessionmaker
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.routing import Match, Mount
from starlette.types import Scope

from app.api.auth import require_reader
from app.api.body_limit import BodyLimit
from app.api.bus import EventBus
from app.api.limits import Rate, Slots
from app.api.no_framing import NoFraming
from app.api.notify import notifier_from
from app.api.public import DATASETS_FOLDER
from app.api.replays import StoredReplays
from app.api.routes import (datasets, episodes, events, export, info, notifications, planning, resets, robots,
                            runs)
from app.api.schemas import Message
from app.config import Settings
from app.runs.errors import RunConflict, RunNotFound
from app.runs.long_horizon import LongHorizonQueries
from app.runs.recorder import Recorder
from app.runs.scheduler import JobRunner, make_executor
from storage.db import make_engine, make_session_factory, upgrade

if TYPE_CHECKING:
    from app.viz import PracticeViewer

log = logging.getLogger(__name__)

EXPORT_RETRY_S = 10  # Retry-After of an export refused for the cap: about what writing one zip takes
STREAM_RETRY_S = 30


def validation_message(errors: list[dict[str, Any]]) -> str:
    """Pydantic's errors as one readable line: 'elements: Value error, unknown element(s) ...'."""
    parts = []
    for err in errors:
        loc = list(err.get("loc", ()))
        if loc[:1] == ["body"] and len(loc) > 1 and isinstance(loc[1], str):
            loc = loc[1:]  # a field of the JSON body: name the field, as the config's docs do
        loc = [str(p) for p in loc]
        parts.append(f"{'.'.join(loc)}: {err['msg']}" if loc else err["msg"])
    return "; ".join(parts)


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {"model": Message, "description": "the body is not JSON (or not UTF-8)"},
    401: {"model": Message, "description": "no valid operator token (state changes; reads with DBAP_AUTH_READS)"},
    413: {"model": Message, "description": "request body too large"},
}


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RunNotFound)
    async def not_found(_: Request, exc: RunNotFound) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=404)

    @app.exception_handler(RunConflict)
    async def conflict(_: Request, exc: RunConflict) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=409)

    @app.exception_handler(RequestValidationError)
    async def invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{k: err[k] for k in ("loc", "msg", "type") if k in err} for err in exc.errors()]
        return JSONResponse({"detail": validation_message(errors), "errors": errors}, status_code=422)


def _document_validation_errors(app: FastAPI) -> None:
    """The OpenAPI schema states the 422 body the handler above sends: a `detail` string, plus the
    per-field `errors` list (so schema-driven clients and fuzzers see what they get)."""
    default_openapi = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = default_openapi()
            schemas = schema.get("components", {}).get("schemas", {})
            if "HTTPValidationError" in schemas:
                schemas["HTTPValidationError"] = {
                    "title": "HTTPValidationError", "type": "object", "required": ["detail"],
                    "properties": {"detail": {"type": "string", "title": "Detail"},
                                   "errors": {"type": "array", "items": {"$ref": "#/components/schemas/ValidationError"}}}}
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi


def _start_viewer(settings: Settings, sessions: sessionmaker[Session]) -> PracticeViewer | None:
    """The viser 3D view of live runs and of the episodes stored in `sessions`' database, in this
    process, unless --no-viser (viser and MuJoCo's scene are imported only then)."""
    if not settings.viser:
        return None
    from app.viz import PracticeViewer
    from app.viz.trusted import guard_viser

    guard_viser(settings.viser_hosts, settings.viser_origins)  # the API's hosts, for viser's port too
    viewer = PracticeViewer(port=settings.viser_port, host=settings.host, replays=StoredReplays(sessions))
    viewer.start()
    log.info("viser 3D view at %s", viewer.url)
    return viewer


class WebMount(Mount):
    """The browser UI at /, for every path but the API's: an API path with the wrong method is then
    answered 405 by its route (GET on a POST-only route), not 404 by the static files."""

    def matches(self, scope: Scope) -> tuple[Match, Scope]:
        if scope["type"] == "http" and scope["path"].startswith("/api/"):
            return Match.NONE, {}
        return super().matches(scope)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        engine = make_engine(settings.db_url, settings.db_busy_timeout_s)
        upgrade(engine)
        sessions = make_session_factory(engine)
        sessions.configure(info={DATASETS_FOLDER: settings.datasets_folder.resolve()})  # app/api/public.py
        bus = EventBus()
        notifier = notifier_from(settings)  # DBAP_NOTIFY and DBAP_NOTIFY_URL; None: neither set
        if notifier is not None:
            bus.listen(notifier.offer)
            notifier.start()
        viewer = _start_viewer(settings, sessions)
        recorder = Recorder(sessions, bus, settings.storage_retry_s)
        runner = JobRunner(settings, sessions, recorder, make_executor(settings), observers=[viewer] if viewer else [])
        queries = LongHorizonQueries(settings, sessions, bus, runner)
        app.state.settings, app.state.sessions, app.state.bus, app.state.runner = settings, sessions, bus, runner
        app.state.viewer, app.state.queries, app.state.notifier = viewer, queries, notifier
        interrupted = runner.start()
        if interrupted:
            log.warning("runs %s were active when the server last stopped; they are now interrupted", interrupted)
        yield
        bus.close()
        queries.shutdown()
        await run_in_threadpool(runner.shutdown)
        if viewer is not None:
            viewer.stop()
        if notifier is not None:
            notifier.stop()
        engine.dispose()

    # /docs and /redoc from the assets fastapi-offline ships, not a CDN: they work on a machine offline.
    app = FastAPIOffline(title="dbap supervisor", version="0.1.0", lifespan=lifespan,
                         description="Practice runs (DBAP), their history, and the operator's resets.")
    app.state.export_slots = Slots("exports", settings.max_exports_per_client, settings.max_exports, EXPORT_RETRY_S)
    app.state.stream_slots = Slots("event streams", settings.max_streams_per_client, settings.max_streams,
                                   STREAM_RETRY_S)
    app.state.replay_rate = Rate("replays asked for", settings.replays_per_minute, settings.replays_per_minute_in_all)
    # Reads need the token only with auth_reads; the schema then says so (state changes always do).
    guard = [Depends(require_reader)] if settings.auth_reads else []
    for module in (runs, episodes, export, datasets, resets, planning, robots, events, info, notifications):
        app.include_router(module.router, prefix="/api", dependencies=guard, responses=ERROR_RESPONSES)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes,
                       larger={"/api/datasets": settings.max_dataset_bytes})
    # Added late, so it runs early: a request naming another host (DNS rebinding) gets 400 before anything.
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=settings.trusted_hosts)
    app.add_middleware(NoFraming)  # outermost: every answer, a 400 included, refuses to be framed
    _install_error_handlers(app)
    _document_validation_errors(app)
    if settings.web_dir.is_dir():
        app.router.routes.append(WebMount("/", StaticFiles(directory=settings.web_dir, html=True), name="web"))
    else:
        log.warning("no web UI at %s: serving the API only", settings.web_dir)
    return app
