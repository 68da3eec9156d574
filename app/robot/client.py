"""The supervisor's side of the robot link: `RobotClient` talks to a robot's server (app/robot/server.py).

It turns the link's failures into three kinds of error a practice loop can act on:
`RobotRefused` (not transient: a wrong token, another protocol version, the robot held by another
client, a bad argument), `RobotUnavailable` (transient: unreachable, no answer in time, the link
dropped, the lease lost with it: `reconnect` and go on) and `RobotRestarted` (the robot's server
restarted, so the scene is unknown: a `RobotUnavailable` the loop must not just retry past).

Each restart is reported once: by the call whose answer first carries the new session id, or else by
the `connect` (or `reconnect`) that finds it, which raises `RobotRestarted` only once it has
connected, so the client is usable again and `info` describes the new session.

Thread safety: one thread drives the robot: the one that last called `connect` (or `reconnect`),
and act, home, arrange, stop and close belong to it. Any other thread may call `observe`, `status`
and `link` meanwhile (a console); a restart they meet raises RobotRestarted there too (status
excepted: it answers from the new session) but stays unreported to the driving thread, which hears
of it on its own next call. The client's heartbeat thread renews the lease every lease_timeout/3.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import grpc
import numpy as np

from app.robot import robot_pb2 as pb
from app.robot import robot_pb2_grpc
from app.robot.interface import ElementSpec, RobotSpec
from app.robot.server import HOLDER_KEY, LEASE_KEY, PROTOCOL_VERSION, SESSION_KEY

RTT_WINDOW = 1000  # the last round trips of Act that `link` summarises
HEARTBEATS_PER_LEASE = 3  # renewals per lease timeout: two may be lost before the lease expires
FIRST_BACKOFF_S = 0.2
# The channel's own reconnection: quick, so a robot back after a drop answers the next try.
CHANNEL_OPTIONS = [("grpc.initial_reconnect_backoff_ms", 200), ("grpc.min_reconnect_backoff_ms", 200),
                   ("grpc.max_reconnect_backoff_ms", 1000), ("grpc.enable_retries", 0)]
_TRANSIENT = (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED, grpc.StatusCode.CANCELLED)


class RobotError(Exception):
    """Anything the robot link raises; this class alone: the robot itself failed in a call."""


class RobotRefused(RobotError):
    """Not transient: retrying the same call will not help."""


class RobotHeld(RobotRefused):
    """Another client holds the robot (`holder`); its lease expires if that client is dead."""

    def __init__(self, message: str, holder: str) -> None:
        super().__init__(message)
        self.holder = holder


class RobotUnavailable(RobotError):
    """Transient: the robot is unreachable, did not answer in time, or the link dropped."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class RobotRestarted(RobotUnavailable):
    """The robot's session changed: its server restarted, and the scene is unknown."""

    def __init__(self, old_session: str, new_session: str) -> None:
        super().__init__(f"the robot restarted: session {old_session} is now {new_session}; the scene is unknown")
        self.old_session, self.new_session = old_session, new_session


@dataclass(frozen=True)
class RobotInfo:
    """What the handshake said."""

    protocol_version: int
    robot_id: str
    session_id: str
    spec: RobotSpec
    lease_timeout_s: float


@dataclass(frozen=True)
class RobotStatus:
    """The robot side's counters for this session."""

    robot_id: str
    session_id: str
    steps: int  # actions taken
    clipped: int  # actions the robot had to clip
    holds: int  # watchdog holds for want of an action
    lease_expiries: int
    holder: str | None  # the client holding the robot
    lease_age_s: float | None
    uptime_s: float


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


