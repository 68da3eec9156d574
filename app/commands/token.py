"""`dbap token create|list|revoke`: the operator tokens that let a person change state.

The token is printed once, alone on the last line (scripts take `| tail -n1`), and stored only as its
hash; the name is what reset records show as acknowledged by."""
from __future__ import annotations

import re
from typing import Annotated

import typer
from sqlalchemy.exc import ArgumentError, OperationalError

from app.config import Settings
from storage.db import make_engine, make_session_factory, upgrade
from storage.tokens import NAME_PATTERN, TokenExists, create_token, list_tokens, revoke_token

token_app = typer.Typer(no_args_is_help=True, help="Operator tokens: who may start, stop, ack and delete.")

DbOpt = Annotated[str | None, typer.Option("--db", help="database URL (default: the server's, env DBAP_DB_URL)")]
NameArg = Annotated[str, typer.Argument(help="operator name, shown as 'acknowledged by' (letters, digits, _.@-)")]


def _sessions(db: str | None):
    """The server's database, brought to the latest schema (a token may be made before the first serve)."""
    url = db or Settings().db_url
    try:
        engine = make_engine(url)
        upgrade(engine)
    except (ArgumentError, OperationalError) as e:
        raise typer.BadParameter(f"cannot open database {url!r}: {e.__class__.__name__}: {e.args[0]}",
                                 param_hint="--db") from None
    return make_session_factory(engine)


@token_app.command("create")
def create(name: NameArg, db: DbOpt = None) -> None:
    """Make a token for NAME and print it (once: only its hash is kept)."""
    if not re.fullmatch(NAME_PATTERN, name):
        raise typer.BadParameter(f"{name!r}: use 1-64 letters, digits or _.@- (starting with a letter or digit)",
                                 param_hint="NAME")
    try:
        with _sessions(db).begin() as session:
            token = create_token(session, name)
    except TokenExists as e:
        raise typer.BadParameter(str(e), param_hint="NAME") from None
    typer.echo(f"operator token for {name!r} (shown once; send it as 'Authorization: Bearer <token>'):", err=True)
    typer.echo(token)


@token_app.command("list")
def list_(db: DbOpt = None) -> None:
    """The operators that have a token, with when it was made (tokens themselves are not kept)."""
    with _sessions(db)() as session:
        for row in list_tokens(session):
            typer.echo(f"{row.name}\t{row.created_at.isoformat(timespec='seconds')}")


@token_app.command("revoke")
def revoke(name: NameArg, db: DbOpt = None) -> None:
    """Delete NAME's token: requests carrying it are refused from now on."""
    with _sessions(db).begin() as session:
        if not revoke_token(session, name):
            raise typer.BadParameter(f"operator {name!r} has no token", param_hint="NAME")
    typer.echo(f"revoked the token of {name!r}")


def register(app: typer.Typer) -> None:
    app.add_typer(token_app, name="token")
