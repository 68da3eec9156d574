"""The replay ring buffer and demonstration relabelling (what the practice loop feeds AWAC)."""
from __future__ import annotations

import numpy as np
import pytest

from core import replay as replay_module
from core.relabel import relabel_demonstrations, step_done, step_goals
from core.replay import ReplayBuffer, n_step_returns
from sim.dataset import Demonstrations


def transitions(start: int, n: int, obs_dim: int = 3, act_dim: int = 2) -> tuple[np.ndarray, ...]:
    """Transition i carries its index i everywhere, so order and pairing are checkable."""
    i = np.arange(start, start + n, dtype=np.float32)
    return (np.repeat(i[:, None], obs_dim, 1), np.repeat(i[:, None], act_dim, 1), i, i[:, None] + np.zeros(obs_dim) + 0.5,
            (i % 2).astype(bool))


def stored_ids(buf: ReplayBuffer) -> list[int]:
    return [int(v) for v in buf.obs[buf._chronological(), 0]]


def test_ring_buffer_wraps_around_and_keeps_the_newest() -> None:
    buf = ReplayBuffer(3, 2, capacity=5)
    for k in range(3):
        buf.add(*(a[0] for a in transitions(k, 1)))  # single transitions
    buf.add(*transitions(3, 4))  # a batch that wraps
    assert (len(buf), buf.ptr) == (5, 2)
    assert stored_ids(buf) == [2, 3, 4, 5, 6]
    buf.add(*transitions(10, 12))  # more than the capacity at once
    assert stored_ids(buf) == [17, 18, 19, 20, 21]


def test_sample_shapes_and_pairing() -> None:
    buf = ReplayBuffer(3, 2, capacity=100)
    buf.add(*transitions(0, 40))
    b = buf.sample(64, np.random.default_rng(0))
    assert {k: tuple(v.shape) for k, v in b.items()} == \
        {"obs": (64, 3), "action": (64, 2), "reward": (64,), "next_obs": (64, 3), "done": (64,), "horizon": (64,)}
    assert all(str(v.dtype) == "torch.float32" for v in b.values())
    ids = b["obs"][:, 0]
    assert (ids < 40).all() and (b["reward"] == ids).all() and (b["next_obs"][:, 0] == ids + 0.5).all()
    assert (b["done"] == ids % 2).all() and (b["horizon"] == 1).all()  # one-step unless told otherwise


def test_n_step_returns_by_hand() -> None:
    """γ = 0.5, n = 2 over an episode that reaches its goal at its last step, and over one that times out."""
    nxt = np.arange(4, dtype=np.float32)[:, None] + 0.5  # next_obs of step t is t + 0.5
    out = n_step_returns(np.array([1.0, 2.0, 3.0, 4.0]), nxt, np.array([0, 0, 0, 1.0]), 0.5, 2)
    assert out["reward"].tolist() == [1 + 0.5 * 2, 2 + 0.5 * 3, 3 + 0.5 * 4, 4.0]
    assert out["next_obs"][:, 0].tolist() == [1.5, 2.5, 3.5, 3.5]
    assert out["done"].tolist() == [0, 0, 1, 1] and out["horizon"].tolist() == [2, 2, 2, 1]
    timed_out = n_step_returns(np.array([1.0, 2.0, 3.0]), nxt[:3], np.zeros(3), 0.5, 5)
    assert timed_out["reward"].tolist() == [1 + 1 + 0.75, 2 + 1.5, 3.0]  # the episode's end cuts every sum short
    assert timed_out["next_obs"][:, 0].tolist() == [2.5] * 3 and timed_out["horizon"].tolist() == [3, 2, 1]
    assert timed_out["done"].tolist() == [0, 0, 0]  # a time limit is not a terminal
    one = n_step_returns(np.array([1.0, 2.0]), nxt[:2], np.array([0, 1.0]), 0.9, 1)  # n = 1: unchanged
    assert one["reward"].tolist() == [1, 2] and one["horizon"].tolist() == [1, 1]
    with pytest.raises(ValueError, match="n must be >= 1"):
        n_step_returns(np.ones(2), nxt[:2], np.zeros(2), 0.9, 0)


def test_horizons_are_stored_sampled_and_saved(tmp_path) -> None:
    buf = ReplayBuffer(3, 2, capacity=10)
    obs, act, rew, nxt, done = transitions(0, 4)
    buf.add(obs, act, rew, nxt, done, horizon=np.array([3, 2, 1, 1.0]))
    buf.add(*transitions(4, 2))
    assert buf.horizon[:6].tolist() == [3, 2, 1, 1, 1, 1]
    b = buf.sample(32, np.random.default_rng(0))
    assert (b["horizon"] == np.array([3, 2, 1, 1, 1, 1])[b["obs"][:, 0].long()]).all()
    path = buf.save(tmp_path / "r.npz")
    again = ReplayBuffer(3, 2, capacity=10)
    again.load(path)
    assert again.horizon[:6].tolist() == [3, 2, 1, 1, 1, 1]
    with np.load(path) as z:  # a file written before horizons existed loads with every horizon 1
        np.savez(tmp_path / "old.npz", **{k: z[k] for k in z.files if k != "horizon"})
    again.load(tmp_path / "old.npz")
    assert len(again) == 6 and again.horizon[:6].tolist() == [1] * 6
    with pytest.raises(ValueError, match="horizon"):
        buf.add(obs, act, rew, nxt, done, horizon=np.ones(3))


