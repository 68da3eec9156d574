"""No page of another origin may frame the dashboard: every answer says so to the browser.

A page on another site (or on another port of this host) could otherwise load a signed-in run page
in an invisible iframe and have the operator's click land on Pause or Stop (clickjacking; the
browser sends the stored token from the framed page's own script). `frame-ancestors 'none'` is the
Content-Security-Policy way to refuse every framing, `X-Frame-Options: DENY` the older browsers'.
The 3D view's port sends the same pair (app/viz/trusted.py)."""
from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

NO_FRAMING = [(b"x-frame-options", b"DENY"), (b"content-security-policy", b"frame-ancestors 'none'")]


class NoFraming:
    """Pure ASGI middleware (streamed responses pass untouched) adding NO_FRAMING to every answer."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_unframable(message: Message) -> None:
            if message["type"] == "http.response.start":
                message = {**message, "headers": [*message.get("headers", ()), *NO_FRAMING]}
            await send(message)

        await self.app(scope, receive, send_unframable)
