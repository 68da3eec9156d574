"""The fine-tuning learners beside AWAC: IQL (expectile value, Q toward r + γV, advantage-weighted actor)
and SAC (AWAC offline, SAC online on LayerNorm critics with a learned temperature), the half-and-half
batch they fine-tune on, and checkpoints of each."""
from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest
import torch

from core.agents import IQL, SAC, AWAC, AWACConfig, IQLConfig, SACConfig, agent_from_state_dict, make_learner
from core.agents.iql import expectile_loss
from core.agents.networks import EnsembleQ
from core.replay import ReplayBuffer
from tests.test_agents import ACT, OBS, fixed_batch

pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py

SMALL = dict(actor_hidden=(32, 32), critic_hidden=(32, 32))


def two_action_batch() -> dict[str, torch.Tensor]:
    """Every state shows two actions: +0.5 ends the task (reward 0, terminal), −0.5 costs −1 and stays."""
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(128, OBS, generator=g)
    good, bad = torch.full((128, ACT), 0.5), torch.full((128, ACT), -0.5)
    return {"obs": obs.repeat(2, 1), "action": torch.cat([good, bad]),
            "reward": torch.cat([torch.zeros(128), -torch.ones(128)]), "next_obs": obs.repeat(2, 1),
            "done": torch.cat([torch.ones(128), torch.zeros(128)])}


def test_the_expectile_loss_is_minimised_at_the_expectile() -> None:
    """τ = 0.5 gives the mean; a larger τ a value above it, toward the maximum, which is how IQL's V
    estimates the best in-data action without ever querying another one."""
    x = torch.tensor([0.0, 0.0, 0.0, 10.0])
    grid = torch.linspace(-1, 11, 1201)
    def argmin(tau: float) -> float:
        return float(grid[torch.stack([expectile_loss(x - v, tau) for v in grid]).argmin()])
    assert argmin(0.5) == pytest.approx(2.5, abs=0.02)
    assert argmin(0.7) > 4.0 and argmin(0.9) > argmin(0.7) and argmin(0.99) > 9.0
    # the asymmetric weights: a target above V costs τ u², below it (1 − τ) u²
    assert expectile_loss(torch.tensor([2.0]), 0.9).item() == pytest.approx(0.9 * 4)
    assert expectile_loss(torch.tensor([-2.0]), 0.9).item() == pytest.approx(0.1 * 4)


def test_iql_updates_fit_its_value_and_critic() -> None:
    torch.manual_seed(0)
    agent, batch = IQL(OBS, ACT, IQLConfig(**SMALL, critic_lr=1e-3, value_lr=1e-3)), fixed_batch()
    first = agent.update(batch)
    for _ in range(300):
        last = agent.update(batch)
    assert all(np.isfinite(list(last.values())))
    assert last["critic_loss"] < 0.2 * first["critic_loss"] and last["value_loss"] < 0.2 * first["value_loss"]


def test_iql_actor_follows_the_action_with_the_higher_advantage() -> None:
    torch.manual_seed(0)
    agent, batch = IQL(OBS, ACT, IQLConfig(**SMALL, reward_scale=1.0, temperature=3.0)), two_action_batch()
    x = batch["obs"][:128].numpy()
    start = agent.act(x, deterministic=True).mean()
    for _ in range(400):
        agent.update(batch)
    assert abs(start) < 0.2 and agent.act(x, deterministic=True).mean() > 0.35


def test_iql_online_temperature_sets_beta_in_practice_updates_only() -> None:
    """With `online_temperature`, an offline update (pretraining, the offline control) is the default's
    and a practice update is the one an agent with that β as its `temperature` makes."""
    batch = fixed_batch()
    def after(config: IQLConfig, online: bool) -> dict[str, float]:
        torch.manual_seed(0)
        return IQL(OBS, ACT, config).update(batch, online=online)
    tuned = IQLConfig(**SMALL, online_temperature=10.0)
    assert after(tuned, online=False) == after(IQLConfig(**SMALL), online=False)
    assert after(tuned, online=True) == after(IQLConfig(**SMALL, temperature=10.0), online=True)
    assert after(tuned, online=True)["actor_loss"] != after(IQLConfig(**SMALL), online=True)["actor_loss"]
    with pytest.raises(ValueError, match="online_temperature"):
        IQLConfig(online_temperature=0.0)


