"""The 3D view answers only the hosts and origins the API answers (DBAP_ALLOWED_HOSTS, with
127.0.0.1, localhost and the bind address: `Settings.trusted_hosts`).

viser serves its page and its websocket on one port, through `websockets.asyncio.server.serve`,
and checks neither header: a page on another site could open a websocket to it (browsers do not
stop cross-origin websockets) and read the scene, and a DNS-rebinding page could load it under
its own name. `guard_viser` makes every such server started in this process afterwards check each
request before viser's own handler sees it: a `Host` that is not trusted gets 400 (as the API's
TrustedHostMiddleware answers), an `Origin` whose host is not trusted gets 403. A request with no
`Origin` (not a browser's websocket: curl, the tests' clients) is checked on its `Host` alone.
In the server process viser is the only user of that function; a host pattern may be "*" or
"*.example.org", as for the API."""
from __future__ import annotations

import http
from collections.abc import Callable, Iterable
from typing import Any
from urllib.parse import urlsplit

import websockets.asyncio.server as ws_server

_unguarded_serve = ws_server.serve
_trusted: tuple[str, ...] = ()


def host_name(host_header: str) -> str:
    """The host of a `Host` header, without its port ("[::1]:8080" -> "::1")."""
    host = host_header.strip().lower()
    if host.startswith("["):
        return host[1:].partition("]")[0]
    return host.rpartition(":")[0] if host.count(":") == 1 else host


def trusted(host: str, patterns: Iterable[str]) -> bool:
    host = host.lower()
    for pattern in patterns:
        pattern = pattern.lower()
        if pattern == "*" or host == pattern or (pattern.startswith("*.") and host.endswith(pattern[1:])):
            return True
    return False


def _values(headers: Any, name: str) -> list[str]:
    return headers.get_all(name) if hasattr(headers, "get_all") else [v for v in [headers.get(name)] if v is not None]


def refusal(headers: Any, patterns: Iterable[str]) -> tuple[http.HTTPStatus, str] | None:
    """Why a request with these headers is refused (status, text), or None if it may pass; two
    `Host` or two `Origin` headers are refused too."""
    patterns = tuple(patterns)
    hosts, origins = _values(headers, "Host"), _values(headers, "Origin")
    if len(hosts) != 1 or not trusted(host_name(hosts[0]), patterns):
        return http.HTTPStatus.BAD_REQUEST, "Invalid host header\n"
    if len(origins) > 1 or (origins and not trusted(urlsplit(origins[0]).hostname or "", patterns)):
        return http.HTTPStatus.FORBIDDEN, "this 3D view does not answer pages of other origins\n"
    return None


def guard_viser(trusted_hosts: Iterable[str]) -> None:
    """Check Host and Origin (against `trusted_hosts`) in every viser server started from now on."""
    global _trusted
    _trusted = tuple(trusted_hosts)
    ws_server.serve = _guarded_serve


def _guarded_serve(*args: Any, process_request: Callable[..., Any] | None = None, **kwargs: Any) -> Any:
    def check(connection: ws_server.ServerConnection, request: Any) -> Any:
        refused = refusal(request.headers, _trusted)
        if refused is not None:
            return connection.respond(*refused)
        return process_request(connection, request) if process_request is not None else None

    return _unguarded_serve(*args, process_request=check, **kwargs)
