"""The low-level learners: AWAC (critic learns, weights cannot overflow, paper sizes, checkpoints) and BC."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from core.agents import AWAC, BC, AWACConfig, BCConfig, agent_from_state_dict
from core.agents.awac import advantage_weights

OBS, ACT = 6, 3


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


TINY = AWACConfig(actor_hidden=(32, 32), critic_hidden=(32, 32))


def fixed_batch(n: int = 256, seed: int = 0, reward_scale: float = 1.0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, OBS, generator=g)
    return {
        "obs": obs,
        "action": torch.rand(n, ACT, generator=g) * 2 - 1,
        "reward": reward_scale * -obs[:, :2].norm(dim=1),  # a smooth function of the state
        "next_obs": obs + 0.1 * torch.randn(n, OBS, generator=g),
        "done": (torch.rand(n, generator=g) < 0.1).float(),
    }


def td_loss(agent: AWAC, batch: dict[str, torch.Tensor]) -> float:
    torch.manual_seed(123)  # same next-action noise for every evaluation
    with torch.no_grad():
        return agent.critic_loss(batch)[0].item()


def test_one_update_lowers_the_critic_loss() -> None:
    torch.manual_seed(0)
    agent, batch = AWAC(OBS, ACT, TINY), fixed_batch()
    before = td_loss(agent, batch)
    agent.update(batch)
    assert td_loss(agent, batch) < before


def test_repeated_updates_fit_the_td_target() -> None:
    torch.manual_seed(0)
    agent, batch = AWAC(OBS, ACT, AWACConfig(actor_hidden=(32, 32), critic_hidden=(64, 64), critic_lr=1e-3)), fixed_batch()
    first = td_loss(agent, batch)
    losses = [agent.update(batch)["critic_loss"] for _ in range(300)]
    assert all(np.isfinite(losses))
    assert td_loss(agent, batch) < 0.2 * first, (first, losses[-5:])


def test_critic_target_discounts_by_the_transition_horizon() -> None:
    """An n-step transition (core.replay.n_step_returns) bootstraps with γ^h; a batch without
    horizons, or with every horizon 1, is the one-step target."""
    torch.manual_seed(0)
    agent, batch = AWAC(OBS, ACT, TINY), fixed_batch(64)
    horizon = torch.randint(1, 11, (64,), generator=torch.Generator().manual_seed(1)).float()

    def loss(b: dict[str, torch.Tensor]) -> torch.Tensor:
        agent.reseed(5)  # the same sampled next actions every time
        with torch.no_grad():
            return agent.critic_loss(b)[0]

    agent.reseed(5)
    with torch.no_grad():
        next_action = agent.actor.sample(batch["next_obs"], agent.generator)
        next_q = agent.critic_target(batch["next_obs"], next_action).min(0).values
        q = agent.critic(batch["obs"], batch["action"])
    y = batch["reward"] + TINY.gamma ** horizon * (1 - batch["done"]) * next_q
    assert torch.allclose(loss({**batch, "horizon": horizon}), ((q - y) ** 2).mean(1).sum())
    assert torch.allclose(loss(batch), loss({**batch, "horizon": torch.ones(64)}))
    assert not torch.allclose(loss(batch), loss({**batch, "horizon": horizon}))


def test_paper_defaults_have_the_appendix_sizes() -> None:
    c = AWACConfig()
    assert (c.actor_hidden, c.critic_hidden, c.n_critics) == ((256, 256), (512, 512), 2)
    assert (c.actor_lr, c.critic_lr, c.gamma, c.tau, c.beta, c.reward_scale, c.std_min) == \
        (3e-4, 3e-4, 0.99, 5e-3, 30.0, 1.0, 1e-5)
    agent = AWAC(63, 9)
    linears = [m for m in agent.actor.mean_net if isinstance(m, torch.nn.Linear)]
    assert [tuple(m.weight.shape) for m in linears] == [(256, 63), (256, 256), (9, 256)]
    assert [tuple(layer.weight.shape) for layer in agent.critic.layers] == [(2, 72, 512), (2, 512, 512), (2, 512, 1)]
    assert agent.actor_optim.param_groups[0]["weight_decay"] == 1e-4
    assert agent.critic_optim.param_groups[0]["weight_decay"] == 0.0
    for t, s in zip(agent.critic_target.parameters(), agent.critic.parameters()):
        assert torch.equal(t, s) and not t.requires_grad
    assert BCConfig().hidden == (256, 256)


def test_the_two_critics_are_independent_networks() -> None:
    torch.manual_seed(0)
    agent = AWAC(OBS, ACT, TINY)
    batch = fixed_batch(8)
    q = agent.critic(batch["obs"], batch["action"])
    assert q.shape == (2, 8) and not torch.allclose(q[0], q[1])


def test_advantage_weights_do_not_overflow() -> None:
    adv = torch.tensor([1e30, 1e6, 0.0, -1e6, -1e30])
    assert torch.isinf(torch.exp(adv / 30)).any()  # the naive weight would
    w = advantage_weights(adv, beta=30.0)
    assert torch.isfinite(w).all()
    assert w.sum().item() == pytest.approx(len(adv))
    assert int(w.argmax()) == 0 and w[-1] == 0


def test_update_stays_finite_with_huge_rewards() -> None:
    torch.manual_seed(0)
    agent = AWAC(OBS, ACT, TINY)
    stats = [agent.update(fixed_batch(reward_scale=1e6, seed=s)) for s in range(5)]
    assert all(np.isfinite(v) for st in stats for v in st.values())


def test_act_is_bounded_for_single_and_batched_obs() -> None:
    torch.manual_seed(0)
    agent = AWAC(OBS, ACT, TINY)
    single = agent.act(np.zeros(OBS), deterministic=True)
    batch = agent.act(np.random.default_rng(0).normal(size=(50, OBS)) * 100, deterministic=False)
    assert single.shape == (ACT,) and batch.shape == (50, ACT) and batch.dtype == np.float32
    assert np.abs(batch).max() <= 1.0
    np.testing.assert_array_equal(single, agent.act(np.zeros(OBS), deterministic=True))
    with pytest.raises(ValueError, match="obs_dim=6"):
        agent.act(np.zeros(OBS + 1), deterministic=True)


def test_checkpoint_roundtrip_resumes_training_exactly(tmp_path) -> None:
    torch.manual_seed(0)
    agent, batch = AWAC(OBS, ACT, TINY), fixed_batch()
    for _ in range(3):
        agent.update(batch)
    torch.save(agent.state_dict(), tmp_path / "agent.pt")
    restored = agent_from_state_dict(torch.load(tmp_path / "agent.pt", weights_only=False))
    assert isinstance(restored, AWAC) and restored.updates == 3
    torch.manual_seed(7)
    a = agent.update(batch)
    torch.manual_seed(7)
    b = restored.update(batch)
    assert a == b  # same weights, targets and Adam moments give the same step
    for p, q in zip(agent.critic_target.parameters(), restored.critic_target.parameters()):
        assert torch.equal(p, q)
    with pytest.raises(ValueError, match="kind"):
        BC(OBS, ACT).load_state_dict(agent.state_dict())


def test_actor_ema_acts_with_the_weight_average_and_keeps_it_in_checkpoints() -> None:
    """actor_ema = d: after each update the acting weights move (1 − d) of the way to the actor's, the
    actor itself trains as without it, and a reloaded agent acts with the same average."""
    torch.manual_seed(0)
    agent, batch = AWAC(OBS, ACT, replace(TINY, actor_ema=0.9)), fixed_batch()
    torch.manual_seed(0)
    plain = AWAC(OBS, ACT, TINY)
    obs = np.asarray(batch["obs"][:8])
    assert np.array_equal(agent.act(obs, deterministic=True), plain.act(obs, deterministic=True))  # same start
    before = [p.clone() for p in agent.acting_actor.parameters()]
    torch.manual_seed(1)
    agent.update(batch)
    torch.manual_seed(1)
    plain.update(batch)
    pairs = zip(before, agent.acting_actor.parameters(), agent.actor.parameters(), plain.actor.parameters())
    for b, avg, new, ref in pairs:
        assert torch.allclose(avg, 0.9 * b + 0.1 * new, atol=1e-6) and torch.equal(new, ref)
    assert not np.allclose(agent.act(obs, deterministic=True), plain.act(obs, deterministic=True))
    clone = agent_from_state_dict(agent.state_dict())
    assert np.array_equal(clone.act(obs, deterministic=True), agent.act(obs, deterministic=True))
    with pytest.raises(ValueError, match="actor_ema"):
        AWACConfig(actor_ema=1.0)


def test_invalid_config_names_the_field() -> None:
    with pytest.raises(ValueError, match="beta"):
        AWACConfig(beta=0)
    with pytest.raises(ValueError, match="std_min"):
        BCConfig(std_min=2.0)


def goal_batch(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """obs = concat(state, one-hot of 2 goals); the expert's action is +0.5·state for goal 0 and
    -0.5·state for goal 1, so a policy that ignores the goal cannot fit it."""
    state = rng.uniform(-1, 1, (n, ACT)).astype(np.float32)
    goal = rng.integers(0, 2, n)
    obs = np.concatenate([state, np.eye(2, dtype=np.float32)[goal]], axis=1)
    return obs, (np.where(goal[:, None] == 0, 0.5, -0.5) * state).astype(np.float32)


def test_bc_fits_a_goal_conditioned_mapping() -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    agent = BC(ACT + 2, ACT, BCConfig(hidden=(64, 64), lr=3e-3))
    for _ in range(400):
        obs, action = goal_batch(256, rng)
        agent.update({"obs": torch.from_numpy(obs), "action": torch.from_numpy(action)})
    obs, action = goal_batch(500, rng)
    mse = float(np.mean((agent.act(obs, deterministic=True) - action) ** 2))
    swapped = obs.copy()
    swapped[:, ACT:] = swapped[:, ACT:][:, ::-1]
    mse_wrong_goal = float(np.mean((agent.act(swapped, deterministic=True) - action) ** 2))
    assert mse < 0.005, mse
    assert mse_wrong_goal > 10 * mse  # it uses the goal


@pytest.mark.parametrize("kind", ["awac", "bc"])
def test_input_normalization_is_applied_and_kept_in_checkpoints(kind: str) -> None:
    """Features of very different scales reach the networks standardized, and a reloaded agent acts
    exactly as the saved one (the statistics travel in the state_dict)."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    obs = (rng.standard_normal((500, OBS)) * [100.0, 0.05, 1.0, 5.0, 0.1, 1.0] + [3.0, -1.0, 0.0, 50.0, 0.0, 2.0])
    agent = AWAC(OBS, ACT, TINY) if kind == "awac" else BC(OBS, ACT, BCConfig(hidden=(32, 32)))
    agent.set_obs_normalization(obs)
    z = agent.actor.normalizer(torch.as_tensor(obs, dtype=torch.float32))
    assert torch.allclose(z.mean(0), torch.zeros(OBS), atol=1e-3) and torch.allclose(z.std(0), torch.ones(OBS), atol=1e-3)
    acts = agent.act(obs[:8], deterministic=True)
    clone = agent_from_state_dict(agent.state_dict())
    assert np.array_equal(clone.act(obs[:8], deterministic=True), acts)
    if kind == "awac":
        assert torch.equal(clone.critic.normalizer.std, agent.actor.normalizer.std)
        assert torch.equal(clone.critic_target.normalizer.mean, agent.actor.normalizer.mean)


