"""The practice loop end to end on the real kitchen (smoke preset): events, cadence of human
resets, files written by `dbap practice`, checkpoint and resume."""
from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from app.assembly import build_loop, pretrained_cache
from app.commands.cli import app
from core.checkpoint import CheckpointError, latest_checkpoint, load_agent
from core.config import RunConfig
from core.events import Checkpointed, EpisodeEnded, Evaluated, Finished, Pretrained, ResetDone, ResetDue
from core.practice import ImmediateResetGate
from core.presets import PRESETS


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def smoke_config(**kw) -> RunConfig:
    return RunConfig(**{"elements": ["slider"], "episodes": 5, "reset_every": 2, "preset": "smoke", **kw})


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, cache_dir):
    """One 5-episode smoke run with a reset every 2 episodes, shared by the tests below."""
    work = tmp_path_factory.mktemp("run")
    config = smoke_config()
    loop = build_loop(config, work, ImmediateResetGate(), cache_dir=cache_dir)
    return config, work, loop, list(loop.run())


def test_loop_yields_algorithm2_events_with_resets_every_n(finished_run):
    _, _, _, events = finished_run
    kinds = [type(e).__name__ for e in events]
    assert kinds[0] == "Pretrained" and kinds[-1] == "Finished"
    episodes = [e for e in events if isinstance(e, EpisodeEnded)]
    assert [e.episode for e in episodes] == [1, 2, 3, 4, 5]
    # a reset is requested after every 2nd episode, before the next one starts (not after the last)
    dues = [e for e in events if isinstance(e, ResetDue)]
    assert [d.episode for d in dues] == [2, 4] and all(d.episodes_since_last == 2 for d in dues)
    assert [e.human_resets for e in events if isinstance(e, ResetDone)] == [1, 2]
    assert episodes[-1].human_resets == 2
    # ρ counts the goal state reached at the end of every episode
    assert sum(episodes[-1].density) == 5
    assert episodes[-1].density[episodes[-1].end_state] >= 1
    evaluation = next(e for e in events if isinstance(e, Evaluated))
    assert len(evaluation.tasks) == 2  # 2^1 inverted-goal tasks
    assert all(t.goal == t.start ^ 1 for t in evaluation.tasks)
    summary = events[-1].summary
    assert summary["episodes"] == 5 and summary["human_resets"] == 2
    assert summary["env_steps"] == sum(e.steps for e in episodes)
    assert summary["practice_tasks"] == task_counts(episodes)


def task_counts(episodes: list[EpisodeEnded]) -> list[dict]:
    """What the summary's practice_tasks must hold, counted from the episode events themselves."""
    counts: dict[tuple[int, int], list[int]] = {}
    for e in episodes:
        c = counts.setdefault((e.start_state, e.commanded_goal), [0, 0])
        c[0] += 1
        c[1] += e.reached
    return [{"start": i, "goal": j, "commanded": c, "reached": r} for (i, j), (c, r) in sorted(counts.items())]


def test_checkpoint_restores_counters_density_and_policy(finished_run, cache_dir):
    config, work, loop, _ = finished_run
    checkpoint = latest_checkpoint(work / "checkpoints")
    assert checkpoint is not None and checkpoint.name == "ep_000005"
    resumed = build_loop(config.model_copy(update={"episodes": 7}), work, ImmediateResetGate(),
                         cache_dir=cache_dir, resume_from=checkpoint)
    assert resumed.episode == 5 and resumed.pretrained and resumed.human_resets == 2
    assert resumed.density.tolist() == loop.density.tolist()
    assert len(resumed.replay) == len(loop.replay)
    assert resumed.graph.to_dict() == loop.graph.to_dict()
    x = np.zeros(resumed.task_space.dim + resumed.task_space.goal_dim, np.float32)
    assert np.allclose(resumed.agent.act(x, deterministic=True), loop.agent.act(x, deterministic=True))
    before = [e for e in finished_run[3] if isinstance(e, EpisodeEnded)]
    more = list(resumed.run())
    assert not any(isinstance(e, Pretrained) for e in more)  # no second pretraining after a resume
    # episode 5 came after the 2nd reset; episode 6 completes the next pair, so a 3rd reset precedes 7
    assert [e.episode for e in more if isinstance(e, EpisodeEnded)] == [6, 7]
    assert more[-1].summary["episodes"] == 7 and more[-1].summary["human_resets"] == 3
    # the per-task practice counts carry over the resume and go on counting
    assert more[-1].summary["practice_tasks"] == task_counts(before + [e for e in more if isinstance(e, EpisodeEnded)])


