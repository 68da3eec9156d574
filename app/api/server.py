"""uvicorn for the supervisor: on shutdown the open event streams end first, cleanly.

uvicorn waits for open responses before it runs the app's shutdown, then cancels what is left, so
an SSE response would be cut mid-stream (the client sees a broken chunked body, not an end). Here
the event bus is closed as shutdown begins: every stream finishes its response, and EventSource
reconnects to the next server as after any ended stream."""
from __future__ import annotations

import socket

import uvicorn
from fastapi import FastAPI


class Server(uvicorn.Server):
    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        app = self.config.app
        bus = getattr(app.state, "bus", None) if isinstance(app, FastAPI) else None
        if bus is not None:
            bus.close()
        await super().shutdown(sockets)


def run(app: FastAPI, **config: object) -> None:
    """`uvicorn.run(app, **config)` with the server above."""
    Server(uvicorn.Config(app, **config)).run()