def test_the_actor_follows_the_demonstrated_action_with_the_higher_advantage():
    """Two demonstrated actions in every state: +0.5 ends the task (reward 0, terminal), −0.5 costs −1 and
    stays. BC's likelihood puts the mean between them; AWAC's advantage weights pull it to the action
    that succeeds — the actor's half of AWAC, which the critic's TD loss does not show."""
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(128, OBS, generator=g)
    good, bad = torch.full((128, ACT), 0.5), torch.full((128, ACT), -0.5)
    batch = {"obs": obs.repeat(2, 1), "action": torch.cat([good, bad]),
             "reward": torch.cat([torch.zeros(128), -torch.ones(128)]), "next_obs": obs.repeat(2, 1),
             "done": torch.cat([torch.ones(128), torch.zeros(128)])}
    torch.manual_seed(0)
    awac, bc = AWAC(OBS, ACT, replace(TINY, beta=0.1)), BC(OBS, ACT, BCConfig(hidden=(32, 32)))
    x = obs.numpy()
    start = awac.act(x, deterministic=True).mean()
    for _ in range(400):
        awac.update(batch)
        bc.update(batch)
    awac_mean, bc_mean = awac.act(x, deterministic=True).mean(), bc.act(x, deterministic=True).mean()
    assert abs(start) < 0.2 and abs(bc_mean) < 0.1  # BC averages the two modes
    assert awac_mean > 0.35, (start, awac_mean, bc_mean)  # AWAC moves to the successful action