class RobotClient:
    """A connection to one robot's server at `address` (HOST:PORT), as `client_name`. Every call has a
    deadline of `timeout_s`, except `home`'s (`home_timeout_s`: a real arm's way home takes seconds)."""

    def __init__(self, address: str, token: str, client_name: str = "dbap", timeout_s: float = 2.0, *,
                 home_timeout_s: float = 120.0) -> None:
        self.address, self.client_name = address, client_name
        self.timeout_s, self.home_timeout_s = timeout_s, home_timeout_s
        self.info: RobotInfo | None = None
        self._auth = ("authorization", f"Bearer {token}")
        self._lock = threading.Lock()  # the link's record, shared with the heartbeat and status readers
        self._lease: str | None = None
        self._known_session: str | None = None  # the session whose restart was last reported
        self._driver: int | None = None  # the thread that drives the robot (called connect last)
        self._channel: grpc.Channel | None = None
        self._stub: robot_pb2_grpc.RobotStub | None = None
        self._heartbeat: threading.Thread | None = None
        self._closing = threading.Event()
        self._rtts: deque[float] = deque(maxlen=RTT_WINDOW)
        self._steps = self._late = 0
        self._last_act_start: float | None = None
        self._state, self._since = "closed", _now()

    # --- connecting ------------------------------------------------------------------------------
    def handshake(self) -> RobotInfo:
        """What the robot is, without taking control (read-only; `connect` does both)."""
        reply = self._call("Handshake", pb.HandshakeRequest(protocol_version=PROTOCOL_VERSION,
                                                            client_name=self.client_name), report=False)
        if reply.protocol_version != PROTOCOL_VERSION:
            raise RobotRefused(f"robot at {self.address} speaks dbap.robot v{reply.protocol_version}, "
                               f"this client v{PROTOCOL_VERSION}")
        try:
            spec = RobotSpec(
                robot_id=reply.robot_id, observation_dim=reply.observation_dim, action_low=tuple(reply.action_low),
                action_high=tuple(reply.action_high),
                elements=tuple(ElementSpec(e.name, e.index, e.closed, e.open) for e in reply.elements),
                control_rate_hz=reply.control_rate_hz, paced=reply.paced, simulated=reply.simulated,
                state_layout=reply.state_layout)
        except ValueError as e:
            raise RobotRefused(f"robot at {self.address} sent an invalid spec: {e}") from None
        self.info = RobotInfo(reply.protocol_version, reply.robot_id, reply.session_id, spec, reply.lease_timeout_s)
        return self.info

    def connect(self) -> RobotInfo:
        """Handshake and take control (the lease), then keep the lease alive from a heartbeat thread.
        RobotHeld while another client holds the robot (this does not wait: `reconnect` does);
        RobotRestarted, once connected, when the robot's session is not the one this client knew."""
        info = self.handshake()
        reply = self._call("Acquire", pb.AcquireRequest(client_name=self.client_name), report=False)
        with self._lock:
            self._lease, self._driver = reply.lease_id, threading.get_ident()
            old, self._known_session = self._known_session, info.session_id
        if self._heartbeat is None:
            self._closing.clear()
            self._heartbeat = threading.Thread(target=self._renew, name="robot-heartbeat", daemon=True)
            self._heartbeat.start()
        if old is not None and old != info.session_id:
            raise RobotRestarted(old, info.session_id)
        return info

    def reconnect(self, should_stop: Callable[[], bool], max_backoff_s: float = 5.0) -> bool:
        """`connect` again until it works (True) or `should_stop()` (False), waiting 0.2 s, doubling to
        `max_backoff_s`, between tries. A robot still held (our old lease, or a dead client's, not yet
        expired) is retried too; other refusals raise RobotRefused; a restart raises RobotRestarted
        once connected."""
        backoff = FIRST_BACKOFF_S
        while not should_stop():
            try:
                self.connect()
                return True
            except RobotRestarted:
                raise
            except (RobotHeld, RobotUnavailable):
                pass
            until = time.monotonic() + backoff
            while (left := until - time.monotonic()) > 0:
                if should_stop():
                    return False
                time.sleep(min(left, 0.05))
            backoff = min(2 * backoff, max_backoff_s)
        return False

    def close(self) -> None:
        """Release the lease, stop the heartbeat, close the channel. `connect` may open it again."""
        self._closing.set()
        if self._heartbeat is not None:
            self._heartbeat.join()
            self._heartbeat = None
        if self._lease is not None and self._channel is not None:
            try:
                self._call("Release", pb.Request(), report=False, timeout_s=min(self.timeout_s, 1.0))
            except RobotError:
                pass  # the robot is gone or the lease already lapsed: the watchdog lets it go
        with self._lock:
            self._lease = None
            self._set_state("closed")
        if self._channel is not None:
            self._channel.close()
            self._channel = self._stub = None

    # --- the robot -------------------------------------------------------------------------------
    def observe(self) -> np.ndarray:
        """The robot's current state vector (float64)."""
        return np.array(self._call("Observe", pb.Request()).state, dtype=np.float64)

    def act(self, action: np.ndarray) -> np.ndarray:
        """One action; the state after it. For a paced robot it is sent one control period after the
        previous one (SERL's env step keeps the rate the same way); `link` counts those sent late."""
        spec = self._connected().spec
        if spec.paced and self._last_act_start is not None:
            wait = self._last_act_start + spec.control_period_s - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            else:
                self._late += 1
        start = self._last_act_start = time.perf_counter()
        reply = self._call("Act", pb.ActRequest(action=np.asarray(action, dtype=np.float64).ravel().tolist()))
        with self._lock:
            self._rtts.append(time.perf_counter() - start)
            self._steps += 1
        return np.array(reply.state, dtype=np.float64)

    def home(self) -> tuple[np.ndarray, int]:
        """The robot drives its arm home by itself: (the last state, the control ticks it took)."""
        self._connected()
        reply = self._call("Home", pb.Request(), timeout_s=self.home_timeout_s)
        return np.array(reply.state, dtype=np.float64), int(reply.ticks)

    def arrange(self, goal_state: int, seed: int | None = None) -> np.ndarray:
        """A simulated robot puts its elements in `goal_state` (bit i = element i open), arm home;
        `seed` reseeds it first. RobotRefused for a real robot."""
        self._connected()
        request = pb.ArrangeRequest(goal_state=goal_state) if seed is None else pb.ArrangeRequest(
            goal_state=goal_state, seed=seed)
        return np.array(self._call("Arrange", request).state, dtype=np.float64)

    def stop(self) -> None:
        """Stop the robot moving now."""
        self._connected()
        self._call("Stop", pb.Request())

    def status(self) -> RobotStatus:
        """The robot side's counters (read-only; any thread: it leaves reporting a restart to the
        thread that drives the robot)."""
        r = self._call("Status", pb.Request(), report=False)
        return RobotStatus(r.robot_id, r.session_id, r.steps, r.clipped, r.holds, r.lease_expiries,
                           r.holder or None, r.lease_age_s if r.holder else None, r.uptime_s)

    @property
    def link(self) -> dict[str, Any]:
        """The link for the console: state ("connected" | "unreachable" | "closed") and since when,
        the round trips of the last RTT_WINDOW actions, the actions sent, those a paced robot got late."""
        with self._lock:
            rtts = np.array(self._rtts) * 1e3
            info = self.info
            return {"state": self._state, "since": self._since, "address": self.address,
                    "robot_id": info.robot_id if info else None, "session_id": info.session_id if info else None,
                    "steps": self._steps, "late_steps": self._late,
                    "rtt_p50_ms": round(float(np.percentile(rtts, 50)), 3) if rtts.size else None,
                    "rtt_p99_ms": round(float(np.percentile(rtts, 99)), 3) if rtts.size else None}

    # --- the calls -------------------------------------------------------------------------------
    def _connected(self) -> RobotInfo:
        if self._lease is None or self.info is None:
            raise RobotError(f"not connected to the robot at {self.address}: call connect() first")
        return self.info

    def _call(self, name: str, request: Any, *, report: bool = True, timeout_s: float | None = None) -> Any:
        """One call with the token, the lease and a deadline; errors turned into the link's errors.
        With `report`, an answer from another session raises RobotRestarted (once per restart)."""
        if self._stub is None:
            self._channel = grpc.insecure_channel(self.address, options=CHANNEL_OPTIONS)
            self._stub = robot_pb2_grpc.RobotStub(self._channel)
        lease = self._lease
        metadata = (self._auth, (LEASE_KEY, lease)) if lease else (self._auth,)
        try:
            reply = getattr(self._stub, name)(request, timeout=timeout_s or self.timeout_s, metadata=metadata)
        except grpc.RpcError as e:
            raise self._error(name, e, report) from None
        with self._lock:
            self._set_state("connected")
        if report:
            self._check_session(reply.session_id)
        return reply

    def _error(self, name: str, e: grpc.RpcError, report: bool) -> RobotError:
        code, details = e.code(), e.details() or ""
        trailing = dict(e.trailing_metadata() or ())
        if report and trailing.get(SESSION_KEY):
            try:
                self._check_session(trailing[SESSION_KEY])
            except RobotRestarted as restarted:
                return restarted
        if code in _TRANSIENT:
            with self._lock:
                self._set_state("unreachable")
            if code == grpc.StatusCode.DEADLINE_EXCEEDED:
                return RobotUnavailable(f"robot at {self.address} did not answer {name} in time")
            if "connection refused" in details.lower():
                return RobotUnavailable(f"robot unreachable at {self.address}: connection refused")
            return RobotUnavailable(f"robot unreachable at {self.address}: {details}")
        if code == grpc.StatusCode.ABORTED:  # the lease lapsed with the link: connect again
            return RobotUnavailable(f"robot at {self.address} lost our lease: {details}")
        if HOLDER_KEY in trailing:
            return RobotHeld(f"robot at {self.address} refused {name}: {details}", trailing[HOLDER_KEY])
        if code == grpc.StatusCode.INTERNAL:
            return RobotError(f"robot at {self.address} failed in {name}: {details}")
        return RobotRefused(f"robot at {self.address} refused {name} ({code.name}): {details}")

    def _check_session(self, session_id: str) -> None:
        """RobotRestarted if `session_id` is not the known session; in the driving thread the
        restart counts as reported from now on."""
        with self._lock:
            old = self._known_session
            if old is None or session_id == old:
                return
            if threading.get_ident() == self._driver:
                self._known_session = session_id
        raise RobotRestarted(old, session_id)

    def _set_state(self, state: str) -> None:  # under self._lock
        if state != self._state:
            self._state, self._since = state, _now()

    def _renew(self) -> None:
        """The heartbeat: renew the lease every lease_timeout / HEARTBEATS_PER_LEASE until close."""
        while not self._closing.wait(self.info.lease_timeout_s / HEARTBEATS_PER_LEASE):
            if self._lease is not None:
                try:
                    self._call("Renew", pb.Request(), report=False)
                except RobotError:
                    pass  # the driving thread hears of it on its next call
