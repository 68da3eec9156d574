"""Reset policies: the fixed schedule and resets on demand, on constructed histories and in a practice
run on the real kitchen (smoke preset), where every reset must carry the reason the loop's state gives."""
from __future__ import annotations

import numpy as np
import pytest

from app.assembly import build_loop
from core.checkpoint import latest_checkpoint
from core.config import RunConfig
from core.events import EpisodeEnded, ResetDue
from core.resets import FixedSchedule, OnDemand, ResetCall, make_reset_policy
from sim.layout import EE_POS
from sim.task_space import WORKSPACE, KitchenTaskSpace


def label(g: int) -> str:
    return f"state {g}"


def test_the_fixed_schedule_asks_every_n_episodes_without_a_reason():
    policy = FixedSchedule(3)
    assert [policy.due(n, 0, [1], "the hand left its workspace") for n in range(5)] == [None] * 3 + [ResetCall("scheduled: every 3 episodes")] * 2


def test_on_demand_asks_once_every_first_step_failed_k_times_in_a_row():
    policy = OnDemand(4, label, stuck_after=3, max_episodes_without_reset=100)
    for _ in range(3):
        policy.observe(0, 1, reached=False)
    for _ in range(2):
        policy.observe(0, 2, reached=False)
    assert policy.due(5, 0, [1, 2], None) is None  # 0 → 2 has failed only twice
    policy.observe(0, 2, reached=False)
    call = policy.due(6, 0, [1, 2], None)
    assert call.reason == "stuck in state 0: every first step from here (state 1; state 2) failed 3 times in a row"
    assert policy.due(6, 3, [1, 2], None) is None  # the streaks are per goal state
    policy.observe(0, 1, reached=True)  # a success ends that edge's streak
    assert policy.due(7, 0, [1, 2], None) is None
    policy.observe(0, 1, reached=False)
    policy.observe(0, 1, reached=False)
    policy.observe(0, 1, reached=False)
    assert policy.due(10, 0, [1, 2], None) is not None
    policy.reset_done()  # back home: every first step gets its tries again
    assert policy.due(0, 0, [1, 2], None) is None and not policy.streaks.any()
    assert policy.due(0, 0, [], None) is None  # no first step: the selector's NoReachableGoal speaks


def test_on_demand_cap_comes_first_then_the_scene_then_being_stuck():
    policy = OnDemand(2, label, stuck_after=1, max_episodes_without_reset=4)
    policy.observe(0, 1, reached=False)
    assert policy.due(4, 0, [1], "bad scene").reason == (
        "4 episodes since the last reset: the cap (max_episodes_without_reset 4)")
    assert policy.due(3, 0, [1], "bad scene").reason == "bad scene"
    assert policy.due(3, 0, [1], None).reason.startswith("stuck in state 0")


def test_on_demand_streaks_round_trip_and_bad_input_is_refused():
    policy = OnDemand(2, label)
    policy.observe(1, 0, reached=False)
    again = OnDemand(2, label)
    again.load_state_dict(policy.state_dict())
    assert again.streaks.tolist() == [[0, 0], [1, 0]]
    with pytest.raises(ValueError, match="streaks"):
        again.load_state_dict({"streaks": [[1]]})
    with pytest.raises(ValueError, match="stuck_after"):
        OnDemand(2, label, stuck_after=0)
    with pytest.raises(ValueError, match="unknown reset policy"):
        make_reset_policy("sometimes", 2, label, reset_every=1, stuck_after=1, max_episodes_without_reset=1)


def test_the_kitchen_task_space_names_what_a_human_must_look_at():
    ts = KitchenTaskSpace("slider,cabinet")
    home = ts.goal_observation(3)
    assert ts.scene_problem(home) is None
    hand_low = home.copy()
    hand_low[EE_POS.start + 2] = WORKSPACE[2, 0] - 0.01
    assert ts.scene_problem(hand_low).startswith("the hand left its workspace: z = ")
    broken = home.copy()
    broken[ts.theta.start + 1] = 1.45 * 1.6  # the cabinet door 0.75 rad past its stop: no joint goes there
    assert ts.scene_problem(broken).startswith("the scene cannot be labelled: cabinet at 2.320, outside")
    # A knob turned to its stop, well past "turned" (-0.88), is labelled: the robot can turn it back.
    three = KitchenTaskSpace("slider,cabinet,knob")
    at_stop = three.goal_observation(4)
    at_stop[three.theta.start + 2] = -1.566
    assert three.scene_problem(at_stop) is None and three.discretize(at_stop) == 4
    at_stop[three.theta.start + 2] = -1.8
    assert three.scene_problem(at_stop).startswith("the scene cannot be labelled: knob at -1.800, outside -1.658..")
    broken[0] = np.nan
    assert "non-finite" in ts.scene_problem(broken)


class InspectingGate:
    """Records, for every reset, the reason asked and what the loop's state says at that moment."""

    def __init__(self) -> None:
        self.loop = None
        self.seen: list[dict] = []

    def wait(self, request: ResetDue) -> bool:
        loop = self.loop
        state = loop.current_state
        self.seen.append({"reason": request.reason, "since": request.episodes_since_last,
                          "scene": loop.task_space.scene_problem(loop._obs["observation"]),
                          "stuck": all(loop.resets.streaks[state, j] >= 2 for j in loop.graph.successors(state))})
        return True


def test_on_demand_run_on_the_kitchen_gives_every_reset_its_reason_and_keeps_its_counts(tmp_path):
    config = RunConfig(elements=["slider"], episodes=10, preset="smoke", reset_policy="on_demand", stuck_after=2,
                       max_episodes_without_reset=3, graph_weights="learned")
    gate = InspectingGate()
    loop = gate.loop = build_loop(config, tmp_path, gate, cache_dir=tmp_path / "cache")
    events = list(loop.run())
    dues = [e for e in events if isinstance(e, ResetDue)]
    assert dues and len(dues) == len(gate.seen) == loop.human_resets
    for due, seen in zip(dues, gate.seen):
        assert due.reason == seen["reason"]
        if seen["since"] >= 3:
            assert due.reason.startswith("3 episodes since the last reset: the cap")
        elif seen["scene"]:
            assert due.reason == seen["scene"]
        else:
            assert seen["stuck"] and due.reason.startswith("stuck in slider ")
    assert any(seen["scene"] for seen in gate.seen)  # the untrained smoke policy's hand leaves its workspace
    # between resets the robot practises on: never more than the cap, never a reset without a reason
    assert max(d.episodes_since_last for d in dues) <= 3
    episodes = [e for e in events if isinstance(e, EpisodeEnded)]
    assert len(episodes) == 10
    # learned weights: every edge's p̂ is the posterior of the practice commands along it
    tasks = {(t["start"], t["goal"]): t for t in loop.practice_tasks()}
    for edge in loop.graph.edges():
        t = tasks.get((edge["source"], edge["target"]), {"commanded": 0, "reached": 0})
        alpha = 1 + min(edge["demo_count"], 4)
        assert edge["p_hat"] == pytest.approx((alpha + t["reached"]) / (alpha + 1 + t["commanded"]), abs=1e-6)
    # the checkpoint keeps the graph's counts and the streaks
    resumed = build_loop(config, tmp_path, gate, cache_dir=tmp_path / "cache",
                         resume_from=latest_checkpoint(tmp_path / "checkpoints"))
    assert resumed.graph.to_dict() == loop.graph.to_dict() and resumed.graph.weights == "learned"
    assert resumed.resets.streaks.tolist() == loop.resets.streaks.tolist()