def test_iqls_anchor_holds_the_practice_actor_near_the_policy_it_started_from() -> None:
    """With `anchor_weight` a practice update also pulls the actor toward a frozen copy of the acting
    policy taken at the first practice update, so data that now favours another action (the two-action
    batch with its rewards swapped) moves the actor less; offline updates never take or use the anchor."""
    drift = {}
    for weight in (0.0, 1.0):
        torch.manual_seed(0)
        agent, batch = IQL(OBS, ACT, IQLConfig(**SMALL, reward_scale=1.0, temperature=3.0,
                                                anchor_weight=weight)), two_action_batch()
        for _ in range(400):  # offline: the actor learns the better action, +0.5
            agent.update(batch)
        assert agent.anchor is None
        x = batch["obs"][:128]
        with torch.no_grad():
            before = agent.actor.mode(x)
        swapped = {**batch, "reward": batch["reward"].flip(0), "done": batch["done"].flip(0)}
        stats = agent.update(swapped, online=True)
        assert ("anchor_kl" in stats) is (weight > 0)
        if weight:
            assert "anchor" in agent.state_dict()
            with torch.no_grad():  # the copy was taken before the update's step
                assert torch.equal(agent.anchor(x).loc, before)
        for _ in range(300):
            agent.update(swapped, online=True)
        with torch.no_grad():
            drift[weight] = (agent.actor.mode(x) - before).abs().mean().item()
    # λ = 1: about halfway between the anchor and where the advantages lead (measured: 0.35 against 0.71)
    assert drift[0.0] > 0.5 and 0.3 < drift[1.0] / drift[0.0] < 0.7, drift
    assert (IQL(OBS, ACT, IQLConfig(**SMALL, anchor_weight=1.0)).update(fixed_batch(), online=False).keys()
            == IQL(OBS, ACT, IQLConfig(**SMALL)).update(fixed_batch(), online=False).keys())
    with pytest.raises(ValueError, match="anchor_weight"):
        IQLConfig(anchor_weight=-1.0)


def test_sac_pretrains_with_awacs_update() -> None:
    """Offline, SAC is AWAC (same weights after the same steps, LayerNorm off to compare the networks)."""
    torch.manual_seed(0)
    sac = SAC(OBS, ACT, SACConfig(**SMALL, critic_layer_norm=False))
    torch.manual_seed(0)
    awac = AWAC(OBS, ACT, AWACConfig(**SMALL))
    batch = fixed_batch()
    for _ in range(3):
        assert sac.update(batch) == awac.update(batch)
    for p, q in zip(sac.actor.parameters(), awac.actor.parameters()):
        assert torch.equal(p, q)


def test_sac_online_actor_climbs_the_critic_and_the_temperature_tracks_the_entropy() -> None:
    """Online, the actor moves toward the action the (trained) critic prefers, with a critic-to-actor
    ratio of 2, and α rises while the policy's entropy is below the target, falls while above."""
    torch.manual_seed(0)
    agent, batch = SAC(OBS, ACT, SACConfig(**SMALL, beta=0.1, actor_lr=1e-3)), two_action_batch()
    for _ in range(300):  # offline: the critic learns that +0.5 is worth more than −0.5
        agent.update(batch)
    x = batch["obs"][:128]
    with torch.no_grad():
        agent.actor.mean_net[-1].bias.fill_(-1.0)  # start the actor near the bad action
        start = agent.actor.mode(x).mean().item()
        agent.actor.log_std.fill_(np.log(1e-3))  # σ far below the target entropy's
    alpha0 = agent.log_alpha.exp().item()
    for _ in range(200):
        stats = agent.update(batch, online=True)
    with torch.no_grad():
        end = agent.actor.mode(x).mean().item()
    assert agent.online_updates == 200 and agent.updates == 500 and "critic_loss" in stats
    assert start < -0.3 and end > start + 0.3, (start, end)
    assert agent.log_alpha.exp().item() > alpha0
    with torch.no_grad():
        agent.actor.log_std.fill_(0.0)  # σ = 1: entropy above the target
    alpha1 = agent.log_alpha.exp().item()
    for _ in range(200):  # (Adam's moments first forget the 100 steps up)
        agent.update(batch, online=True)
    assert agent.log_alpha.exp().item() < alpha1


def test_sacs_bc_term_holds_the_actor_near_the_data_when_the_critic_misleads() -> None:
    """With `bc_weight` the online actor also fits AWAC's weighted likelihood of the batch's actions, so
    a critic whose action gradient points away from the data (here: perturbed at random) moves it less."""
    drift = {}
    for bc_weight in (0.0, 10.0):
        torch.manual_seed(0)
        agent, batch = SAC(OBS, ACT, SACConfig(**SMALL, beta=0.1, actor_lr=1e-3, bc_weight=bc_weight)), two_action_batch()
        for _ in range(300):  # offline: the actor learns the better action, +0.5
            agent.update(batch)
        x = batch["obs"][:128]
        with torch.no_grad():
            assert agent.actor.mode(x).mean().item() == pytest.approx(0.5, abs=0.05)
            for p in agent.critic.parameters():
                p.add_(torch.randn_like(p) * 0.5)
        for _ in range(101):  # the last an actor step (one every actor_every = 2)
            stats = agent.update(batch, online=True)
        assert ("bc_loss" in stats) is (bc_weight > 0)
        with torch.no_grad():
            drift[bc_weight] = (agent.actor.mode(x) - 0.5).abs().mean().item()
    assert drift[10.0] < 0.5 * drift[0.0], drift
    with pytest.raises(ValueError, match="bc_weight"):
        SACConfig(bc_weight=-1.0)


