"""Operator tokens: created once, shown once, stored as their SHA-256 only.

A token is `secrets.token_urlsafe(32)` (256 random bits), so a plain hash is enough: there is
nothing to brute-force that a salt would protect. Checking compares the presented token's hash with
every stored one in constant time (`hmac.compare_digest`, no early exit), so response times say
nothing about how close a guess was."""
from __future__ import annotations

import hashlib
import hmac
import re
import secrets

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from storage.models import OperatorToken

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.@-]{0,63}$"  # shown in reset records and logs: keep it plain


class TokenExists(ValueError):
    """An operator of that name already has a token (revoke it first)."""


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_token(session: Session, name: str) -> str:
    """A new token for `name`; the plain token is returned once and never stored."""
    if session.scalar(select(OperatorToken.id).where(OperatorToken.name == name)) is not None:
        raise TokenExists(f"operator {name!r} already has a token; revoke it first")
    token = secrets.token_urlsafe(32)
    session.add(OperatorToken(name=name, token_sha256=token_hash(token)))
    return token


def operator_for(session: Session, token: str) -> str | None:
    """The name of the operator whose token this is, or None."""
    presented = token_hash(token)
    found = None
    for name, stored in session.execute(select(OperatorToken.name, OperatorToken.token_sha256)):
        if hmac.compare_digest(presented, stored):
            found = name
    return found


def local_operator_name(user: str) -> str:
    """A token name for the login `user` (the local operator): its characters that NAME_PATTERN
    allows, or "operator"."""
    name = re.sub(r"[^A-Za-z0-9_.@-]", "", user).lstrip("_.@-")[:64]
    return name or "operator"


def list_tokens(session: Session) -> list[OperatorToken]:
    return list(session.scalars(select(OperatorToken).order_by(OperatorToken.name)))


def revoke_token(session: Session, name: str) -> bool:
    """Delete `name`'s token; False if there was none."""
    return session.execute(delete(OperatorToken).where(OperatorToken.name == name)).rowcount == 1
