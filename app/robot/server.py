"""The robot's server: runs on the robot's computer and serves one `Robot` over gRPC (app/robot/robot.proto).

Whatever the client is, the robot's limits are kept here: the token is checked on every call (an
interceptor, against the token's hash), every action is clipped to the robot's bounds, one client at
a time holds the lease that moves the arm, and the watchdog holds the arm when actions stop and lets a
dead client's lease expire (app/robot/safety.py). Robot calls are serialised by one lock, so a robot
object needs no locking of its own.

For tests and the timing table the server can also misbehave on purpose: `latency_ms` ± `jitter_ms`
delays every answer, and `drop_after=N` answers every call UNAVAILABLE for `drop_for_s` seconds after
the N-th action, as a network drop would (the same session goes on after it).
"""
from __future__ import annotations

import functools
import logging
import random
import re
import threading
import time
import uuid
from collections.abc import Callable
from concurrent import futures
from dataclasses import dataclass, field
from typing import Any, TypeVar

import grpc
import numpy as np

from app.robot import robot_pb2 as pb
from app.robot import robot_pb2_grpc
from app.robot.interface import ArrangeableRobot, Robot, RobotSpec
from app.robot.safety import ActionClipper, LeaseError, LeaseHeld, LeaseLost, Watchdog
from app.robot.tokens import token_matches

PROTOCOL_VERSION = 1
DEFAULT_ADDRESS = "127.0.0.1:50051"
# Metadata keys (robot.proto's header): the lease a call carries, the session every answer carries,
# and who holds the robot when an Acquire is refused.
LEASE_KEY = "x-dbap-lease"
SESSION_KEY = "x-dbap-session"
HOLDER_KEY = "x-dbap-holder"
WORKERS = 8  # concurrent calls: one client's actions and heartbeat, a status query, a refused second client

log = logging.getLogger(__name__)
Reply = TypeVar("Reply")


class RobotFailed(Exception):
    """The robot object itself raised: answered INTERNAL with its message, the server goes on."""


class _Refused(Exception):
    """A call the robot will not take as asked: answered with `code` and the message."""

    def __init__(self, code: grpc.StatusCode, message: str) -> None:
        self.code = code
        super().__init__(message)


@dataclass
class Faults:
    """Injected network faults: a delay of latency_ms ± jitter_ms (uniform, at least 0) before each
    answer; after the `drop_after`-th action every call is UNAVAILABLE for `drop_for_s` seconds, once."""

    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    drop_after: int | None = None
    drop_for_s: float = 5.0
    _acts: int = 0
    _drop_until: float = 0.0
    _rng: random.Random = field(default_factory=lambda: random.Random(0))
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def delay(self) -> None:
        if self.latency_ms or self.jitter_ms:
            with self._lock:
                ms = self.latency_ms + self._rng.uniform(-self.jitter_ms, self.jitter_ms)
            time.sleep(max(ms, 0.0) / 1e3)

    def dropped(self) -> bool:
        return time.monotonic() < self._drop_until

    def count_action(self) -> None:
        with self._lock:
            self._acts += 1
            if self._acts == self.drop_after:
                self._drop_until = time.monotonic() + self.drop_for_s
                log.warning("injected fault: the link drops for %.1f s after %d actions", self.drop_for_s, self._acts)


def _rpc(method: Callable[..., Reply]) -> Callable[..., Reply]:
    """Every answer: the session id in the trailing metadata, the injected faults, and the service's
    refusals and the robot's failures turned into status codes."""

    @functools.wraps(method)
    def handle(self: _RobotService, request: Any, context: grpc.ServicerContext) -> Reply:
        trailing = [(SESSION_KEY, self.session_id)]
        context.set_trailing_metadata(trailing)
        if self.faults.dropped():
            context.abort(grpc.StatusCode.UNAVAILABLE, "robot link dropped (injected fault)")
        self.faults.delay()
        try:
            return method(self, request, context)
        except LeaseHeld as e:
            context.set_trailing_metadata([*trailing, (HOLDER_KEY, e.holder)])
            code, message = grpc.StatusCode.FAILED_PRECONDITION, str(e)
        except LeaseLost as e:
            code, message = grpc.StatusCode.ABORTED, str(e)
        except LeaseError as e:
            code, message = grpc.StatusCode.FAILED_PRECONDITION, str(e)
        except _Refused as e:
            code, message = e.code, str(e)
        except RobotFailed as e:
            code, message = grpc.StatusCode.INTERNAL, str(e)
        context.abort(code, message)

    return handle