def test_layer_norm_bounds_the_critic_far_from_the_data() -> None:
    """With LayerNorm every hidden feature is normalized, so Q stays bounded for inputs a million times
    the data's scale; the plain MLP's Q grows with the input."""
    torch.manual_seed(0)
    obs, action = torch.randn(64, OBS), torch.rand(64, ACT)
    for layer_norm, bounded in ((True, True), (False, False)):
        q = EnsembleQ(OBS, ACT, (32, 32), 2, layer_norm=layer_norm)
        far = q(obs * 1e6, action).abs().max().item()
        assert (far < 100.0) is bounded, (layer_norm, far)
    assert len(list(EnsembleQ(OBS, ACT, (32, 32), 2, layer_norm=True).norms)) == 2  # one per hidden layer


@pytest.mark.parametrize("kind", ["iql", "iql-anchor", "sac"])
def test_checkpoint_roundtrip_resumes_training_exactly(kind: str) -> None:
    config = {"iql": IQLConfig(**SMALL, actor_ema=0.9), "iql-anchor": IQLConfig(**SMALL, actor_ema=0.9, anchor_weight=1.0),
              "sac": SACConfig(**SMALL, actor_ema=0.9)}[kind]
    kind = kind.split("-")[0]
    torch.manual_seed(0)
    agent, batch = make_learner(kind, OBS, ACT, config), fixed_batch()
    for i in range(5):
        agent.update(batch, online=i >= 2)
    saved = io.BytesIO()  # through a file, as checkpoints are (a live state_dict shares Adam's moments)
    torch.save(agent.state_dict(), saved)
    restored = agent_from_state_dict(torch.load(io.BytesIO(saved.getvalue()), weights_only=False))
    assert type(restored) is type(agent) and restored.updates == 5
    for _ in range(3):
        assert agent.update(batch, online=True) == restored.update(batch, online=True)
    obs = batch["obs"][:8].numpy()
    assert np.array_equal(agent.act(obs, deterministic=True), restored.act(obs, deterministic=True))
    with pytest.raises(ValueError, match="kind"):
        AWAC(OBS, ACT, AWACConfig(**SMALL)).load_state_dict(agent.state_dict())
    with pytest.raises(ValueError, match="takes a"):
        make_learner(kind, OBS, ACT, AWACConfig(**SMALL))


def test_invalid_learner_configs_name_the_field() -> None:
    with pytest.raises(ValueError, match="expectile"):
        IQLConfig(expectile=1.0)
    with pytest.raises(ValueError, match="actor_every"):
        SACConfig(actor_every=0)
    with pytest.raises(ValueError, match="reward_scale"):
        replace(IQLConfig(), reward_scale=0.0)


def test_half_of_a_batch_comes_from_the_demonstrations() -> None:
    """RLPD's symmetric sampling: demo_fraction f draws round(f·B) rows from the demos and the rest from
    practice, whatever their sizes; with one kind only the batch is uniform; the flags survive save/load."""
    buffer, rng = ReplayBuffer(2, 1, capacity=2_000), np.random.default_rng(0)
    demos = np.zeros((1_000, 2), np.float32)
    buffer.add(demos, np.zeros((1_000, 1)), np.zeros(1_000), demos, np.zeros(1_000), offline=True)
    assert (buffer.sample(64, rng, demo_fraction=0.5)["obs"] == 0).all()  # no practice yet: the demos
    practice = np.ones((10, 2), np.float32)
    buffer.add(practice, np.zeros((10, 1)), np.zeros(10), practice, np.zeros(10))
    batch = buffer.sample(256, rng, demo_fraction=0.5)
    assert int((batch["obs"][:, 0] == 1).sum()) == 128
    assert 0 < int((buffer.sample(256, rng)["obs"][:, 0] == 1).sum()) < 20  # uniform: ~1 %
    with pytest.raises(ValueError, match="demo_fraction"):
        buffer.sample(8, rng, demo_fraction=1.5)


def test_demo_flags_survive_save_and_load(tmp_path) -> None:
    buffer, rng = ReplayBuffer(2, 1, capacity=100), np.random.default_rng(0)
    buffer.add(np.zeros((30, 2)), np.zeros((30, 1)), np.zeros(30), np.zeros((30, 2)), np.zeros(30), offline=True)
    buffer.add(np.ones((5, 2)), np.zeros((5, 1)), np.zeros(5), np.ones((5, 2)), np.zeros(5))
    other = ReplayBuffer(2, 1, capacity=100)
    other.load(buffer.save(tmp_path / "r.npz"))
    assert other.offline[:35].tolist() == [True] * 30 + [False] * 5
    assert int((other.sample(100, rng, demo_fraction=0.25)["obs"][:, 0] == 0).sum()) == 25