def test_corrupt_checkpoint_is_a_clear_error(finished_run, cache_dir, tmp_path):
    config, work, _, _ = finished_run
    broken = tmp_path / "ep_broken"
    shutil.copytree(latest_checkpoint(work / "checkpoints"), broken)
    (broken / "agent.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot restore"):
        build_loop(config, tmp_path, ImmediateResetGate(), cache_dir=cache_dir, resume_from=broken)


class RefusingGate:
    def wait(self, request) -> bool:
        return False


def test_a_refused_reset_ends_the_run(tmp_path, cache_dir):
    loop = build_loop(smoke_config(episodes=6), tmp_path, RefusingGate(), cache_dir=cache_dir)
    events = list(loop.run())
    assert max(e.episode for e in events if isinstance(e, EpisodeEnded)) == 2
    assert not any(isinstance(e, ResetDone) for e in events)
    assert isinstance(events[-1], Finished)


def test_dbap_practice_smoke_writes_files_that_parse(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("DBAP_CACHE_DIR", str(tmp_path / "cache"))  # the server's cache setting, honoured here too
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["practice", "--elements", "slider", "--episodes", "4", "--reset-every", "2",
                                      "--preset", "smoke", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)  # stdout is the JSON alone: progress and human lines go to stderr
    for key in ("success_rate", "path_length", "human_resets", "episodes", "env_steps", "updates", "wall_s"):
        assert key in summary
    assert summary["episodes"] == 4 and summary["human_resets"] == 1
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert sum(t["commanded"] for t in summary["practice_tasks"]) == 4
    assert sum(t["reached"] for t in summary["practice_tasks"]) == sum(r["reached"] for r in rows)
    assert "practice by task (reached / commanded):" in result.output
    for t in summary["practice_tasks"]:  # one line per task, e.g. "0 → 1     2 / 3     (slider closed → slider open)"
        assert f"{t['start']} → {t['goal']}  {t['reached']:4d} / {t['commanded']:<4d}" in result.output
    assert [r["episode"] for r in rows] == [1, 2, 3, 4]
    assert set(rows[0]) == {"episode", "commanded_goal", "start_state", "end_state", "reached", "return", "steps",
                            "entropy", "human_resets"}
    evaluations = [json.loads(line) for line in (out / "evaluations.jsonl").read_text().splitlines()]
    assert evaluations and 0.0 <= evaluations[-1]["success_rate"] <= 1.0
    assert json.loads((out / "summary.json").read_text()) == summary
    assert list((tmp_path / "cache").glob("demos-slider-*.npz")) and list((tmp_path / "cache" / "pretrained").glob("iql-*.pt"))
    evaluated = CliRunner().invoke(app, ["evaluate", "--run", str(out), "--json"])
    assert evaluated.exit_code == 0, evaluated.output
    assert len(json.loads(evaluated.output.strip().splitlines()[-1])["tasks"]) == 2


def test_dbap_practice_goal_encoding_vector_feeds_the_goal_observation(tmp_path, monkeypatch):
    """--goal-encoding vector (the paper's hardware): the run goes end to end, its config says so, and
    the pretrained policy's input is the state beside the goal state's observation vector (not a one-hot id)."""
    from core.checkpoint import load_agent
    from sim.task_space import KitchenTaskSpace
    monkeypatch.setenv("DBAP_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["practice", "--elements", "slider", "--episodes", "2", "--reset-every", "2",
                                      "--preset", "smoke", "--goal-encoding", "vector", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads((out / "config.json").read_text())["goal_encoding"] == "vector"
    ts = KitchenTaskSpace("slider", goal_encoding="vector")
    (cached,) = (tmp_path / "cache" / "pretrained").glob("iql-*.pt")  # smoke's learner
    assert load_agent(cached)["agent"]["obs_dim"] == 2 * ts.dim != ts.dim + ts.n_goals


@pytest.mark.parametrize("flag, value, named", [("--elements", "toaster", "toaster"), ("--patience", "-1", "patience"),
                                                ("--action-mode", "torque", "action_mode"),
                                                ("--goal-encoding", "text", "goal_encoding"),
                                                ("--eval-trials", "0", "eval_trials"),
                                                ("--actor-ema", "1.0", "actor_ema"), ("--n-step", "0", "n_step"),
                                                ("--device", "tpu", "--device"),
                                                ("--offline-updates", "5", "--offline-updates"),
                                                ("--reset-policy", "sometimes", "--reset-policy"),
                                                ("--stuck-after", "0", "--stuck-after"),
                                                ("--max-episodes-without-reset", "0", "--max-episodes-without-reset"),
                                                ("--graph-weights", "heavy", "--graph-weights"),
                                                ("--learner", "ppo", "--learner"),
                                                ("--warmup-steps", "-1", "--warmup-steps"),
                                                ("--demo-fraction", "1.5", "--demo-fraction"),
                                                ("--retry-action", "random", "--retry-action"),
                                                ("--anchor-weight", "-1", "anchor_weight"),
                                                ("--practice-density", "tasks", "--practice-density")])
def test_dbap_practice_bad_flag_names_it(tmp_path, flag, value, named):
    result = CliRunner().invoke(app, ["practice", flag, value, "--out", str(tmp_path)])
    assert result.exit_code != 0
    assert named in result.output and "Traceback" not in result.output


def test_edge_density_is_graph_searchs(tmp_path):
    result = CliRunner().invoke(app, ["practice", "--selector", "random", "--practice-density", "edges",
                                      "--out", str(tmp_path)])
    assert result.exit_code != 0 and "--practice-density" in result.output and "graph_search" in result.output
    assert "Traceback" not in result.output


def test_the_same_seed_gives_the_same_run(finished_run, cache_dir, tmp_path):
    """--seed S reproduces a run: the same initial weights, the same practice episodes (the stochastic
    policy samples from the agent's seeded generator), the same evaluations — also when the second
    run loads its pretrained policy from the cache the first one wrote instead of training again."""
    import torch

    config, _, _, events = finished_run
    torch.manual_seed(12345)  # whatever the process did before must not matter
    again = list(build_loop(config, tmp_path, ImmediateResetGate(), cache_dir=cache_dir).run())
    cached = lambda evs: [e.cached for e in evs if isinstance(e, Pretrained)]  # noqa: E731
    assert cached(events) == [False] and cached(again) == [True]
    episodes = lambda evs: [(e.commanded_goal, e.end_state, e.steps, round(e.ret, 4))  # noqa: E731
                            for e in evs if isinstance(e, EpisodeEnded)]
    assert episodes(again) == episodes(events) and len(episodes(events)) == config.episodes
    other = list(build_loop(smoke_config(seed=1), tmp_path / "other", ImmediateResetGate(), cache_dir=cache_dir).run())
    assert episodes(other) != episodes(events)


def test_pretrained_cache_is_shared_only_by_runs_with_the_same_pretraining(tmp_path):
    """The baselines that keep DBAP's pretrained low level (another selector, reset frequency,
    episode count or patience) share its cache file; another seed, low level or relabelling does not."""
    key = lambda **kw: pretrained_cache(smoke_config(**kw), PRESETS["smoke"], tmp_path)  # noqa: E731
    assert key() == key(selector="random", reset_every=7, episodes=9) == key(patience=3) == key(eval_trials=3) \
        == key(n_step=7)  # n-step returns are for practice episodes only
    assert key() == key(warmup_steps=100) == key(demo_fraction=0.5) == key(learner="iql")  # iql: smoke's
    assert len({key(), key(seed=1), key(low_level="bc"), key(relabel_window=3), key(goal_encoding="vector"),
                key(action_mode="ee"), key(actor_ema=0.999), key(learner="awac"), key(learner="sac")}) == 9
    assert key(learner="sac").name.startswith("sac-seed0-")
    assert key(pretrain=False) is None
    # a learner's practice-only fields (ONLINE_FIELDS) leave it; the ones pretraining reads do not
    smoke = PRESETS["smoke"]
    def tuned(learner: str, **preset_fields) -> object:
        return pretrained_cache(smoke_config(learner=learner), replace(smoke, **preset_fields), tmp_path)
    assert tuned(learner="iql", iql=replace(smoke.iql, online_temperature=10.0)) == key(learner="iql")
    assert tuned(learner="sac", sac=replace(smoke.sac, bc_weight=0.4, actor_every=1)) == key(learner="sac")
    assert tuned(learner="iql", iql=replace(smoke.iql, temperature=10.0)) != key(learner="iql")
    assert tuned(learner="sac", sac=replace(smoke.sac, initial_temperature=0.1)) != key(learner="sac")


def test_practice_episodes_enter_the_buffer_as_n_step_transitions(finished_run):
    """The smoke preset learns from 3-step returns: the demos keep horizon 1, each practice episode's
    transitions span 3 steps, fewer where the episode ended or reached its goal first."""
    config, _, loop, events = finished_run
    episodes = [e for e in events if isinstance(e, EpisodeEnded)]
    assert PRESETS["smoke"].practice_settings(config).n_step == 3
    steps = sum(e.steps for e in episodes)
    n = len(loop.replay)
    demos, practice = loop.replay.horizon[:n - steps], loop.replay.horizon[n - steps:n]
    assert (demos == 1).all() and len(demos) > 0
    # an episode ends where it reaches its goal or at T, so only the episode's end cuts a sum short
    expected = np.concatenate([np.minimum(3, np.arange(e.steps, 0, -1)) for e in episodes])
    assert practice.tolist() == expected.tolist()
    assert PRESETS["paper"].practice_settings(config.model_copy(update={"preset": "paper"})).n_step == 1
    assert PRESETS["smoke"].practice_settings(config.model_copy(update={"n_step": 1})).n_step == 1


def test_eval_trials_repeat_every_long_horizon_task(cache_dir, tmp_path):
    loop = build_loop(smoke_config(episodes=1, eval_trials=3), tmp_path, ImmediateResetGate(), cache_dir=cache_dir)
    evaluation = [e for e in loop.run() if isinstance(e, Evaluated)][-1]
    assert [(t.start, t.goal) for t in evaluation.tasks] == [(0, 1), (1, 0)] * 3
    assert evaluation.success_rate == np.mean([t.success for t in evaluation.tasks])


@pytest.mark.parametrize("retry_action", ["mean", "sampled"])
def test_a_sampled_retry_samples_on_retries_only(cache_dir, tmp_path, monkeypatch, retry_action):
    """RunConfig.retry_action reaches the evaluation: with "sampled" the policy samples exactly while a
    sub-goal is commanded again from where it failed, with "mean" never."""
    from core.evaluation import is_retry

    loop = build_loop(smoke_config(episodes=1, retry_action=retry_action), tmp_path, ImmediateResetGate(),
                      cache_dir=cache_dir)
    list(loop.run())
    calls: list[bool] = []
    act = type(loop.agent).act
    monkeypatch.setattr(type(loop.agent), "act", lambda agent, x, deterministic=False:
                        calls.append(deterministic) or act(agent, x, deterministic))
    tasks = loop.evaluate().tasks
    retries = sum(is_retry(t.path, t.subgoals, k) for t in tasks for k in range(len(t.subgoals)))
    assert retries, "the smoke policy makes no task on its first try"
    assert (calls.count(False) > 0) == (retry_action == "sampled")
    assert calls.count(True) > 0


def test_an_anchored_run_holds_its_anchor_through_practice_and_its_checkpoints(cache_dir, tmp_path):
    """RunConfig.anchor_weight reaches IQL's practice updates: the anchor is the pretrained acting policy,
    taken at the first practice update, and a practice checkpoint holds it; the pretrained policy is the
    unanchored run's (the cache key leaves practice-only fields out); another learner refuses it."""
    from pydantic import ValidationError

    from app.assembly import pretrained_cache
    from core.checkpoint import load_agent

    loop = build_loop(smoke_config(episodes=2, anchor_weight=1.0, checkpoint_every=2), tmp_path, ImmediateResetGate(),
                      cache_dir=cache_dir)
    events = list(loop.run())
    assert loop.agent.config.anchor_weight == 1.0 and loop.agent.anchor is not None
    assert any(isinstance(e, Pretrained) for e in events)
    assert pretrained_cache(smoke_config(anchor_weight=1.0), PRESETS["smoke"], cache_dir) == pretrained_cache(
        smoke_config(), PRESETS["smoke"], cache_dir)  # the unanchored runs' policy
    saved = load_agent(tmp_path / "checkpoints" / "ep_000002" / "agent.pt")
    assert "anchor" in saved and saved["config"]["anchor_weight"] == 1.0
    with pytest.raises(ValidationError, match="anchor_weight is the iql learner's"):
        smoke_config(anchor_weight=1.0, learner="awac")
    paper = smoke_config(anchor_weight=1.0, preset="paper")  # the paper's learner is AWAC: its preset says so
    with pytest.raises(ValueError, match="anchor_weight is the iql learner's; the paper preset's learner is awac"):
        PRESETS["paper"].learner_config(paper)
    assert PRESETS["paper"].learner_config(paper.model_copy(update={"learner": "iql"})).anchor_weight == 1.0
    result = CliRunner().invoke(app, ["practice", "--preset", "paper", "--anchor-weight", "1", "--out", str(tmp_path)])
    assert result.exit_code != 0 and "--anchor-weight" in result.output and "Traceback" not in result.output
    assert smoke_config(anchor_weight=0.0, learner="awac").anchor_weight == 0.0  # off is every learner's


def test_an_end_effector_run_learns_from_end_effector_play(cache_dir, tmp_path):
    """action_mode="ee": the scripted play is recorded in the 7-D end-effector actions (its own demo
    cache file), the agent acts in them, and the run goes end to end."""
    from pydantic import ValidationError

    loop = build_loop(smoke_config(action_mode="ee", episodes=2), tmp_path, ImmediateResetGate(), cache_dir=cache_dir)
    events = list(loop.run())
    assert isinstance(events[-1], Finished) and events[-1].summary["episodes"] == 2
    assert loop.env.action_space.shape == (7,) and loop.replay.action.shape[1] == 7
    x = np.zeros(loop.task_space.dim + loop.task_space.goal_dim, np.float32)
    assert loop.agent.act(x).shape == (7,)
    assert list(cache_dir.glob("demos-slider-*-ee.npz"))
    with pytest.raises(ValidationError, match="action_mode 'ee' needs the scripted demonstrator"):
        smoke_config(action_mode="ee", dataset="play.hdf5")


def test_an_unreadable_pretrained_cache_is_trained_again(cache_dir, tmp_path):
    config = smoke_config(seed=7, episodes=1)
    path = pretrained_cache(config, PRESETS["smoke"], cache_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"not a torch file")
    events = list(build_loop(config, tmp_path, ImmediateResetGate(), cache_dir=cache_dir).run())
    assert [e.cached for e in events if isinstance(e, Pretrained)] == [False]
    assert load_agent(path)["agent"]["kind"] == "iql"  # smoke's learner


def test_device_auto_on_this_cpu_gives_the_cpu_run_bit_for_bit(cache_dir, tmp_path):
    """device "auto" without a GPU is the CPU: the same weights and evaluations, pretraining included
    (the pretrained cache is removed between the runs, so both train it)."""
    import torch
    from pydantic import ValidationError

    assert not torch.cuda.is_available()  # this machine; on a GPU "auto" means CUDA
    config = smoke_config(episodes=2)
    assert config.device == "auto"
    runs = {}
    for device in ("cpu", "auto"):
        shutil.rmtree(cache_dir / "pretrained", ignore_errors=True)
        loop = build_loop(config.model_copy(update={"device": device}), tmp_path / device, ImmediateResetGate(),
                          cache_dir=cache_dir)
        assert loop.agent.device == torch.device("cpu") and loop.replay.device == torch.device("cpu")
        runs[device] = (loop, list(loop.run()))
    metrics = {d: (ev[-1].summary | {"wall_s": 0.0}, [e.to_dict() for e in ev if isinstance(e, Evaluated)])
               for d, (_, ev) in runs.items()}
    assert metrics["cpu"] == metrics["auto"] and metrics["cpu"][0]["updates"] > 0
    weights = {d: loop.agent.state_dict()["actor"] for d, (loop, _) in runs.items()}
    assert all(torch.equal(weights["cpu"][k], weights["auto"][k]) for k in weights["cpu"])
    with pytest.raises(ValidationError, match="no CUDA device"):
        smoke_config(device="cuda")


def test_offline_control_trains_on_the_demos_alone_at_episode_equivalents(cache_dir, tmp_path):
    """offline_updates: no episode, no env step, the updates in chunks of T × updates_per_step (smoke:
    60 × 0.05 = 3), evaluated at the chunk counts where practice would be evaluated and after the last;
    a loop restored from its final checkpoint does not train again."""
    from dataclasses import replace

    from pydantic import ValidationError

    config = smoke_config(practice=False, offline_updates=7)
    loop = build_loop(config, tmp_path, ImmediateResetGate(), cache_dir=cache_dir)
    demos = len(loop.replay)
    loop.settings = replace(loop.settings, eval_every=2)  # smoke evaluates only at the end
    events = list(loop.run())
    assert not any(isinstance(e, EpisodeEnded) for e in events)
    assert [e.episode for e in events if isinstance(e, Evaluated)] == [0, 2, 3]  # ceil(7 / 3) = 3
    summary = events[-1].summary
    assert (summary["episodes"], summary["env_steps"]) == (0, 0) and len(loop.replay) == demos
    assert summary["updates"] == PRESETS["smoke"].pretrain_steps + 7
    resumed = build_loop(config, tmp_path, ImmediateResetGate(), cache_dir=cache_dir,
                         resume_from=latest_checkpoint(tmp_path / "checkpoints"))
    assert list(resumed.run())[-1].summary["updates"] == summary["updates"]
    for bad in ({}, {"practice": False, "pretrain": False}):  # it replaces practice; it needs the demos
        with pytest.raises(ValidationError, match="offline_updates"):
            smoke_config(offline_updates=7, **bad)


@pytest.mark.parametrize("arm_home", ["always", "after_failure"])
def test_arm_home_drives_the_arm_home_between_practice_episodes(cache_dir, tmp_path, arm_home):
    """With arm_home the next episode starts from the home posture (after every episode, or after the failed
    ones: the smoke policy fails them all), and the move's ticks count as environment steps."""
    from sim.scene import HOME_ARM

    loop = build_loop(smoke_config(episodes=3, reset_every=10, arm_home=arm_home), tmp_path, ImmediateResetGate(),
                      cache_dir=cache_dir)
    assert loop.settings.arm_home == arm_home
    episodes = [e for e in loop.run() if isinstance(e, EpisodeEnded)]
    assert [e.reached for e in episodes] == [False] * 3
    assert np.abs(loop.env.data.qpos[:7] - HOME_ARM[:7]).max() < 0.03
    assert episodes[-1].env_steps > sum(e.steps for e in episodes)  # the homing ticks are counted
    assert PRESETS["smoke"].practice_settings(smoke_config()).arm_home == "never"  # the paper's loop by default


def test_an_edge_density_run_commands_what_its_selector_chooses_from_the_run_so_far(cache_dir, tmp_path):
    """practice_density='edges' reaches the loop's selector: each command is the one a fresh edge-density
    selector chooses from the demonstrated graph and the practice commands before it (reset states
    included, the seed's tie rule the same)."""
    from core.graph import TaskGraph
    from core.selection import GraphSearchSelector

    config = smoke_config(elements=["slider", "cabinet"], episodes=6, reset_every=3, practice_density="edges")
    loop = build_loop(config, tmp_path, ImmediateResetGate(), cache_dir=cache_dir)
    assert loop.selector.density == "edges"
    graph = TaskGraph.from_dict(loop.graph.to_dict())  # the demonstrated graph, before any practice
    replayed = GraphSearchSelector(graph, config.seed, density="edges")
    for ep in [e for e in loop.run() if isinstance(e, EpisodeEnded)]:
        assert replayed.next_goal(ep.start_state, np.zeros(4)) == ep.commanded_goal
        graph.add_practice_command(ep.start_state, ep.commanded_goal, ep.reached)
    assert loop.graph.made_counts().tolist() == graph.made_counts().tolist()  # the arm is never driven home here


def test_a_sac_run_warms_up_then_fine_tunes_on_half_demo_batches(cache_dir, tmp_path):
    """learner sac: the demos are flagged in the buffer, practice batches are half demos (the learner's
    default), and no practice update comes before `warmup_steps` practice steps; IQL runs end to end."""
    loop = build_loop(smoke_config(episodes=3, learner="sac", warmup_steps=100), tmp_path, ImmediateResetGate(),
                      cache_dir=cache_dir)
    demos = len(loop.replay)
    assert type(loop.agent).__name__ == "SAC" and loop.settings.demo_fraction == 0.5
    assert loop.replay.offline[:demos].all()
    events = list(loop.run())
    finished = [e for e in events if isinstance(e, Finished)][0].summary
    practice_steps = finished["env_steps"]  # the arm is never driven home in this run
    expected = sum(round(max(0, min(e.steps, e.env_steps - 100)) * PRESETS["smoke"].updates_per_step)
                   for e in events if isinstance(e, EpisodeEnded))
    assert finished["updates"] == PRESETS["smoke"].pretrain_steps + expected and practice_steps > 100
    assert loop.agent.online_updates == expected and not loop.replay.offline[demos:len(loop.replay)].any()
    iql = build_loop(smoke_config(episodes=1, learner="iql"), tmp_path / "iql", ImmediateResetGate(), cache_dir=cache_dir)
    assert type(iql.agent).__name__ == "IQL" and iql.settings.demo_fraction == 0.0
    assert [e for e in iql.run() if isinstance(e, Finished)][0].summary["episodes"] == 1


def actor_learner_loop(config: RunConfig, work: Path, cache_dir: Path, **kw):
    """A loop whose practice is an actor beside its learner thread, as a robot's is (build_loop)."""
    loop = build_loop(config, work, ImmediateResetGate(), cache_dir=cache_dir, **kw)
    loop.settings = replace(loop.settings, actor_learner=True)
    return loop


def test_actor_beside_its_learner_makes_the_serial_loops_updates(tmp_path, cache_dir):
    """Practice split into an actor and a learner thread (core/learner.py), as on a robot: the learner
    makes exactly the updates the serial loop makes, every evaluation and checkpoint after all of them,
    and a run resumed from its checkpoint goes on split."""
    config = smoke_config(episodes=6)
    serial = build_loop(config, tmp_path / "serial", ImmediateResetGate(), cache_dir=cache_dir, cores=2)
    split = actor_learner_loop(config, tmp_path / "split", cache_dir)
    assert not serial.settings.actor_learner  # in simulation on any number of cores: the serial loop
    s_events, p_events = list(serial.run()), list(split.run())
    assert split._learner is None  # the thread ends with the run
    s_sum, p_sum = s_events[-1].summary, p_events[-1].summary
    assert p_sum["episodes"] == s_sum["episodes"] == 6
    owed = sum(round(e.steps * split.settings.updates_per_step) for e in p_events if isinstance(e, EpisodeEnded))
    assert p_sum["updates"] == split.settings.pretrain_steps + owed
    checkpoints = [e for e in p_events if isinstance(e, Checkpointed)]
    assert checkpoints and isinstance(p_events[-2], Checkpointed)
    resumed = actor_learner_loop(config.model_copy(update={"episodes": 8}), tmp_path / "split", cache_dir,
                                 resume_from=Path(checkpoints[-1].path))
    assert resumed.updates == p_sum["updates"]
    more = list(resumed.run())
    assert more[-1].summary["episodes"] == 8 and more[-1].summary["updates"] > p_sum["updates"]


def test_a_split_run_stops_within_an_episode(tmp_path, cache_dir):
    """Stop during practice with the learner thread: the run ends after the episode under way."""
    loop = actor_learner_loop(smoke_config(episodes=50), tmp_path, cache_dir)
    seen = []
    for event in loop.run():
        seen.append(event)
        if isinstance(event, EpisodeEnded) and event.episode == 2:
            loop.request_stop()
    assert max(e.episode for e in seen if isinstance(e, EpisodeEnded)) == 2
    assert isinstance(seen[-1], Finished) and loop._learner is None