class _RobotService(robot_pb2_grpc.RobotServicer):
    def __init__(self, robot: Robot, faults: Faults, lease_timeout_s: float) -> None:
        self.robot = robot
        self.spec: RobotSpec = robot.spec()
        self.session_id = uuid.uuid4().hex
        self.faults = faults
        self.lease_timeout_s = lease_timeout_s
        self.started = time.monotonic()
        self.steps = 0
        self.clip = ActionClipper(self.spec)
        self.robot_lock = threading.Lock()
        self.watchdog = Watchdog(self.spec.control_period_s, lease_timeout_s, robot.hold, self.robot_lock)

    def _move(self, what: str, call: Callable[..., Reply], *args: Any) -> Reply:
        """A robot call under the robot lock; a raising robot becomes RobotFailed."""
        with self.robot_lock:
            try:
                return call(*args)
            except Exception as e:
                log.exception("robot %s failed in %s", self.spec.robot_id, what)
                raise RobotFailed(f"robot {self.spec.robot_id} failed in {what}: {e.__class__.__name__}: {e}") from e

    def _state(self, state: np.ndarray) -> list[float]:
        state = np.asarray(state, dtype=np.float64).ravel()
        if state.size != self.spec.observation_dim:
            raise RobotFailed(f"robot {self.spec.robot_id} returned a state of {state.size} floats; its spec "
                              f"says {self.spec.observation_dim}")
        return state.tolist()

    @staticmethod
    def _lease(context: grpc.ServicerContext) -> str | None:
        return dict(context.invocation_metadata()).get(LEASE_KEY)

    @_rpc
    def Handshake(self, request: pb.HandshakeRequest, context: grpc.ServicerContext) -> pb.HandshakeReply:
        if request.protocol_version != PROTOCOL_VERSION:
            raise _Refused(grpc.StatusCode.FAILED_PRECONDITION,
                           f"protocol version mismatch: the client speaks dbap.robot v{request.protocol_version}, "
                           f"robot {self.spec.robot_id} speaks v{PROTOCOL_VERSION}")
        s = self.spec
        return pb.HandshakeReply(
            protocol_version=PROTOCOL_VERSION, robot_id=s.robot_id, session_id=self.session_id,
            observation_dim=s.observation_dim, action_low=s.action_low, action_high=s.action_high,
            elements=[pb.Element(name=e.name, index=e.index, closed=e.closed, open=e.open) for e in s.elements],
            control_rate_hz=s.control_rate_hz, paced=s.paced, simulated=s.simulated, state_layout=s.state_layout,
            lease_timeout_s=self.lease_timeout_s)

    @_rpc
    def Acquire(self, request: pb.AcquireRequest, context: grpc.ServicerContext) -> pb.AcquireReply:
        lease = self.watchdog.acquire(request.client_name or "an unnamed client", self._lease(context))
        return pb.AcquireReply(session_id=self.session_id, lease_id=lease.lease_id)

    @_rpc
    def Renew(self, request: pb.Request, context: grpc.ServicerContext) -> pb.Ack:
        self.watchdog.check(self._lease(context))
        return pb.Ack(session_id=self.session_id)

    @_rpc
    def Release(self, request: pb.Request, context: grpc.ServicerContext) -> pb.Ack:
        self.watchdog.release(self._lease(context))
        return pb.Ack(session_id=self.session_id)

    @_rpc
    def Observe(self, request: pb.Request, context: grpc.ServicerContext) -> pb.State:
        self.watchdog.renew(self._lease(context))
        return pb.State(session_id=self.session_id, state=self._state(self._move("observe", self.robot.observe)))

    @_rpc
    def Act(self, request: pb.ActRequest, context: grpc.ServicerContext) -> pb.State:
        self.watchdog.check(self._lease(context))
        try:
            action = self.clip(np.array(request.action, dtype=np.float64))
        except ValueError as e:
            raise _Refused(grpc.StatusCode.INVALID_ARGUMENT, str(e)) from None
        state = self._move("act", self.robot.act, action)
        self.steps += 1
        self.watchdog.touch_motion()
        self.faults.count_action()
        return pb.State(session_id=self.session_id, state=self._state(state))

    @_rpc
    def Home(self, request: pb.Request, context: grpc.ServicerContext) -> pb.HomeReply:
        self.watchdog.check(self._lease(context))
        state, ticks = self._move("home", self.robot.home)
        self.watchdog.touch_motion()
        return pb.HomeReply(session_id=self.session_id, state=self._state(state), ticks=int(ticks))

    @_rpc
    def Arrange(self, request: pb.ArrangeRequest, context: grpc.ServicerContext) -> pb.State:
        self.watchdog.check(self._lease(context))
        if not self.spec.simulated:
            raise _Refused(grpc.StatusCode.FAILED_PRECONDITION, f"robot {self.spec.robot_id} is not simulated: "
                           "it cannot arrange its scene (a human puts it back)")
        if not isinstance(self.robot, ArrangeableRobot):
            raise _Refused(grpc.StatusCode.UNIMPLEMENTED, f"robot {self.spec.robot_id} has no arrange()")
        goals = 2 ** len(self.spec.elements)
        if request.goal_state >= goals:
            raise _Refused(grpc.StatusCode.INVALID_ARGUMENT,
                           f"goal state {request.goal_state} outside [0, {goals}) for {len(self.spec.elements)} elements")
        seed = request.seed if request.HasField("seed") else None
        state = self._move("arrange", self.robot.arrange, request.goal_state, seed)
        self.watchdog.touch_motion()
        return pb.State(session_id=self.session_id, state=self._state(state))

    @_rpc
    def Stop(self, request: pb.Request, context: grpc.ServicerContext) -> pb.Ack:
        self.watchdog.check(self._lease(context))
        self._move("stop", self.robot.stop)
        return pb.Ack(session_id=self.session_id)

    @_rpc
    def Status(self, request: pb.Request, context: grpc.ServicerContext) -> pb.StatusReply:
        holder, age = self.watchdog.holder()
        return pb.StatusReply(
            session_id=self.session_id, robot_id=self.spec.robot_id, steps=self.steps, clipped=self.clip.clipped,
            holds=self.watchdog.holds, lease_expiries=self.watchdog.expiries, holder=holder, lease_age_s=age,
            uptime_s=time.monotonic() - self.started)


