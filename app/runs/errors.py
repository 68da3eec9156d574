"""What the run's life refuses, raised wherever a request meets it and answered by the API as 404
(`RunNotFound`) or 409 (`RunConflict`, with its message) — a module of its own, so every part of
app/runs can raise them without importing the scheduler."""
from __future__ import annotations


class RunNotFound(LookupError):
    """No run with that id (the API answers 404)."""


class RunConflict(RuntimeError):
    """The run's state does not allow the request (the API answers 409 with this message)."""
