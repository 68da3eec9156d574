"""The robot side's safety: action clipping, the control lease and its watchdog.

It lives on the robot's computer and trusts nothing the client says: every action is made finite and
clipped to the robot's own bounds, one client at a time holds the lease that lets it move the arm, and
when actions stop coming (a client that hangs, a network that drops) the watchdog holds the arm still
and, once no call renews the lease, lets it go so the next client can take the robot.
"""
from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np

from app.robot.interface import RobotSpec

log = logging.getLogger(__name__)


class LeaseError(Exception):
    """A call that needs the lease came without the current one."""


class LeaseHeld(LeaseError):
    """Another client holds the robot."""

    def __init__(self, holder: str, since: datetime) -> None:
        self.holder = holder
        super().__init__(f"robot held by {holder} since {since.isoformat(timespec='seconds')}")


class LeaseLost(LeaseError):
    """The caller's lease is not the current one any more (it expired, or the robot restarted)."""


class ActionClipper:
    """Makes an action safe for `spec`: non-finite entries become 0, then every entry is clipped to the
    robot's bounds; counts the actions that needed either."""

    def __init__(self, spec: RobotSpec) -> None:
        self.low = np.array(spec.action_low, dtype=np.float64)
        self.high = np.array(spec.action_high, dtype=np.float64)
        self.clipped = 0

    def __call__(self, action: np.ndarray) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.low.shape:
            raise ValueError(f"action has {action.size} entries, the robot takes {self.low.size}")
        safe = np.clip(np.where(np.isfinite(action), action, 0.0), self.low, self.high)
        if not np.array_equal(safe, action):  # NaN never equals itself, so a non-finite entry counts too
            self.clipped += 1
        return safe


@dataclass
class Lease:
    lease_id: str
    holder: str
    since: datetime  # when it was taken, UTC
    taken: float  # time.monotonic() when it was taken
    seen: float  # time.monotonic() of the last call carrying it


@dataclass
class Watchdog:
    """The lease and the arm's idle watch. `hold` is called (from the watchdog's thread) once per gap
    in which no motion came for more than 2 control periods while a client held the lease; a lease no
    call carried for `lease_timeout_s` expires. `robot_lock` serialises `hold` with the robot's
    other calls, `touch_motion` marks the end of each motion."""

    period_s: float
    lease_timeout_s: float
    hold: Callable[[], None]
    robot_lock: threading.Lock
    holds: int = 0
    expiries: int = 0
    _lease: Lease | None = None
    _last_motion: float = field(default_factory=time.monotonic)
    _held: bool = True  # nothing to hold until the first motion
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._watch, name="robot-watchdog", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    # --- the lease -------------------------------------------------------------------------------
    def acquire(self, holder: str, lease_id: str | None) -> Lease:
        """A new lease for `holder`; the caller's own current lease (`lease_id`) is renewed instead.
        LeaseHeld while another client's lease is alive."""
        with self._lock:
            now = time.monotonic()
            lease = self._lease
            if lease is not None and lease.lease_id == lease_id:
                lease.seen = now
                return lease
            if lease is not None:
                raise LeaseHeld(lease.holder, lease.since)
            self._lease = Lease(uuid.uuid4().hex, holder, datetime.now(UTC), now, now)
            log.info("robot taken by %s", holder)
            return self._lease

    def check(self, lease_id: str | None) -> None:
        """The caller holds the current lease (renewed by this call); LeaseError otherwise."""
        with self._lock:
            lease = self._lease
            if lease is not None and lease_id == lease.lease_id:
                lease.seen = time.monotonic()
                return
            if lease_id:
                if lease is not None:
                    raise LeaseLost(f"your lease is not the robot's any more: robot held by {lease.holder} "
                                    f"since {lease.since.isoformat(timespec='seconds')}")
                raise LeaseLost("your lease expired (or the robot restarted): acquire the robot again")
            if lease is not None:
                raise LeaseHeld(lease.holder, lease.since)
            raise LeaseError("acquire the robot first")

    def renew(self, lease_id: str | None) -> None:
        """Renew the caller's lease if it is the current one (a read-only call carrying it)."""
        with self._lock:
            if self._lease is not None and lease_id == self._lease.lease_id:
                self._lease.seen = time.monotonic()

    def release(self, lease_id: str | None) -> None:
        self.check(lease_id)
        with self._lock:
            lease, self._lease = self._lease, None
        if lease is not None:
            log.info("robot released by %s", lease.holder)
        self._hold_once(idle_only=False)

    def holder(self) -> tuple[str, float]:
        """(who holds the lease, for how many seconds); ("", 0.0) when nobody does."""
        with self._lock:
            lease = self._lease
            return ("", 0.0) if lease is None else (lease.holder, time.monotonic() - lease.taken)

    # --- the arm ---------------------------------------------------------------------------------
    def touch_motion(self) -> None:
        """The robot just finished a motion (act, home, arrange): the gap starts again."""
        with self._lock:
            self._last_motion = time.monotonic()
            self._held = False

    def _hold_once(self, idle_only: bool) -> None:
        """Hold the arm unless it was held since its last motion; with `idle_only`, only if that motion
        is still more than 2 periods old once the robot is free (an action may have come meanwhile)."""
        with self.robot_lock:
            with self._lock:
                if self._held or (idle_only and time.monotonic() - self._last_motion <= 2 * self.period_s):
                    return
                self._held = True
            self.hold()
            self.holds += 1

    def _watch(self) -> None:
        tick = min(self.period_s / 2, 0.05)
        while not self._stop.wait(tick):
            with self._lock:
                now, lease = time.monotonic(), self._lease
                expired = lease is not None and now - lease.seen > self.lease_timeout_s
                if expired:
                    self._lease = None
                    self.expiries += 1
                idle = lease is not None and not self._held and now - self._last_motion > 2 * self.period_s
            if expired:
                log.warning("lease of %s expired: no call for %.1f s", lease.holder, self.lease_timeout_s)
            if idle or expired:
                self._hold_once(idle_only=not expired)