class _TokenCheck(grpc.ServerInterceptor):
    """Every call carries `authorization: Bearer <token>` whose sha256 is the robot's; UNAUTHENTICATED
    otherwise. Only the hash is kept."""

    def __init__(self, token_hash: str) -> None:
        self._hash = token_hash

    def intercept_service(self, continuation: Callable, details: grpc.HandlerCallDetails) -> grpc.RpcMethodHandler:
        auth = dict(details.invocation_metadata).get("authorization", "")
        if not auth.startswith("Bearer "):
            return self._refuse("no robot token: send the metadata 'authorization: Bearer <token>'")
        if not token_matches(auth.removeprefix("Bearer "), self._hash):
            return self._refuse("wrong robot token")
        return continuation(details)

    @staticmethod
    def _refuse(message: str) -> grpc.RpcMethodHandler:
        def abort(request: bytes, context: grpc.ServicerContext) -> None:
            context.abort(grpc.StatusCode.UNAUTHENTICATED, message)

        return grpc.unary_unary_rpc_method_handler(abort)


class RobotServer:
    """A running robot server: `port` (the bound one), `address`, `session_id`; `stop()`, `wait()`."""

    def __init__(self, server: grpc.Server, service: _RobotService, host: str, port: int) -> None:
        self._server, self._service = server, service
        self.port = port
        self.address = f"{host}:{port}"
        self.session_id = service.session_id
        self._stopped = threading.Event()

    def stop(self, grace_s: float = 0.5) -> None:
        """Stop serving (calls in flight get `grace_s`), then stop the robot. Idempotent."""
        if self._stopped.is_set():
            return
        self._server.stop(grace_s).wait()
        self._service.watchdog.close()
        self._service._move("stop", self._service.robot.stop)
        self._stopped.set()
        log.info("robot %s: server stopped", self._service.spec.robot_id)

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the server stops; whether it did within `timeout_s`."""
        return not self._server.wait_for_termination(timeout_s)


def serve_robot(robot: Robot, address: str = DEFAULT_ADDRESS, *, token_hash: str | None, latency_ms: float = 0.0,
                jitter_ms: float = 0.0, drop_after: int | None = None, drop_for_s: float = 5.0,
                lease_timeout_s: float = 3.0) -> RobotServer:
    """Serve `robot` on `address` (HOST:PORT; port 0 picks a free one) until `stop()`. Refuses to start
    without a token hash (ValueError); OSError when the address cannot be bound (a port in use)."""
    if not token_hash or not re.fullmatch(r"[0-9a-f]{64}", token_hash):
        raise ValueError("a robot server needs its token's sha256 hash (make one with `dbap robot token create`)")
    if lease_timeout_s <= 0:
        raise ValueError(f"lease_timeout_s must be > 0, not {lease_timeout_s}")
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"address must be HOST:PORT, not {address!r}")
    service = _RobotService(robot, Faults(latency_ms, jitter_ms, drop_after, drop_for_s), lease_timeout_s)
    # so_reuseport off: a second server on a port in use must fail, not share it with the first.
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="robot-rpc"),
                         interceptors=[_TokenCheck(token_hash)], options=[("grpc.so_reuseport", 0)])
    robot_pb2_grpc.add_RobotServicer_to_server(service, server)
    try:
        bound = server.add_insecure_port(address)
    except RuntimeError as e:
        raise OSError(f"cannot listen on {address}: {e}") from None
    if bound == 0:
        raise OSError(f"cannot listen on {address}: the port is in use or the host is not this machine's")
    server.start()
    service.watchdog.start()
    log.info("robot %s: serving on %s:%d (session %s)", service.spec.robot_id, host, bound, service.session_id)
    return RobotServer(server, service, host, bound)
