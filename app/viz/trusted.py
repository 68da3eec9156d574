"""The 3D view answers only the hosts and origins the API answers (DBAP_ALLOWED_HOSTS, with
127.0.0.1, localhost and the bind address: `Settings.trusted_hosts`), and no page may frame it.

viser serves its page and its websocket on one port, through `websockets.asyncio.server.serve`,
and checks neither header: a page on another site could open a websocket to it (browsers do not
stop cross-origin websockets) and read the scene or move its GUI (an "Update rate" of 0 stopped
the view for every tab), and a DNS-rebinding page could load it under its own name. `guard_viser`
makes every such server started in this process afterwards check each request before viser's own
handler sees it: a `Host` that is not trusted gets 400 (as the API's TrustedHostMiddleware
answers), an `Origin` that is not this port's own page gets 403. An origin is its scheme, host and
port: `http://` + a trusted host + the port the request came in on (viser serves plain HTTP), or
exactly one of the origins given (DBAP_VISER_URL's, for a proxy in front); a page on another port
of the same host is another origin. A request with no `Origin` (not a browser's websocket: curl,
the tests' clients) is checked on its `Host` alone. Every answer of the port carries
`X-Frame-Options: DENY` and `Content-Security-Policy: frame-ancestors 'none'` (websockets'
`process_response` hook, which sees each response viser's page handler makes), so no page of
another origin can frame the view under a decoy. In the server process viser is the only user of
that function; a host pattern may be "*" or "*.example.org", as for the API."""
from __future__ import annotations

import http
from collections.abc import Callable, Iterable
from typing import Any
from urllib.parse import urlsplit

import websockets.asyncio.server as ws_server

_unguarded_serve = ws_server.serve
_trusted: tuple[str, ...] = ()
_origins: tuple[str, ...] = ()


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


Origin = tuple[str, str, int]  # scheme, host, port
DEFAULT_PORTS = {"http": 80, "https": 443}
NO_FRAMING = (("X-Frame-Options", "DENY"), ("Content-Security-Policy", "frame-ancestors 'none'"))


def origin_of(url: str) -> Origin | None:
    """An origin's (scheme, host, port), the port filled in from the scheme; None for an opaque one
    ("null", a file: page) or one that does not parse."""
    parts = urlsplit(url.strip().lower())
    try:
        port = parts.port or DEFAULT_PORTS.get(parts.scheme)
    except ValueError:  # a port that is not a number, or out of range
        return None
    return (parts.scheme, parts.hostname, port) if parts.hostname and port else None


def own_origin(origin: str, patterns: Iterable[str], port: int, origins: Iterable[str] = ()) -> bool:
    """Whether `origin` is this server's own page: plain http on a trusted host and on `port`, or
    exactly one of `origins`."""
    seen = origin_of(origin)
    if seen is None:
        return False
    scheme, host, seen_port = seen
    return (scheme == "http" and seen_port == port and trusted(host, patterns)) or \
        seen in {origin_of(o) for o in origins}


def refusal(headers: Any, patterns: Iterable[str], port: int,
            origins: Iterable[str] = ()) -> tuple[http.HTTPStatus, str] | None:
    """Why a request with these headers, come in on `port`, is refused (status, text), or None if
    it may pass; two `Host` or two `Origin` headers are refused too."""
    patterns = tuple(patterns)
    hosts, seen = _values(headers, "Host"), _values(headers, "Origin")
    if len(hosts) != 1 or not trusted(host_name(hosts[0]), patterns):
        return http.HTTPStatus.BAD_REQUEST, "Invalid host header\n"
    if len(seen) > 1 or (seen and not own_origin(seen[0], patterns, port, origins)):
        return http.HTTPStatus.FORBIDDEN, "this 3D view does not answer pages of other origins\n"
    return None


def guard_viser(trusted_hosts: Iterable[str], origins: Iterable[str] = ()) -> None:
    """Check Host and Origin (against `trusted_hosts`, and `origins` besides the port's own) in
    every viser server started from now on, and refuse framing in its answers."""
    global _trusted, _origins
    _trusted, _origins = tuple(trusted_hosts), tuple(origins)
    ws_server.serve = _guarded_serve


def _guarded_serve(*args: Any, process_request: Callable[..., Any] | None = None, **kwargs: Any) -> Any:
    def check(connection: ws_server.ServerConnection, request: Any) -> Any:
        refused = refusal(request.headers, _trusted, connection.local_address[1], _origins)
        if refused is not None:
            return connection.respond(*refused)
        return process_request(connection, request) if process_request is not None else None

    def unframable(_connection: ws_server.ServerConnection, _request: Any, response: Any) -> None:
        for name, value in NO_FRAMING:
            response.headers[name] = value

    return _unguarded_serve(*args, process_request=check, process_response=unframable, **kwargs)