def test_bad_input_is_a_clear_error() -> None:
    buf = ReplayBuffer(3, 2, capacity=10)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(4, np.random.default_rng(0))
    obs, act, rew, nxt, done = transitions(0, 4)
    with pytest.raises(ValueError, match="action"):
        buf.add(obs, act[:, :1], rew, nxt, done)
    with pytest.raises(ValueError, match="reward"):
        buf.add(obs, act, rew[:3], nxt, done)


def test_save_load_roundtrip_after_wrap(tmp_path) -> None:
    buf = ReplayBuffer(3, 2, capacity=6)
    buf.add(*transitions(0, 9))
    path = buf.save(tmp_path / "replay.npz")
    other = ReplayBuffer(3, 2, capacity=6)
    other.load(path)
    assert stored_ids(other) == stored_ids(buf) == [3, 4, 5, 6, 7, 8]
    for name in ("obs", "action", "reward", "next_obs", "done"):
        np.testing.assert_array_equal(getattr(other, name)[other._chronological()], getattr(buf, name)[buf._chronological()])
    other.add(*transitions(100, 1))  # continues as a ring: the oldest (3) goes
    assert stored_ids(other) == [4, 5, 6, 7, 8, 100]
    assert [p.name for p in tmp_path.iterdir()] == ["replay.npz"]  # no temp file left behind
    with pytest.raises(ValueError, match="obs_dim=4"):
        ReplayBuffer(4, 2).load(path)


def test_a_crash_while_saving_keeps_the_previous_file(tmp_path, monkeypatch) -> None:
    buf = ReplayBuffer(3, 2, capacity=10)
    buf.add(*transitions(0, 4))
    path = buf.save(tmp_path / "replay.npz")

    def crash(f, **arrays):
        f.write(b"half a file")
        raise KeyboardInterrupt

    buf.add(*transitions(4, 4))
    monkeypatch.setattr(replay_module.np, "savez", crash)
    with pytest.raises(KeyboardInterrupt):
        buf.save(path)
    monkeypatch.undo()
    old = ReplayBuffer(3, 2, capacity=10)
    old.load(path)
    assert stored_ids(old) == [0, 1, 2, 3]
    assert [p.name for p in tmp_path.iterdir()] == ["replay.npz"]


def hand_made_demos() -> Demonstrations:
    """Two elements (4 goal states). Segment 0: 0 -> 1, reached at step 2. Segment 1: 1 -> 3, failed
    (steps 3-4). Segment 2: 1 -> 3 again, reached at step 8."""
    n, d = 9, 2
    obs = np.arange(n * d, dtype=np.float32).reshape(n, d)
    return Demonstrations(
        observations=obs, actions=np.full((n, 9), 0.1, np.float32), rewards=-np.arange(n, dtype=np.float32),
        next_observations=obs + 100, states=np.array([0, 0, 1, 1, 1, 1, 1, 1, 3]),
        segment=np.array([0, 0, 0, 1, 1, 2, 2, 2, 2]),
        seg_start=np.array([0, 3, 5]), seg_end=np.array([3, 5, 9]), seg_from=np.array([0, 1, 1]),
        seg_target=np.array([1, 3, 3]), seg_success=np.array([True, False, True]),
        changepoint_step=np.array([-1, 2, 8]), changepoint_state=np.array([0, 1, 3]), elements=("slider", "cabinet"),
    )


def one_hot(g: int) -> np.ndarray:
    return np.eye(4, dtype=np.float32)[g]


def test_relabelling_labels_every_step_with_its_segment_goal() -> None:
    demos = hand_made_demos()
    assert step_goals(demos).tolist() == [1, 1, 1, 3, 3, 3, 3, 3, 3]
    assert step_done(demos).tolist() == [0, 0, 1, 0, 0, 0, 0, 0, 1]  # the changepoints, not the failure
    out = relabel_demonstrations(demos, one_hot)
    assert out["obs"].shape == (9, 6) and out["next_obs"].shape == (9, 6)
    np.testing.assert_array_equal(out["obs"][:, :2], demos.observations)
    np.testing.assert_array_equal(out["next_obs"][:, :2], demos.next_observations)
    assert out["obs"][:, 2:].argmax(1).tolist() == [1, 1, 1, 3, 3, 3, 3, 3, 3]
    np.testing.assert_array_equal(out["next_obs"][:, 2:], out["obs"][:, 2:])
    np.testing.assert_array_equal(out["reward"], demos.rewards)
    buf = ReplayBuffer(6, 9)
    buf.add(**out)
    assert len(buf) == 9


def test_relabelling_can_drop_failed_segments_and_takes_any_encoding() -> None:
    demos = hand_made_demos()
    calls: list[int] = []

    def goal_vector(g: int) -> np.ndarray:  # the hardware variant: the goal's observation vector
        calls.append(g)
        return np.array([g, 10 * g, -g], np.float32)

    out = relabel_demonstrations(demos, goal_vector, keep_failed=False)
    assert out["obs"].shape == (7, 5)
    assert out["reward"].tolist() == [0, -1, -2, -5, -6, -7, -8]
    assert out["done"].tolist() == [0, 0, 1, 0, 0, 0, 1]
    assert out["obs"][:, 3].tolist() == [10, 10, 10, 30, 30, 30, 30]
    assert sorted(calls) == [1, 3]  # once per goal, not per step


def test_relabelling_rejects_inconsistent_demonstrations() -> None:
    demos = hand_made_demos()
    demos.segment = np.array([0, 0, 0, 1, 1, 2, 2, 2, 5])
    with pytest.raises(ValueError, match="segment"):
        relabel_demonstrations(demos, one_hot)
