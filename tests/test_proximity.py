"""The learners' hand-to-handle features (core.agents.networks.HandleProximity): what they compute, where
the kitchen's observation holds the hand and the handles, and checkpoints of agents that use them."""
from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from core.agents import BC, AWACConfig, BCConfig, IQLConfig, SACConfig, agent_from_state_dict, make_learner
from core.agents.networks import HandleProximity, Proximity
from sim.env import make_env

pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py

# A toy observation: hand xyz, two handles' xyz, then a goal bit.
HAND_HANDLES = tuple(range(9))
OBS, ACT = 10, 3
SMALL = dict(actor_hidden=(32, 32), critic_hidden=(32, 32), proximity_scale=0.04)


def test_the_features_are_the_scaled_hand_to_handle_vector() -> None:
    features = HandleProximity(Proximity(HAND_HANDLES, 0.04))
    obs = torch.tensor([[0.1, 0.2, 0.3, 0.14, 0.2, 0.22, 0.1, 0.9, 0.3, 1.0]])
    expected = np.tanh(np.array([0.04, 0.0, -0.08, 0.0, 0.7, 0.0]) / 0.04)
    assert np.allclose(features(obs)[0].numpy(), expected, atol=1e-6)
    # near a handle the features resolve centimetres; far from it they saturate
    assert expected[0] == pytest.approx(np.tanh(1.0)) and expected[4] > 0.999


def test_the_kitchen_observation_holds_the_hand_and_each_handle_where_hand_handles_says() -> None:
    env = make_env("slider,cabinet,knob", seed=0)
    ts, state, data = env.task_space, env.state, env.data
    indices = ts.hand_handles
    assert len(indices) == 3 + 3 * ts.k
    assert np.allclose(state[list(indices[:3])], data.site_xpos[env.scene.ee_site])
    for i, site in enumerate(env.scene.handle_sites):
        assert np.allclose(state[list(indices[3 + 3 * i: 6 + 3 * i])], data.site_xpos[site])


@pytest.mark.parametrize("kind", ["awac", "iql", "sac", "bc"])
def test_agents_with_the_features_widen_their_input_and_keep_it_in_checkpoints(kind: str) -> None:
    torch.manual_seed(0)
    if kind == "bc":
        agent = BC(OBS, ACT, BCConfig(hidden=(32, 32), proximity_scale=0.04), hand_handles=HAND_HANDLES)
    else:
        config = {"awac": AWACConfig, "iql": IQLConfig, "sac": SACConfig}[kind](**SMALL)
        agent = make_learner(kind, OBS, ACT, config, hand_handles=HAND_HANDLES)
    assert agent.actor.mean_net[0].in_features == OBS + 6
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(64, OBS, generator=g) * 0.1
    batch = {"obs": obs, "action": torch.rand(64, ACT, generator=g) * 2 - 1, "reward": -obs[:, 0].abs(),
             "next_obs": obs, "done": torch.zeros(64)}
    for _ in range(3):
        agent.update(batch)
    saved = io.BytesIO()
    torch.save(agent.state_dict(), saved)
    restored = agent_from_state_dict(torch.load(io.BytesIO(saved.getvalue()), weights_only=False))
    x = obs[:8].numpy()
    assert np.array_equal(agent.act(x, deterministic=True), restored.act(x, deterministic=True))


def test_a_scale_without_indices_or_outside_the_observation_names_what_is_wrong() -> None:
    with pytest.raises(ValueError, match="hand_handles"):
        make_learner("awac", OBS, ACT, AWACConfig(**SMALL))
    with pytest.raises(ValueError, match="outside the observation"):
        make_learner("awac", OBS, ACT, AWACConfig(**SMALL), hand_handles=(0, 1, 2, 8, 9, 10))
    with pytest.raises(ValueError, match="proximity_scale"):
        AWACConfig(proximity_scale=-1.0)
    # off (scale 0): the indices are ignored and the input is the observation alone
    agent = make_learner("awac", OBS, ACT, AWACConfig(actor_hidden=(32,), critic_hidden=(32,)),
                         hand_handles=HAND_HANDLES)
    assert agent.actor.mean_net[0].in_features == OBS
