"""Build a practice run from its `RunConfig`: the one place where sim and core meet.

The CLI (`dbap practice`), the server's job runner and the reproduction suites all call
`build_loop`, so a run means the same thing whichever door it came through.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

import torch
from pydantic import ValidationError

from app.robot.target import RobotTarget

from core.agents import make_learner
from core.agents.actor_critic import ActorCriticConfig
from core.agents.bc import BC, BCConfig
from core.agents.common import resolve_device
from core.config import RunConfig
from core.graph import TaskGraph
from core.interfaces import SetupGate
from core.practice import PracticeLoop
from core.presets import PRESETS, Preset
from core.relabel import relabel_demonstrations
from core.relay import relabel_relay
from core.replay import ReplayBuffer
from core.selection import make_planner, make_selector
from sim.dataset import Demonstrations
from sim.demos import DEMONSTRATOR_VERSION, generate_play, load_demonstrations
from sim.env import make_env
from sim.task_space import KitchenTaskSpace

Progress = Callable[[str, int, int], None]
DEFAULT_CACHE = Path("var/cache")
# Part of every pretrained-policy cache key: bump it when the agents' training code changes, so no
# run loads a policy that the current code would not have trained.
PRETRAIN_CACHE_VERSION = 1


def config_errors(error: ValidationError) -> str:
    """A pydantic error as one line per field, for CLI and API messages."""
    return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'config'}: {e['msg']}" for e in error.errors())


def demo_source(config: RunConfig, preset: Preset) -> str:
    """Which demonstrations a run learns from: the user's dataset path, or the name of the scripted
    play's cache file (elements, seed, size and demonstrator version), so results made from other
    demonstrations are never taken for this run's."""
    if config.dataset:
        return config.dataset
    mode = "" if config.action_mode == "joint" else f"-{config.action_mode}"
    shards = f"-s{preset.play_shards}" if preset.play_shards > 1 else ""
    return (f"demos-{'-'.join(config.elements)}-seed{config.seed}-n{preset.play_toggles(len(config.elements))}{shards}"
            f"-v{DEMONSTRATOR_VERSION}{mode}.npz")


def demonstrations(config: RunConfig, preset: Preset, cache_dir: Path | None = None,
                   on_progress: Progress | None = None, cores: int = 1) -> Demonstrations:
    """The run's demos: the user's file when `dataset` is set, else the scripted demonstrator's
    play, generated once per (elements, seed, size, shards, demonstrator version, action mode) on
    `cores` processes and cached."""
    if config.dataset:
        demos = load_demonstrations(config.dataset, elements=tuple(config.elements))
        if tuple(demos.elements) != tuple(config.elements):
            raise ValueError(f"dataset {config.dataset} holds elements {list(demos.elements)}, "
                             f"not the run's {config.elements}")
        return demos
    cache = (cache_dir or DEFAULT_CACHE) / demo_source(config, preset)
    if cache.exists():
        return Demonstrations.load(cache)
    done, toggles = 0, preset.play_toggles(len(config.elements))

    def progress(n: int) -> None:  # generate_play reports toggles as its shards make them, tqdm-style
        nonlocal done
        done += n
        if on_progress:
            on_progress("demos", done, toggles)

    demos = generate_play(tuple(config.elements), toggles, config.seed, shards=preset.play_shards,
                          workers=cores, progress=progress, action_mode=config.action_mode)
    demos.save(cache)
    return demos


def _pretraining_fields(config: ActorCriticConfig | BCConfig) -> dict:
    """What a pretrained low level depends on: BC's whole config, a learner's less the fields only its
    practice updates read (ActorCriticConfig.ONLINE_FIELDS)."""
    return config.pretraining_fields() if isinstance(config, ActorCriticConfig) else asdict(config)


def pretrained_cache(config: RunConfig, preset: Preset, cache_dir: Path | None = None) -> Path | None:
    """Where the run's policy right after pretraining is cached (core.practice.PracticeLoop), named
    by a hash of all the pretraining depends on: the agent's config, updates, batch, demonstrations
    (a dataset also by size and mtime), goal encoding, relabelling and seed. Baselines that keep
    DBAP's pretrained low level (random, BC task selection, reset controller, other reset
    frequencies) thus load it instead of training for minutes. None without pretraining."""
    settings = preset.practice_settings(config)
    if not settings.pretrain_steps:
        return None
    imitation = config.low_level == "bc"
    name = "bc" if imitation else preset.learner_name(config)
    demos = demo_source(config, preset)
    if config.dataset and Path(config.dataset).exists():
        stat = Path(config.dataset).stat()
        demos += f":{stat.st_size}:{stat.st_mtime_ns}"
    key = {"version": PRETRAIN_CACHE_VERSION, "agent": _pretraining_fields(preset.low_level_config(config)),
           "low_level": config.low_level, "learner": name, "updates": settings.pretrain_steps, "batch": settings.batch_size,
           "demos": demos, "elements": config.elements, "goal_encoding": config.goal_encoding,
           "relabel_window": config.relabel_window, "seed": config.seed}
    device = resolve_device(config.device).type
    if device != "cpu":  # another device sums in another order: its policy is not the CPU's (whose keys stay)
        key["device"] = device
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return (cache_dir or DEFAULT_CACHE) / "pretrained" / f"{name}-seed{config.seed}-{digest}.pt"


