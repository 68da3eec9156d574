"""The robot link end to end: a real gRPC server on loopback serving the real MuJoCo kitchen, and the
client the supervisor practises through. Handshake, the token, one controlling client and the lease,
clipping and the watchdog on the robot's side, network drops and restarts, reconnection, and the
property the link exists for: stepping the kitchen through it gives bit-identical states to stepping
it in process."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator

import grpc
import numpy as np
import pytest

from app.robot import robot_pb2 as pb
from app.robot import robot_pb2_grpc
from app.robot.client import RobotClient, RobotError, RobotHeld, RobotRefused, RobotRestarted, RobotUnavailable
from app.robot.interface import RobotSpec
from app.robot.kitchen_robot import KitchenRobot
from app.robot.server import PROTOCOL_VERSION, RobotServer, serve_robot
from app.robot.tokens import hash_token
from sim.env import make_env

TOKEN = "robot-test-token"
ELEMENTS = "slider,cabinet"


def _for(seconds: float) -> Callable[[], bool]:
    """A should_stop that says stop once `seconds` have passed."""
    deadline = time.monotonic() + seconds
    return lambda: time.monotonic() > deadline


@pytest.fixture
def serve() -> Iterator[Serve]:
    """serve(robot=None, address="127.0.0.1:0", **faults): a robot server, stopped after the test."""
    servers: list[RobotServer] = []

    def start(robot=None, address: str = "127.0.0.1:0", **options) -> RobotServer:
        servers.append(serve_robot(robot or KitchenRobot(ELEMENTS), address, token_hash=hash_token(TOKEN), **options))
        return servers[-1]

    yield start
    for server in servers:
        server.stop(grace_s=0)


@pytest.fixture
def clients() -> Iterator[Callable[..., RobotClient]]:
    made: list[RobotClient] = []

    def client(server: RobotServer, name: str = "dbap", token: str = TOKEN, **options) -> RobotClient:
        made.append(RobotClient(server.address, token, client_name=name, **options))
        return made[-1]

    yield client
    for c in made:
        c.close()


def _answer(call: Callable[[], np.ndarray], within_s: float = 5.0) -> np.ndarray:
    """call() once the channel has left its reconnection backoff (it answers "connection refused" at
    once meanwhile); RobotRestarted goes through."""
    deadline = time.monotonic() + within_s
    while True:
        try:
            return call()
        except RobotRestarted:
            raise
        except RobotUnavailable:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def _raw_stub(server: RobotServer) -> tuple[grpc.Channel, robot_pb2_grpc.RobotStub]:
    channel = grpc.insecure_channel(server.address)
    return channel, robot_pb2_grpc.RobotStub(channel)


AUTH = (("authorization", f"Bearer {TOKEN}"),)


def test_the_handshake_tells_the_robots_spec_and_session(serve, clients):
    server = serve()
    info = clients(server).connect()
    assert (info.protocol_version, info.robot_id, info.session_id) == (PROTOCOL_VERSION, "kitchen-sim", server.session_id)
    assert info.spec == RobotSpec("kitchen-sim", 32, (-1.0,) * 9, (1.0,) * 9, info.spec.elements, 12.5,
                                  paced=False, simulated=True, state_layout="kitchen")
    assert [(e.name, e.index, e.closed, e.open) for e in info.spec.elements] == [
        ("slider", 24, 0.0, 0.37), ("cabinet", 25, 0.0, 1.45)]
    assert info.lease_timeout_s == 3.0


def test_a_missing_or_wrong_token_is_refused(serve, clients):
    server = serve()
    with pytest.raises(RobotRefused, match="wrong robot token"):
        clients(server, token="not-the-token").connect()
    channel, stub = _raw_stub(server)
    with pytest.raises(grpc.RpcError) as refused:
        stub.Status(pb.Request(), timeout=2)
    channel.close()
    assert refused.value.code() == grpc.StatusCode.UNAUTHENTICATED
    assert "authorization: Bearer" in refused.value.details()


def test_another_protocol_version_is_refused_naming_both(serve):
    channel, stub = _raw_stub(serve())
    with pytest.raises(grpc.RpcError) as refused:
        stub.Handshake(pb.HandshakeRequest(protocol_version=2, client_name="future"), metadata=AUTH, timeout=2)
    channel.close()
    assert refused.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    assert "v2" in refused.value.details() and f"v{PROTOCOL_VERSION}" in refused.value.details()


def test_a_second_client_is_refused_naming_the_holder_but_may_read(serve, clients):
    server = serve()
    clients(server, name="alice").connect()
    bob = clients(server, name="bob")
    with pytest.raises(RobotHeld, match=r"robot held by alice since \d{4}-\d\d-\d\dT") as held:
        bob.connect()
    assert held.value.holder == "alice"
    assert bob.observe().shape == (32,)  # read-only calls need no lease
    assert bob.status().holder == "alice"
    channel, stub = _raw_stub(server)  # moving the arm without the lease
    with pytest.raises(grpc.RpcError) as refused:
        stub.Act(pb.ActRequest(action=[0.0] * 9), metadata=AUTH, timeout=2)
    channel.close()
    assert refused.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    assert "robot held by alice" in refused.value.details()


def test_a_dead_clients_lease_expires_and_the_next_client_gets_the_robot(serve, clients):
    server = serve(lease_timeout_s=0.5)
    channel, stub = _raw_stub(server)  # a client that takes the robot and dies without releasing it
    stub.Acquire(pb.AcquireRequest(client_name="crashed"), metadata=AUTH, timeout=2)
    channel.close()
    bob = clients(server, name="bob")
    with pytest.raises(RobotHeld, match="crashed"):
        bob.connect()
    start = time.monotonic()
    assert bob.reconnect(_for(5.0))
    assert time.monotonic() - start < 3.0
    status = bob.status()
    assert (status.holder, status.lease_expiries) == ("bob", 1)
    bob.act(np.zeros(9))
    time.sleep(1.0)  # the heartbeat keeps an idle client's lease (2 timeouts)
    assert bob.status().lease_expiries == 1 and bob.act(np.zeros(9)).shape == (32,)


def test_the_robot_clips_every_action_and_counts_it(serve, clients):
    client = clients(serve())
    client.connect()
    env = make_env(ELEMENTS, seed=4)
    assert np.array_equal(client.arrange(0, seed=4), env.state)
    wild = np.full(9, 5.0)
    not_finite = np.array([np.nan, 0.3, np.inf, -np.inf, 0.1, 0, 0, 0, 0])
    for action, safe in ((wild, np.ones(9)), (not_finite, np.array([0, 0.3, 0, 0, 0.1, 0, 0, 0, 0])),
                         (np.full(9, 0.2), np.full(9, 0.2))):
        env.step(safe)
        assert np.array_equal(client.act(action), env.state)
    assert client.status().clipped == 2
    with pytest.raises(RobotRefused, match="INVALID_ARGUMENT.*3 entries, the robot takes 9"):
        client.act(np.zeros(3))


def test_the_watchdog_holds_the_arm_once_per_gap(serve, clients):
    client = clients(serve())
    client.connect()
    for _ in range(5):
        client.act(np.zeros(9))
    before = client.status().holds  # 0, unless the machine stalled a round trip past 2 periods
    time.sleep(0.4)  # 5 control periods without an action
    assert client.status().holds == before + 1
    time.sleep(0.3)
    assert client.status().holds == before + 1  # one hold per gap, however long
    client.act(np.zeros(9))
    time.sleep(0.4)
    assert client.status().holds == before + 2


def test_stop_stops_the_robot_and_needs_the_lease(serve, clients):
    class CountingKitchen(KitchenRobot):
        stops = 0

        def stop(self) -> None:
            self.stops += 1

    robot = CountingKitchen(ELEMENTS)
    server = serve(robot)
    client = clients(server)
    with pytest.raises(RobotError, match="call connect"):
        client.stop()
    client.connect()
    client.stop()
    assert robot.stops == 1
    server.stop(grace_s=0)
    assert robot.stops == 2  # the server's shutdown stops it too


def test_a_network_drop_is_transient_and_the_session_goes_on(serve, clients):
    server = serve(drop_after=3, drop_for_s=0.6)
    client = clients(server)
    client.connect()
    for _ in range(3):
        client.act(np.zeros(9))
    with pytest.raises(RobotUnavailable, match="dropped") as dropped:
        client.act(np.zeros(9))
    assert not isinstance(dropped.value, RobotRestarted)
    assert client.link["state"] == "unreachable"
    assert client.reconnect(_for(5.0))
    assert client.info.session_id == server.session_id
    assert client.act(np.zeros(9)).shape == (32,)
    assert client.link["state"] == "connected" and client.status().steps == 4


def test_a_restarted_robot_is_reported_once(serve, clients):
    server = serve()
    client = clients(server)
    client.connect()
    client.act(np.zeros(9))
    server.stop(grace_s=0)
    with pytest.raises(RobotUnavailable, match="unreachable"):
        client.act(np.zeros(9))
    assert client.reconnect(_for(0.5)) is False  # nobody there: gives up when told to
    restarted = serve(address=server.address)
    with pytest.raises(RobotRestarted) as report:
        _answer(lambda: client.act(np.zeros(9)))  # the new robot does not know our lease
    assert (report.value.old_session, report.value.new_session) == (server.session_id, restarted.session_id)
    assert client.reconnect(_for(5.0))  # reported already: reconnect just connects
    assert client.info.session_id == restarted.session_id
    assert client.act(np.zeros(9)).shape == (32,)


def test_a_console_thread_meeting_a_restart_leaves_its_report_to_the_driving_thread(serve, clients):
    server = serve()
    client = clients(server)
    client.connect()
    server.stop(grace_s=0)
    serve(address=server.address)
    seen: list[BaseException] = []

    def console() -> None:
        try:
            _answer(client.observe)
        except RobotRestarted as e:
            seen.append(e)

    reader = threading.Thread(target=console)
    reader.start()
    reader.join()
    assert len(seen) == 1
    with pytest.raises(RobotRestarted):
        _answer(lambda: client.act(np.zeros(9)))
    assert client.reconnect(_for(5.0))


def test_reconnect_waits_for_the_robot_and_reports_its_restart_once_connected(serve, clients):
    server = serve()
    client = clients(server)
    client.connect()
    server.stop(grace_s=0)
    later = threading.Timer(0.8, lambda: serve(address=server.address))
    later.start()
    start = time.monotonic()
    with pytest.raises(RobotRestarted):
        client.reconnect(_for(10.0))
    later.join()
    assert 0.7 < time.monotonic() - start < 5.0
    assert client.act(np.zeros(9)).shape == (32,)  # connected to the new session already
    assert client.status().holder == "dbap"


def test_the_kitchen_through_the_link_is_bit_identical_to_the_kitchen_in_process(serve, clients):
    client = clients(serve(KitchenRobot(ELEMENTS, seed=0)))
    client.connect()
    local = make_env(ELEMENTS, seed=11)
    states = [(client.arrange(0, seed=11), local.state)]
    rng = np.random.default_rng(0)
    for i, action in enumerate(rng.uniform(-1, 1, (40, 9)).astype(np.float32)):  # a policy's float32
        if i == 20:
            time.sleep(0.3)  # the watchdog holds meanwhile: that must not change the next step
        local.step(action)
        states.append((client.act(action), local.state))
    remote_home, ticks = client.home()
    local.home_arm()
    states.append((remote_home, local.state))
    remote_arranged = client.arrange(3)
    local.reset_to(3)
    states.append((remote_arranged, local.state))
    for action in rng.uniform(-1, 1, (10, 9)):
        local.step(action)
        states.append((client.act(action), local.state))
    assert ticks > 8
    assert client.status().holds >= 1
    assert [i for i, (remote, here) in enumerate(states)
            if remote.dtype != np.float64 or remote.tobytes() != here.tobytes()] == []


class FailingRobot(KitchenRobot):
    """A robot whose arm faults on its 3rd action."""

    acts = 0

    def act(self, action: np.ndarray) -> np.ndarray:
        self.acts += 1
        if self.acts == 3:
            raise RuntimeError("joint 4 over torque")
        return super().act(action)


def test_a_robot_that_raises_answers_internal_and_the_server_goes_on(serve, clients):
    client = clients(serve(FailingRobot(ELEMENTS)))
    client.connect()
    client.act(np.zeros(9))
    client.act(np.zeros(9))
    with pytest.raises(RobotError, match="failed in act: RuntimeError: joint 4 over torque") as failed:
        client.act(np.zeros(9))
    assert not isinstance(failed.value, (RobotRefused, RobotUnavailable))
    assert client.act(np.zeros(9)).shape == (32,)
    assert client.status().steps == 3


def test_the_link_record_for_the_console(serve, clients):
    client = clients(serve())
    assert client.link["state"] == "closed"
    client.connect()
    for _ in range(20):
        client.act(np.zeros(9))
    link = client.link
    assert link["state"] == "connected" and link["steps"] == 20 and link["address"] == client.address
    assert 0 < link["rtt_p50_ms"] <= link["rtt_p99_ms"] < 1000
    client.close()
    assert client.link["state"] == "closed"
