"""What watches live runs beside the database, e.g. the viser 3D view (app/viz): told when a run's
kitchen can be drawn, each of its events, its name, a long-horizon path to show, a robot run's link and
the setup it waits for, when its worker has ended (and how), and when it is gone."""
from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any, Protocol

from core.events import Event, SetupDue

log = logging.getLogger(__name__)


class RunObserver(Protocol):
    """One watcher. Its methods are called from the runner's threads and must return quickly."""

    rate_hz: float  # how often it wants the kitchen's pose

    def watch(self, run_id: str, loop: Any) -> None: ...

    def on_event(self, run_id: str, event: Event) -> None: ...

    def forget(self, run_id: str) -> None: ...

    def show_path(self, run_id: str, path: Sequence[int]) -> None: ...

    def rename(self, run_id: str, name: str | None) -> None: ...

    def robot_link(self, run_id: str, report: dict[str, Any]) -> None: ...

    def setup(self, run_id: str, request: SetupDue | None) -> None: ...

    def ended(self, run_id: str, outcome: str) -> None: ...


class Observers:
    """The server's watchers, told together: a failing one is logged and never stops a run."""

    def __init__(self, observers: Sequence[RunObserver] = ()) -> None:
        self._observers = tuple(observers)

    def __bool__(self) -> bool:
        return bool(self._observers)

    @property
    def rate_hz(self) -> float | None:
        """How often a worker sends its kitchen's pose: the fastest watcher's rate (None: nobody watches)."""
        return max((o.rate_hz for o in self._observers), default=None)

    def notify(self, method: str, run_id: int, *args: Any) -> None:
        """Call `method` of every watcher with the run's id and `args`."""
        for observer in self._observers:
            try:
                getattr(observer, method)(str(run_id), *args)
            except Exception:
                log.exception("run observer %r failed in %s", observer, method)
