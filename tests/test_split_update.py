"""Pretraining's update on two processes (core/split_update.py): the same weights, optimizer moments and
statistics bit for bit as the update in one process, for a bare learner and for the real kitchen's smoke
loop's pretraining and a whole run with a checkpoint and a resume; a helper that dies is a clear error within a second or two, not a hang; a pretraining stopped
midway leaves no helper behind."""
from __future__ import annotations

import multiprocessing
import os
import signal
import time
from dataclasses import asdict, replace

import pytest
import torch

from app.assembly import build_loop
from core.agents.awac import AWAC
from core.agents.iql import IQL, IQLConfig
from core.events import EpisodeEnded, Evaluated
from core.practice import ImmediateResetGate
from core.split_update import HelperGone, SplitUpdate
from tests.test_practice import smoke_config

OBS, ACT = 20, 4
UPDATES = 300


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


def batch(generator: torch.Generator, size: int = 32) -> dict[str, torch.Tensor]:
    return {"obs": torch.randn(size, OBS, generator=generator), "action": torch.rand(size, ACT, generator=generator) * 2 - 1,
            "reward": -torch.rand(size, generator=generator), "next_obs": torch.randn(size, OBS, generator=generator),
            "done": (torch.rand(size, generator=generator) < 0.1).float(),
            "horizon": torch.randint(1, 4, (size,), generator=generator).float()}


def same_state(a: dict, b: dict) -> bool:
    """Every tensor of two (nested) state dicts equal, every other value equal."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_state(a[k], b[k]) for k in a)
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    return a == b


@pytest.mark.parametrize("online", [False, True])
def test_a_split_update_is_the_update_bit_for_bit(online: bool) -> None:
    """Offline, and in practice with the anchor (IQLConfig.anchor_weight), which both processes hold."""
    torch.manual_seed(0)
    config = IQLConfig(actor_hidden=(32, 32), critic_hidden=(32, 32), actor_ema=0.99, anchor_weight=1.0)
    serial, split_agent = IQL(OBS, ACT, config), IQL(OBS, ACT, config)
    split_agent.load_state_dict(serial.state_dict())
    g = torch.Generator().manual_seed(1)
    split = SplitUpdate(split_agent, batch(g), online)
    for i in range(40):
        b = batch(g)
        assert split.update(b) == serial.update(b, online)  # both halves' statistics, in the update's order
        if i == 20:
            split.sync()  # a checkpoint midway: the helper's optimizer moments in the agent
            assert same_state(split_agent.state_dict(), serial.state_dict())
    split.close()
    assert split_agent.updates == serial.updates == 40
    assert same_state(split_agent.state_dict(), serial.state_dict())  # weights, targets, average, optimizers
    split.close()  # a second close does nothing


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def pretraining_loop(work, cache_dir, split: bool, **kw):
    """The smoke loop (whose preset does not split its updates) pretraining on two processes or one, not
    from a cache."""
    loop = build_loop(smoke_config(), work, ImmediateResetGate(), cache_dir=cache_dir, **kw)
    loop.pretrained_cache = None
    loop.settings = replace(loop.settings, pretrain_steps=UPDATES, split_updates=split)
    return loop


def test_a_loop_pretrains_the_same_policy_on_two_processes(tmp_path, cache_dir) -> None:
    runs = []
    for split in (False, True):
        loop = pretraining_loop(tmp_path / str(split), cache_dir, split)
        runs.append((loop.pretrain(), loop._agent_state()))  # as the pretrained cache saves it
        loop._end_split(failed=False)
    (serial, serial_state), (split, split_state) = runs
    assert (serial.processes, split.processes) == (1, 2)
    assert serial.updates == split.updates == UPDATES and serial.losses == split.losses
    assert same_state(serial_state, split_state)
    assert multiprocessing.active_children() == []


def outcome(event: EpisodeEnded | Evaluated) -> tuple:
    """What a run's episode or evaluation came to, less its wall time."""
    if isinstance(event, Evaluated):
        return event.episode, event.success_rate, event.path_length, [asdict(t) for t in event.tasks]
    return (event.episode, event.commanded_goal, event.end_state, event.ret, event.steps, event.updates,
            list(event.density))


def test_a_split_run_is_the_serial_run_and_resumes_as_it(tmp_path, cache_dir) -> None:
    """A whole smoke run with more practice updates than its preset's, checkpointed midway, on one process
    and on two: the same episodes, evaluation and final weights; and resumed from the split run's midway
    checkpoint (whose optimizer moments the helper made), on one process and on two, the same again."""
    def run(work, split: bool, episodes: int = 4, resume=None):
        loop = build_loop(smoke_config(episodes=episodes, checkpoint_every=2), work, ImmediateResetGate(),
                          cache_dir=cache_dir, resume_from=resume)
        loop.pretrained_cache = None
        loop.settings = replace(loop.settings, pretrain_steps=UPDATES, updates_per_step=1.0, split_updates=split)
        events = list(loop.run())
        return loop, [e for e in events if isinstance(e, (EpisodeEnded, Evaluated))]

    serial, serial_events = run(tmp_path / "serial", False)
    split, split_events = run(tmp_path / "split", True)
    assert [outcome(e) for e in split_events] == [outcome(e) for e in serial_events]
    assert same_state(split.agent.state_dict(), serial.agent.state_dict())
    midway = tmp_path / "split" / "checkpoints" / "ep_000002"
    resumed = [run(tmp_path / f"resumed-{split}", split, resume=midway) for split in (False, True)]
    assert [outcome(e) for e in resumed[0][1]] == [outcome(e) for e in resumed[1][1]]
    assert same_state(resumed[0][0].agent.state_dict(), resumed[1][0].agent.state_dict())
    assert multiprocessing.active_children() == []


def test_a_helper_that_dies_is_an_error_not_a_hang() -> None:
    g = torch.Generator().manual_seed(2)
    agent = IQL(OBS, ACT, IQLConfig(actor_hidden=(16,), critic_hidden=(16,)))
    split = SplitUpdate(agent, batch(g))
    split.update(batch(g))
    os.kill(split.helper_pid, signal.SIGKILL)
    start = time.monotonic()
    with pytest.raises(HelperGone, match="helper process"):
        split.update(batch(g))
    assert time.monotonic() - start < 10
    split.abort()


def test_a_stopped_pretraining_leaves_no_helper(tmp_path, cache_dir) -> None:
    class Stop(Exception):
        pass

    def progress(stage: str, done: int, total: int) -> None:
        if stage == "pretrain" and done >= total // 4:
            raise Stop  # how a worker stops a run: its progress callback raises

    loop = pretraining_loop(tmp_path, cache_dir, True, on_progress=progress)
    with pytest.raises(Stop):
        loop.pretrain()
    assert loop._split is None and multiprocessing.active_children() == []


def test_a_learner_whose_update_does_not_split_is_refused() -> None:
    g = torch.Generator().manual_seed(3)
    with pytest.raises(ValueError, match="does not split"):
        SplitUpdate(AWAC(OBS, ACT), batch(g))
