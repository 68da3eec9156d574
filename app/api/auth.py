"""Who may change state: operators with a bearer token made by `dbap token create NAME`.

Every state-changing route depends on `require_operator`; its answer (the token's name) is what a
reset record shows as acknowledged by. Reads are open by default, since the supervisor binds to
loopback; `DBAP_AUTH_READS=true` closes them too (then `require_reader` guards every /api route). A browser's
EventSource cannot send headers, so the token may also come as `?access_token=` (RFC 6750 §2.3) —
only for reads, so a state change never carries its credential in a URL."""
from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Query, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from storage.tokens import operator_for

CREATE_HINT = "create one with `dbap token create NAME` and send it as `Authorization: Bearer <token>`"

bearer = HTTPBearer(auto_error=False, description="an operator token from `dbap token create NAME`")
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]


def _unauthorized(message: str) -> HTTPException:
    return HTTPException(status.HTTP_401_UNAUTHORIZED, message, headers={"WWW-Authenticate": "Bearer"})


def _name(request: Request, token: str) -> str | None:
    with request.app.state.sessions() as session:
        return operator_for(session, token)


def _operator(request: Request, token: str | None, what: str) -> str:
    if not token:
        raise _unauthorized(f"{what} needs an operator token: {CREATE_HINT}")
    name = _name(request, token)
    if name is None:
        raise _unauthorized(f"the operator token is not valid (mistyped or revoked): {CREATE_HINT}")
    return name


def require_operator(request: Request, credentials: Credentials) -> str:
    """The name of the operator asking for a change of state, or 401."""
    return _operator(request, credentials.credentials if credentials else None, "this request changes state: it")


def require_reader(request: Request, credentials: Credentials,
                   access_token: Annotated[str | None, Query(max_length=256, include_in_schema=False)] = None) -> None:
    """With `auth_reads` on, the app puts this on every /api route: each request needs a valid token."""
    _operator(request, credentials.credentials if credentials else access_token,
              "this server requires a token for reads too (DBAP_AUTH_READS): the request")


def signed_in_as(request: Request) -> str | None:
    """The operator a read's token (header, or `?access_token=` as a read may carry it) signs in, or
    None: what the per-client caps count a request by (app/api/limits.py), never a permission."""
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    token = token.strip() if scheme.lower() == "bearer" else request.query_params.get("access_token", "")
    return _name(request, token) if token and len(token) <= 256 else None
