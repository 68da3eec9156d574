"""What the robot's side enforces whatever the client says, piece by piece: the action clipper, the
lease and its watchdog, the token and its hash file, and a server that will not start unsafely."""
from __future__ import annotations

import socket
import stat
import threading
import time

import numpy as np
import pytest

from app.robot.interface import ElementSpec, RobotSpec
from app.robot.kitchen_robot import KitchenRobot
from app.robot.safety import ActionClipper, LeaseError, LeaseHeld, LeaseLost, Watchdog
from app.robot.server import serve_robot
from app.robot.tokens import hash_token, new_token, read_token_hash, token_matches, write_token_hash

SPEC = RobotSpec("arm", 4, (-1.0, -1.0, 0.0), (1.0, 1.0, 0.5), (ElementSpec("door", 3, 0.0, 1.0),), 10.0,
                 paced=True, simulated=False, state_layout="custom")


def test_the_clipper_makes_actions_finite_and_within_bounds_and_counts_them():
    clip = ActionClipper(SPEC)
    assert clip(np.array([0.5, -0.5, 0.25])).tolist() == [0.5, -0.5, 0.25]
    assert clip(np.array([3.0, -7.0, 0.6])).tolist() == [1.0, -1.0, 0.5]
    assert clip(np.array([np.nan, np.inf, -np.inf])).tolist() == [0.0, 0.0, 0.0]
    assert clip.clipped == 2
    with pytest.raises(ValueError, match="4 entries, the robot takes 3"):
        clip(np.zeros(4))


def test_a_spec_with_inconsistent_fields_is_refused():
    with pytest.raises(ValueError, match="2 low and 1 high"):
        RobotSpec("arm", 4, (0.0, 0.0), (1.0,), (), 10.0, paced=True, simulated=False)
    with pytest.raises(ValueError, match="door .*outside the 4-long observation"):
        RobotSpec("arm", 4, (0.0,), (1.0,), (ElementSpec("door", 4, 0.0, 1.0),), 10.0, paced=True, simulated=False)


def _watchdog(period_s: float = 0.02, lease_timeout_s: float = 0.2) -> tuple[Watchdog, list[float]]:
    held: list[float] = []
    dog = Watchdog(period_s, lease_timeout_s, lambda: held.append(time.monotonic()), threading.Lock())
    dog.start()
    return dog, held


def test_one_lease_at_a_time_renewed_by_its_holder_refused_to_others():
    dog, _ = _watchdog(lease_timeout_s=10)
    lease = dog.acquire("alice", None)
    assert dog.acquire("alice", lease.lease_id) is lease  # her own lease, renewed
    with pytest.raises(LeaseHeld, match="robot held by alice since"):
        dog.acquire("bob", None)
    with pytest.raises(LeaseHeld):
        dog.check(None)
    with pytest.raises(LeaseLost, match="held by alice"):
        dog.check("an-old-lease")
    dog.check(lease.lease_id)
    dog.release(lease.lease_id)
    with pytest.raises(LeaseError, match="acquire the robot first"):
        dog.check(None)
    with pytest.raises(LeaseLost, match="expired"):
        dog.check(lease.lease_id)
    assert dog.holder() == ("", 0.0)
    dog.close()


def test_the_watchdog_holds_after_two_idle_periods_and_expires_a_silent_lease():
    dog, held = _watchdog(period_s=0.02, lease_timeout_s=0.6)
    lease = dog.acquire("alice", None)
    dog.touch_motion()
    moved = time.monotonic()
    time.sleep(0.15)
    assert len(held) == 1 and held[0] - moved >= 0.04  # once, after 2 periods
    dog.check(lease.lease_id)  # a call renews the lease without moving: no second hold
    time.sleep(0.2)
    assert len(held) == 1 and dog.holder()[0] == "alice"
    time.sleep(0.8)
    assert dog.holder() == ("", 0.0) and dog.expiries == 1
    dog.close()


def test_tokens_are_kept_as_their_hash(tmp_path):
    token = new_token()
    assert len(token) >= 43 and token != new_token()
    path = tmp_path / "var" / "robot-token.sha256"
    write_token_hash(path, hash_token(token))
    assert token not in path.read_text()
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert token_matches(token, read_token_hash(path)) and not token_matches(token + "x", read_token_hash(path))
    path.write_text(token)
    with pytest.raises(ValueError, match="does not hold a robot token's sha256"):
        read_token_hash(path)


def test_a_server_refuses_to_start_without_a_token_hash_or_on_a_port_in_use():
    robot = KitchenRobot("slider")
    with pytest.raises(ValueError, match="needs its token's sha256 hash"):
        serve_robot(robot, "127.0.0.1:0", token_hash=None)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        with pytest.raises(OSError, match="cannot listen on 127.0.0.1:"):
            serve_robot(robot, f"127.0.0.1:{taken.getsockname()[1]}", token_hash=hash_token("t"))