def robot_env(config: RunConfig, robot: RobotTarget):
    """The run's robot behind its robot server, as the loop's env (app/robot/remote_env.py): connected,
    its elements checked against the run's. gRPC is imported only for a robot run."""
    from app.robot.client import RobotClient
    from app.robot.remote_env import RemotePracticeEnv

    client = RobotClient(robot.address, robot.token, client_name=f"dbap supervisor ({robot.name})")
    env = RemotePracticeEnv(client, KitchenTaskSpace(config.elements, goal_encoding=config.goal_encoding),
                            action_mode=config.action_mode)
    if config.auto_setup and not env.simulated:
        env.close()
        raise ValueError(f"auto_setup: robot {robot.name!r} is real, only the operator can set its scene")
    return env


def build_loop(config: RunConfig, work_dir: Path, reset_gate, cache_dir: Path | None = None,
               on_progress: Progress | None = None, resume_from: Path | None = None,
               robot: RobotTarget | None = None, setup_gate: SetupGate | None = None, cores: int = 1) -> PracticeLoop:
    """Everything a run needs, wired: env, demos → task graph and relabelled replay, agent,
    selector and planner for the config's method, and the reset gate. With `robot`, the env is that
    robot (config.robot, resolved by the caller) and `setup_gate` asks a human for each evaluation
    task's start state; practice and evaluation share the one robot. With `resume_from`, the loop
    continues from that checkpoint (core.checkpoint.CheckpointError if it is unreadable).

    `cores`: what the run may use while nothing else runs (a first run on a machine of its own).
    With more than one, play is made on that many processes and every update on two, where the
    learner's update splits in two halves (IQL, core/split_update.py) and the preset asks
    (Preset.split_updates): the same arithmetic, so the run is the one-core run bit for bit, only
    sooner. Each process runs one torch thread: two threads in one process are about as fast as the split
    (149 against 156 quick updates a second) but sum in another order, and two processes of two threads
    on two cores oversubscribe them (a tiny pretraining 20x slower). A robot's practice is an
    actor beside its learner (core/learner.py) on any number of cores: it must never stand still while a
    gradient step runs; in simulation the serial loop with split updates was faster than the actor and
    learner threads, which share one interpreter lock."""
    preset = PRESETS[config.preset]
    env = (robot_env(config, robot) if robot is not None else
           make_env(config.elements, goal_encoding=config.goal_encoding, seed=config.seed,
                    action_mode=config.action_mode))
    task_space = env.task_space
    demos = demonstrations(config, preset, cache_dir, on_progress, cores)
    graph = TaskGraph.from_demos(demos, task_space.n_goals, weights=config.graph_weights)
    goal_sequence = demos.goal_sequence
    # On demand, a human is asked once every first step has failed stuck_after times in a row; graph
    # search with patience 0 (Algorithm 1) would repeat one failing step and never try the others, so
    # it is patient for as long (RunConfig.stuck_after).
    patience = config.patience or (config.stuck_after if config.reset_policy == "on_demand" else 0)
    selector = make_selector(config.selector, graph, goal_sequence, task_space.n_goals, config.seed,
                             patience=patience, density=config.practice_density)
    planner = make_planner(config.selector, graph, goal_sequence, task_space.n_goals, config.seed)

    obs_dim = task_space.dim + task_space.goal_dim
    act_dim = env.action_space.shape[0]
    imitation = config.low_level == "bc"
    # The run's seed fixes the networks' initial weights, and the agent's own generator its sampled
    # actions, so `--seed S` reproduces a run. Unseeded, seed 0's pretrained policy scored 0.75 in one
    # run and 0.0 in the next. (Two server runs built at the same instant could still interleave their
    # initial weights, which come from torch's process-wide generator.)
    torch.manual_seed(config.seed)
    device = resolve_device(config.device)
    agent = (BC(obs_dim, act_dim, preset.bc, device, task_space.hand_handles) if imitation
             else make_learner(preset.learner_name(config), obs_dim, act_dim, preset.learner_config(config), device,
                               task_space.hand_handles))
    agent.reseed(config.seed)  # the agent's own stream for sampled actions (core.agents.common.Seeded)
    replay = ReplayBuffer(obs_dim, act_dim, capacity=preset.replay_capacity, device=device)
    # AWAC keeps the demonstrations in its buffer; BC copies only what succeeded.
    # relabel_window > 1: relay policy learning's full relabelling (every goal reached soon after).
    data = (relabel_demonstrations(demos, task_space.encode_goal, keep_failed=not imitation)
            if config.relabel_window == 1 else relabel_relay(demos, task_space, config.relabel_window))
    agent.set_obs_normalization(data["obs"])  # fixed input scaling from the demos (core.agents.networks)
    if config.pretrain:
        replay.add(**data, offline=True)

    # offline_updates is the run's, not the preset's: the offline-RL control (RunConfig.offline_updates)
    settings = replace(preset.practice_settings(config), offline_updates=config.offline_updates,
                       actor_learner=robot is not None, split_updates=cores > 1 and preset.split_updates)
    loop = PracticeLoop(env, agent, replay, graph, selector, planner, reset_gate, settings,
                        work_dir=Path(work_dir),
                        eval_env_factory=(lambda: env) if robot is not None else (
                            lambda: make_env(config.elements, goal_encoding=config.goal_encoding,
                                             seed=config.seed + 1, action_mode=config.action_mode)),
                        on_progress=on_progress, pretrained_cache=pretrained_cache(config, preset, cache_dir),
                        setup_gate=setup_gate)
    if resume_from is not None:
        loop.restore(resume_from)
    return loop
