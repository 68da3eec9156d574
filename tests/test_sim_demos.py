"""`dbap demos` end to end, and the Minari / D4RL loader on small files written in their formats."""
import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from app.commands.cli import app
from sim.demos import load_demonstrations
from sim.env import make_env
from sim.scene import INIT_QPOS

runner = CliRunner()


@pytest.mark.parametrize("mode, action_dim", [("joint", 9), ("ee", 7)])
def test_demos_command_writes_a_consistent_file(tmp_path, mode, action_dim):
    out = tmp_path / "d.npz"
    result = runner.invoke(app, ["demos", "--elements", "slider,cabinet", "--episodes", "3", "--seed", "4",
                                 "--action-mode", mode, "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output.strip().splitlines()[-1])
    d = load_demonstrations(out)
    n, s = len(d), len(d.seg_start)
    assert summary["toggles"] == s == 3 and summary["steps"] == n
    assert d.observations.shape == d.next_observations.shape == (n, 32) and d.actions.shape == (n, action_dim)
    assert d.rewards.shape == d.states.shape == d.segment.shape == (n,)
    assert d.seg_start[0] == 0 and (d.seg_start[1:] == d.seg_end[:-1]).all() and d.seg_end[-1] == n
    assert np.allclose(d.observations[1:], d.next_observations[:-1])  # one continuous stream
    # changepoints: start state first, then one per successful toggle, labelled with the state reached
    assert d.changepoint_step[0] == -1 and len(d.changepoint_step) == 1 + d.seg_success.sum()
    ok = d.seg_success
    assert ok.all()  # the demonstrator toggles through either action mode
    assert (d.changepoint_step[1:] == d.seg_end[ok] - 1).all()
    assert (d.changepoint_state[1:] == d.seg_target[ok]).all()
    assert (d.states[d.changepoint_step[1:]] == d.changepoint_state[1:]).all()
    assert (d.seg_target != d.seg_from).all() and (d.rewards <= 0).all()
    assert summary["toggle_success_rate"] == pytest.approx(ok.mean())


@pytest.mark.parametrize("flags, name", [(["--elements", "slider,oven"], "--elements"),
                                         (["--episodes", "0"], "--episodes"),
                                         (["--action-mode", "torque"], "--action-mode")])
def test_demos_command_bad_flags(tmp_path, flags, name):
    result = runner.invoke(app, ["demos", *flags, "--out", str(tmp_path / "x.npz")])
    assert result.exit_code == 2 and name in result.output and "Traceback" not in result.output


def synthetic_kitchen_qpos():
    """A kitchen run in qpos: slider opened over 20 steps, then cabinet opened over 20 steps."""
    qpos = np.repeat(INIT_QPOS[None], 61, axis=0)
    qpos[5:25, 19] = np.linspace(0, 0.37, 20)
    qpos[25:, 19] = 0.37
    qpos[30:50, 21] = np.linspace(0, 1.45, 20)
    qpos[50:, 21] = 1.45
    qpos[:, 0] += np.linspace(0, 0.3, 61)  # the arm moves too
    return qpos


def check_labels(d):
    assert d.elements == ("slider", "cabinet") and d.observations.shape == (60, 32)
    assert d.goal_sequence == [0, 1, 3]
    assert (d.seg_from[:2] == [0, 1]).all() and (d.seg_target[:2] == [1, 3]).all() and d.seg_success[:2].all()
    # the slider is within ε (5.55 cm) of open at step 22 (θ = 0.332 → next obs index 23)
    assert d.changepoint_step[1] == 21
    assert np.allclose(d.observations[:, 0], synthetic_kitchen_qpos()[:60, 0])
    assert np.allclose(d.observations[:, 24], synthetic_kitchen_qpos()[:60, 19])


def test_minari_loader(tmp_path):
    qpos = synthetic_kitchen_qpos()
    obs = np.zeros((61, 59))
    obs[:, :9], obs[:, 18:39] = qpos[:, :9], qpos[:, 9:]
    path = tmp_path / "kitchen-mixed" / "data"
    path.mkdir(parents=True)
    with h5py.File(path / "main_data.hdf5", "w") as f:
        ep = f.create_group("episode_0")
        ep.create_group("observations").create_dataset("observation", data=obs)
        ep.create_dataset("actions", data=np.zeros((60, 9)))
    d = load_demonstrations(tmp_path / "kitchen-mixed", elements="slider,cabinet")
    assert d.source == "minari"
    check_labels(d)


def test_d4rl_loader(tmp_path):
    qpos = synthetic_kitchen_qpos()
    obs = np.zeros((61, 60))
    obs[:, :30] = qpos
    with h5py.File(tmp_path / "kitchen.hdf5", "w") as f:
        f["observations"] = obs
        f["actions"] = np.zeros((61, 9))
        f["terminals"] = np.zeros(61, dtype=bool)
    d = load_demonstrations(tmp_path / "kitchen.hdf5", elements="slider,cabinet")
    assert d.source == "d4rl"
    check_labels(d)


def test_loader_state_layout_matches_env(tmp_path):
    """A loaded kitchen state equals the env's own observation of the same qpos (up to obs noise)."""
    env = make_env("slider,cabinet", seed=0)
    env.reset_to(3)
    q = env.data.qpos.copy()
    obs = np.zeros((2, 60))
    obs[:, :30] = q
    with h5py.File(tmp_path / "k.hdf5", "w") as f:
        f["observations"], f["actions"] = obs, np.zeros((2, 9))
    d = load_demonstrations(tmp_path / "k.hdf5", elements="slider,cabinet")
    mask = np.ones(32, bool)
    mask[9:18] = False  # velocities: finite differences vs simulator
    assert np.allclose(d.observations[0][mask], env.state[mask], atol=3e-3)


@pytest.mark.parametrize("rehome_prob", [0.0, 1.0])
def test_reversals_start_from_home_only_when_play_rehomes(rehome_prob):
    """With one element every toggle after the first reverses the element in hand. The re-home rule
    (DemonstratorConfig.rehome_prob) decides whether those closings/openings are demonstrated from
    the home posture, where the long-horizon evaluation starts them, or straight from the handle."""
    from sim.demonstrator import DemonstratorConfig
    from sim.demos import generate_demos
    from sim.scene import HOME_ARM

    demos = generate_demos("slider", 4, seed=0, config=DemonstratorConfig(rehome_prob=rehome_prob))
    assert demos.seg_success.all()
    for start, end in zip(demos.seg_start[1:], demos.seg_end[1:]):
        arm = demos.observations[start:end, :7]
        near_home = np.abs(arm - HOME_ARM[:7]).max(axis=1) < 0.1
        assert near_home.any() == (rehome_prob == 1.0)


def _demo_edges(d) -> dict[tuple[int, int], int]:
    from core.graph import TaskGraph

    return {(e["source"], e["target"]): e["demo_count"] for e in TaskGraph.from_demos(d, 4).edges()}


def _segments(d):
    return [(int(f), int(t), bool(ok)) for f, t, ok in zip(d.seg_from, d.seg_target, d.seg_success)]


def test_minari_loader_reads_episodes_in_order_and_apart(tmp_path):
    """Eleven episodes (episode_10 sorts before episode_2 by name), each truncated or terminated, with
    the format's own rewards: read in episode order, every episode starting at its own first state,
    no segment or task-graph edge across two episodes, rewards the sim's."""
    from tests.kitchen_files import episode_qpos, write_minari

    episodes = [episode_qpos([("slider", True)], tag=0.01 * i)[:-1] for i in range(10)]  # ends on reaching
    episodes.append(episode_qpos([("cabinet", True), ("cabinet", False)], tag=0.1))
    d = load_demonstrations(write_minari(tmp_path / "kitchen", episodes), elements="slider,cabinet")
    assert d.source == "minari" and len(d) == sum(len(q) - 1 for q in episodes)
    assert list(d.episode_start) == list(np.cumsum([0] + [len(q) - 1 for q in episodes[:-1]]))
    assert np.allclose(d.observations[d.episode_start, 0], [0.01 * i for i in range(10)] + [0.1])
    assert np.allclose(d.actions[d.episode_start, 0], [0.01 * i for i in range(11)])
    assert d.goal_sequences == [[0, 1]] * 10 + [[0, 2, 0]]
    assert _segments(d) == [(0, 1, True)] * 10 + [(0, 2, True), (2, 0, True), (0, 0, False)]
    assert _demo_edges(d) == {(0, 1): 10, (0, 2): 1, (2, 0): 1}  # the resets 1 → 0 are no demonstrated skill
    assert (d.rewards <= 0).all()  # the kitchen reward, not the file's 1.0


def test_d4rl_loader_splits_on_timeouts_and_terminals(tmp_path):
    """One flat stream of three episodes: the first ends on a timeout right where it opened the
    cabinet, the second on a terminal, the third with the file. Each is its own episode."""
    from tests.kitchen_files import episode_qpos, write_d4rl

    episodes = [episode_qpos([("slider", True), ("cabinet", True)], tag=0.1)[:-1],
                episode_qpos([("cabinet", True)], tag=0.2),
                episode_qpos([("slider", False)], start={"slider": True}, tag=0.3)]
    path = write_d4rl(tmp_path / "kitchen.hdf5", episodes, ["timeout", "terminal", "eof"])
    d = load_demonstrations(path, elements="slider,cabinet")
    assert d.source == "d4rl" and len(d) == sum(len(q) - 1 for q in episodes)
    assert np.allclose(d.observations[d.episode_start, 0], [0.1, 0.2, 0.3])
    assert d.goal_sequences == [[0, 1, 3], [0, 2], [1, 0]]
    assert _demo_edges(d) == {(0, 1): 1, (1, 3): 1, (0, 2): 1, (1, 0): 1}  # no 3 → 0, no 2 → 1
    # a segment never spans two episodes
    for start, end in zip(d.seg_start, d.seg_end):
        assert np.searchsorted(d.episode_start, start, side="right") == np.searchsorted(d.episode_start, end - 1,
                                                                                       side="right")


def test_recorded_episodes_survive_the_npz_and_old_files_read_as_one(tmp_path):
    from sim.dataset import Demonstrations
    from tests.kitchen_files import episode_qpos, write_d4rl

    episodes = [episode_qpos([("slider", True)]), episode_qpos([("cabinet", True)])]
    d = load_demonstrations(write_d4rl(tmp_path / "k.hdf5", episodes, ["timeout", "eof"]), elements="slider,cabinet")
    again = Demonstrations.load(d.save(tmp_path / "k.npz"))
    assert list(again.episode_start) == list(d.episode_start) and again.goal_sequences == d.goal_sequences
    with np.load(tmp_path / "k.npz") as z:  # a file written before episodes were recorded
        np.savez(tmp_path / "old.npz", **{k: z[k] for k in z.files if k != "episode_start"})
    assert list(Demonstrations.load(tmp_path / "old.npz").episode_start) == [0]


def test_sharded_play_is_the_same_on_one_and_two_workers():
    """Play made as shards (sim.demos.generate_play) does not depend on how many processes made it:
    each shard has a seed of its own and they are joined in order, as episodes of one dataset."""
    from dataclasses import fields

    from sim.demos import generate_play

    counted = []
    one = generate_play("slider", 5, seed=3, shards=2, workers=1)
    two = generate_play("slider", 5, seed=3, shards=2, workers=2, progress=counted.append)
    for f in fields(one):
        a, b = getattr(one, f.name), getattr(two, f.name)
        assert (np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b), f.name
    assert sum(counted) == 5  # progress is the sum of the shards'
    assert len(one.seg_start) == 5 and one.episode_start.tolist() == [0, int(one.seg_end[2])]
    # each shard starts from the human reset: its first changepoint is the closed state, at the step before it
    assert one.changepoint_step[np.searchsorted(one.changepoint_step, one.episode_start[1] - 1)] == one.episode_start[1] - 1
    assert one.goal_sequences[0][0] == 0 and all(seq for seq in one.goal_sequences)
    # one shard is one continuous stream, the play of before
    from sim.demos import generate_demos

    assert np.array_equal(generate_play("slider", 2, seed=3).actions, generate_demos("slider", 2, seed=3).actions)


def test_demos_command_shards(tmp_path):
    out = tmp_path / "d.npz"
    result = runner.invoke(app, ["demos", "--elements", "slider", "--episodes", "2", "--shards", "2", "--workers", "1",
                                 "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert load_demonstrations(out).episode_start.tolist()[0] == 0 and len(load_demonstrations(out).episode_start) == 2
    bad = runner.invoke(app, ["demos", "--episodes", "2", "--shards", "3", "--out", str(out)])
    assert bad.exit_code == 2 and "--shards" in bad.output
