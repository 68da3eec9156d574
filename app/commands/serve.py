"""`dbap serve`: the supervisor (REST API, live events, browser UI) on uvicorn.

The app (FastAPI, and through it what the server needs) is imported when the command runs, not when
it is registered, so the other commands do not pay for it."""
from __future__ import annotations

from typing import Annotated

import typer
from pydantic import ValidationError

from app.api import server
from app.config import Settings

SHUTDOWN_GRACE_S = 5  # open event streams get this long to close before the server stops anyway


def serve(
    host: Annotated[str | None, typer.Option(help="bind address (default: 127.0.0.1, env DBAP_HOST)")] = None,
    port: Annotated[int | None, typer.Option(help="HTTP port (default: 8000, env DBAP_PORT)")] = None,
    db: Annotated[str | None, typer.Option(help="database URL (default: sqlite:///var/dbap.sqlite, env DBAP_DB_URL)")] = None,
    viser_port: Annotated[int | None, typer.Option(help="viser 3D view port (default: 8080, env DBAP_VISER_PORT)")] = None,
    viser: Annotated[bool | None, typer.Option("--viser/--no-viser", help="start the viser 3D view (default: on)")] = None,
) -> None:
    """Start the supervisor; open the printed URL in a browser."""
    import uvicorn

    from app.api.application import create_app, validation_message

    flags = {"host": host, "port": port, "db_url": db, "viser_port": viser_port, "viser": viser}
    try:
        settings = Settings(**{k: v for k, v in flags.items() if v is not None})
    except ValidationError as e:
        raise typer.BadParameter(validation_message(e.errors())) from None
    address = settings.dashboard_url
    typer.echo(f"dbap supervisor: {address}  (API docs: /docs, database: {settings.db_url})")
    first = _first_operator(settings.db_url)
    if first is not None:
        name, token = first
        typer.echo(f"No operator had a token: one was created for {name}. Sign in by opening\n"
                   f"    {address}#token={token}\n"
                   f"(shown once; more with `dbap token create NAME`)")
    server.run(create_app(settings), host=settings.host, port=settings.port,
               timeout_graceful_shutdown=SHUTDOWN_GRACE_S, log_level="info")


def _first_operator(db_url: str) -> tuple[str, str] | None:
    """As Jupyter does: a database without any operator token gets one for the local operator (the
    login name), so the first sign-in needs no second terminal. (name, token), or None if one existed."""
    import getpass

    from storage.db import make_engine, make_session_factory, upgrade
    from storage.tokens import create_token, list_tokens, local_operator_name

    engine = make_engine(db_url)
    try:
        upgrade(engine)
        with make_session_factory(engine).begin() as session:
            if list_tokens(session):
                return None
            try:
                user = getpass.getuser()
            except OSError:  # no login name (a container's arbitrary uid)
                user = ""
            name = local_operator_name(user)
            return name, create_token(session, name)
    finally:
        engine.dispose()


def register(app: typer.Typer) -> None:
    app.command()(serve)
