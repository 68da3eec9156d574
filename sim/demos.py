"""Play demonstrations: generation by the scripted demonstrator, the per-toggle success table, and
loading (our .npz, or a Minari / D4RL kitchen dataset a user has on disk).

Play (paper §IV-A) is one continuous reset-free stream: a random walk over goal states, one element
toggled at a time, cycles and detours included. Each attempted toggle is one segment; the segment
ends at the step the target goal state is first reached (the changepoint, labelled with that goal
state) or, for a failed toggle, after the episode limit T (no changepoint, seg_success False). The
demonstrator's hand-off (letting go, backing off) after a changepoint opens the next segment.
"""
from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from sim.arm import ee_action_from_joint
from sim.dataset import Demonstrations
from sim.demonstrator import GRASPS, DemonstratorConfig, ScriptedDemonstrator, allowed_toggles, repair_toggles
from sim.env import KitchenPracticeEnv, make_env
from sim.layout import ROBOT_QVEL
from sim.scene import KitchenScene
from sim.task_space import KitchenTaskSpace

# Bumped whenever the scripted demonstrator's behaviour changes, so cached play is regenerated.
# 2: observation-only (Markov) actions, no integrator, home between toggles, action noise 0.05
#    (0.15 in joint-space transits).
# 3: the slider is opened 4 cm past its open value (it was knocked short of open by the cabinet door);
#    half the reversals of the element in hand go through the home posture (closings from home);
#    the hand-off really reaches home (it stopped up to 0.7 rad short after the slider).
# 4: grasp and release end when the fingers show it (closed and still / open and centred), not after
#    fixed 4-tick holds the policy could not see (it froze with open fingers after a cabinet close);
#    a blocked final approach ends when the arm stands still, not after a hidden wait to 30 ticks.
# 5: the move home between toggles ends at rest (within 0.03 rad, every joint slower than 0.2 rad/s),
#    where every evaluation task and every practice episode after a human reset starts.
DEMONSTRATOR_VERSION = 5


def generate_demos(
    elements: str | tuple[str, ...] | list[str],
    toggles: int,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
    config: DemonstratorConfig = DemonstratorConfig(),
    action_mode: str = "joint",
) -> Demonstrations:
    """`toggles` attempted toggles of scripted play from a human reset. `progress(1)` is called
    after each toggle (e.g. tqdm's update).

    With action_mode="ee" the play runs in the end-effector action mode (sim/env.py): each of the
    demonstrator's joint commands is turned into the end-effector action that moves the hand the same
    way (sim.arm.ee_action_from_joint), that action steps the env and is what is recorded, and the
    demonstrator, which reacts to the state, closes the loop through the end-effector controller."""
    if toggles < 1:
        raise ValueError(f"toggles must be >= 1, not {toggles}")
    env = make_env(elements, seed=seed, action_mode=action_mode)
    if action_mode == "ee":
        def command(action: np.ndarray) -> np.ndarray:
            return ee_action_from_joint(env.arm, env.observed_qpos, action, env.dt)
    else:
        def command(action: np.ndarray) -> np.ndarray:
            return action
    ts = env.task_space
    missing = [e for e in ts.elements if e not in GRASPS]
    if missing:
        raise ValueError(f"the scripted demonstrator has no toggle for {', '.join(missing)}; "
                         f"it handles {', '.join(GRASPS)}")
    rng = np.random.default_rng(seed)
    demonstrator = ScriptedDemonstrator(env, rng, config)
    rec = _Recorder(ts)
    current = ts.discretize(env.state)
    rec.changepoints.append((-1, current))
    for _ in range(toggles):
        allowed = allowed_toggles(ts.elements, current)
        astray = [i for i in repair_toggles(ts, env.state) if i in allowed]
        element = int(rng.choice(astray or allowed))
        target = current ^ (1 << element)
        start, success = len(rec.actions), False
        if (config.rehome_prob > 0 and demonstrator.holding == ts.elements[element]
                and rng.random() < config.rehome_prob):
            # A reversal of the element in hand: sometimes hand off to home and re-approach (instead
            # of driving straight back), so closings are also demonstrated from home, where the
            # evaluation starts them. The hand-off opens the segment but is not counted against T.
            for action in demonstrator.hand_off():
                rec.play(env, command(action), target, current)
        budget_start = len(rec.actions)
        stream = demonstrator.toggle(element, ts.bit(target, element))  # the last one is abandoned here
        for action in stream:  # lazy: the demonstrator reads the live simulator state
            rec.play(env, command(action), target, current)
            if ts.reached(env.state, target):
                success = True
                break
            if len(rec.actions) - budget_start >= config.max_toggle_steps:
                break  # give up on this toggle; the next one starts by letting go
        rec.segment(start, current, target, success)
        current = target if success else ts.discretize(env.state)
        if progress is not None:
            progress(1)
    return rec.finish(source="scripted", action_dim=env.action_space.shape[0])


# --- play on every core -----------------------------------------------------------------------------
def shard_seed(seed: int, shard: int) -> int:
    """The seed of shard `shard` of the play of `seed`: its own stream, whichever process makes it."""
    return int(np.random.SeedSequence([seed, shard]).generate_state(1)[0])


def shard_toggles(toggles: int, shards: int) -> list[int]:
    """`toggles` split as evenly as it goes, the first shards one longer."""
    return [toggles // shards + (k < toggles % shards) for k in range(shards)]


def generate_play(
    elements: str | tuple[str, ...] | list[str],
    toggles: int,
    seed: int = 0,
    shards: int = 1,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    action_mode: str = "joint",
) -> Demonstrations:
    """`toggles` attempted toggles of scripted play made as `shards` independent streams, each from a
    human reset with a seed of its own (shard_seed), in `workers` processes; the shards are joined in
    order as episodes of one dataset, so the same (seed, shards) gives the same play on any number of
    workers. One shard is generate_demos itself: one continuous stream, the paper's play. `progress(n)`
    counts the toggles of all shards as they finish.

    The toggles of one stream depend on all before them (the walk goes on from where the last toggle
    left the scene), so play spreads over cores only as separate streams; a reset every few hundred
    toggles changes the data little (each shard starts at home, all closed)."""
    if shards < 1 or workers < 1:
        raise ValueError(f"shards and workers must be >= 1, not {shards} and {workers}")
    if shards == 1:
        return generate_demos(elements, toggles, seed, progress=progress, action_mode=action_mode)
    sizes = shard_toggles(toggles, shards)
    if min(sizes) < 1:
        raise ValueError(f"{toggles} toggles cannot make {shards} shards")
    jobs = [(elements, n, shard_seed(seed, k), action_mode) for k, n in enumerate(sizes)]
    if workers == 1:
        return Demonstrations.concatenate([_play_shard(job, progress) for job in jobs])
    # spawn, not fork: the parent may hold torch's thread pool, which a forked child can deadlock on
    context = multiprocessing.get_context("spawn")
    counts = context.SimpleQueue()
    with context.Pool(min(workers, shards), initializer=_shard_worker_init, initargs=(counts,)) as pool:
        pending = pool.map_async(_play_shard_in_worker, jobs)
        while not (pending.ready() and counts.empty()):
            _drain(counts, progress)
            pending.wait(0.2)
        parts = pending.get()  # re-raises a shard's error; leaving the block terminates the workers
    return Demonstrations.concatenate(parts)


def _play_shard(job: tuple, progress: Callable[[int], None] | None) -> Demonstrations:
    elements, toggles, seed, action_mode = job
    return generate_demos(elements, toggles, seed, progress=progress, action_mode=action_mode)


_counts = None  # in a play worker process: the queue its toggle counts go back to the parent on


def _shard_worker_init(counts) -> None:
    """A play worker: counts go back on `counts`, and it ends when the process that started it is gone
    (a run's worker killed mid-play leaves no shard playing on)."""
    global _counts
    _counts = counts
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _play_shard_in_worker(job: tuple) -> Demonstrations:
    return _play_shard(job, _counts.put)


def _drain(counts, progress: Callable[[int], None] | None) -> None:
    while not counts.empty():
        n = counts.get()
        if progress is not None:
            progress(n)


class _Recorder:
    """Accumulates the arrays of a Demonstrations stream."""

    def __init__(self, ts: KitchenTaskSpace) -> None:
        self.ts = ts
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.next_obs: list[np.ndarray] = []
        self.rewards: list[float] = []
        self.segments: list[tuple[int, int, int, int, bool]] = []  # start, end, from, target, success
        self.changepoints: list[tuple[int, int]] = []

    def step(self, state: np.ndarray, action: np.ndarray, next_state: np.ndarray, target: int, start: int) -> None:
        self.obs.append(state)
        self.actions.append(np.asarray(action, dtype=np.float32))
        self.next_obs.append(next_state)
        self.rewards.append(self.ts.reward(next_state, target, start))

    def play(self, env: KitchenPracticeEnv, action: np.ndarray, target: int, start: int) -> None:
        """Step the simulator with the demonstrator's action and record the transition."""
        state = env.state
        env.step(action)
        self.step(state, action, env.state, target, start)

    def segment(self, start: int, from_state: int, target: int, success: bool) -> None:
        end = len(self.actions)
        self.segments.append((start, end, from_state, target, success))
        if success:
            self.changepoints.append((end - 1, target))

    def finish(self, source: str, action_dim: int = 9, episode_start: list[int] | None = None) -> Demonstrations:
        seg = np.array(self.segments, dtype=np.int64).reshape(-1, 5)
        next_obs = np.array(self.next_obs, dtype=np.float32).reshape(-1, self.ts.dim)
        segment = np.zeros(len(self.actions), dtype=np.int64)
        for i, (s, e, *_rest) in enumerate(seg):
            segment[s:e] = i
        cps = np.array(self.changepoints, dtype=np.int64).reshape(-1, 2)
        return Demonstrations(
            observations=np.array(self.obs, dtype=np.float32).reshape(-1, self.ts.dim),
            actions=np.array(self.actions, dtype=np.float32).reshape(-1, action_dim),
            rewards=np.array(self.rewards, dtype=np.float32),
            next_observations=next_obs,
            states=np.array([self.ts.discretize(s) for s in next_obs], dtype=np.int64),
            segment=segment,
            seg_start=seg[:, 0].copy(), seg_end=seg[:, 1].copy(),
            seg_from=seg[:, 2].copy(), seg_target=seg[:, 3].copy(),
            seg_success=seg[:, 4].astype(bool),
            changepoint_step=cps[:, 0].copy(), changepoint_state=cps[:, 1].copy(),
            elements=self.ts.elements, source=source,
            episode_start=np.array(episode_start or [0], dtype=np.int64),
        )


# --- the success table --------------------------------------------------------------------------
def success_table(demos: Demonstrations) -> list[dict]:
    """Per attempted toggle (from goal state → target): attempts, successes, rate, and the element
    and direction it toggles. The issue's acceptance: every row ≥ 95%."""
    rows = []
    pairs = sorted({(int(f), int(t)) for f, t in zip(demos.seg_from, demos.seg_target)})
    for f, t in pairs:
        mask = (demos.seg_from == f) & (demos.seg_target == t)
        changed = [i for i in range(len(demos.elements)) if ((f ^ t) >> i) & 1]
        what = " + ".join(f"{demos.elements[i]} {'open' if (t >> i) & 1 else 'close'}" for i in changed) or "stay"
        n, ok = int(mask.sum()), int(demos.seg_success[mask].sum())
        rows.append({"from": f, "to": t, "toggle": what, "attempts": n, "successes": ok, "rate": ok / n})
    return rows


def format_success_table(rows: list[dict]) -> str:
    lines = [f"{'from':>4} → {'to':<3} {'toggle':<18} {'ok/tries':>9} {'rate':>6}"]
    lines += [f"{r['from']:>4} → {r['to']:<3} {r['toggle']:<18} {r['successes']:>4}/{r['attempts']:<4} {r['rate']:>6.1%}"
              for r in rows]
    return "\n".join(lines)


def transition_counts(demos: Demonstrations) -> dict[str, int]:
    """Successful toggles i→j (the task graph's A(i, j) counts)."""
    counts: dict[str, int] = {}
    for f, t, ok in zip(demos.seg_from, demos.seg_target, demos.seg_success):
        if ok:
            key = f"{int(f)}->{int(t)}"
            counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items()))


# --- loading --------------------------------------------------------------------------------------
def load_demonstrations(path: str | Path, elements: str | tuple[str, ...] | list[str] | None = None,
                        epsilon: float = 0.15) -> Demonstrations:
    """Read play data from disk: our .npz (Demonstrations.save), a Minari kitchen dataset
    (a directory holding data/main_data.hdf5, or that file), or a D4RL kitchen hdf5
    (top-level observations/actions/...). Kitchen datasets are mapped to our state layout for
    `elements` (default: the npz's own, or slider,cabinet) and labelled by discretizing the
    element positions: a changepoint wherever the goal state changes to one that is reached."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no demonstrations at {path}")
    if path.suffix == ".npz":
        demos = Demonstrations.load(path)
        if elements is not None and tuple(KitchenTaskSpace(elements).elements) != demos.elements:
            raise ValueError(f"{path} holds elements {','.join(demos.elements)}, not {elements}")
        return demos
    ts = KitchenTaskSpace(elements or "slider,cabinet", epsilon=epsilon)
    episodes, source = _read_kitchen_hdf5(path)
    return _label_episodes(ts, episodes, source)


def _read_kitchen_hdf5(path: Path) -> tuple[list[tuple[np.ndarray, np.ndarray]], str]:
    """[(qpos (T+1, 30), actions (T, 9))] per episode, from Minari (59-D obs) or D4RL (60-D obs)."""
    import h5py

    if path.is_dir():
        path = path / "data" / "main_data.hdf5"
    with h5py.File(path, "r") as f:
        if "observations" in f and "actions" in f:  # D4RL: one flat stream split by terminals/timeouts
            obs = np.asarray(f["observations"])
            actions = np.asarray(f["actions"])
            ends = np.zeros(len(actions), dtype=bool)
            for key in ("terminals", "timeouts"):
                if key in f:
                    ends |= np.asarray(f[key]).astype(bool)
            ends[-1] = True
            qpos = _qpos_from_obs(obs)
            episodes, start = [], 0
            for end in np.flatnonzero(ends) + 1:
                # D4RL stores no next observation; the episode's last transition is dropped.
                if end - start >= 2:
                    episodes.append((qpos[start:end], actions[start:end - 1]))
                start = end
            return episodes, "d4rl"
        episodes = []
        for name in sorted((k for k in f if k.startswith("episode_")), key=lambda k: int(k.split("_")[1])):
            ep = f[name]
            obs = ep["observations"]
            obs = np.asarray(obs["observation"] if isinstance(obs, h5py.Group) else obs)
            episodes.append((_qpos_from_obs(obs), np.asarray(ep["actions"])))
        if not episodes:
            raise ValueError(f"{path} is neither a Minari dataset (episode_* groups) nor D4RL (observations/actions)")
        return episodes, "minari"


def _qpos_from_obs(obs: np.ndarray) -> np.ndarray:
    """Full kitchen qpos (30) from a kitchen observation: FrankaKitchen-v1 / Minari 59-D
    (robot qpos 9, robot qvel 9, object qpos 21, object qvel 20) or D4RL 60-D
    (robot qpos 9, object qpos 21, goal 30)."""
    if obs.shape[1] == 59:
        return np.concatenate([obs[:, :9], obs[:, 18:39]], axis=1)
    if obs.shape[1] == 60:
        return obs[:, :30].copy()
    raise ValueError(f"kitchen observations must be 59-D (Minari) or 60-D (D4RL), not {obs.shape[1]}-D")


def _label_episodes(ts: KitchenTaskSpace, episodes: list[tuple[np.ndarray, np.ndarray]], source: str) -> Demonstrations:
    scene = KitchenScene(ts.element_specs)
    rec = _Recorder(ts)
    dt = scene.model.opt.timestep * 40
    episode_start = []
    for qpos, actions in episodes:
        episode_start.append(len(rec.actions))
        states = np.empty((len(qpos), ts.dim))
        for t, q in enumerate(qpos):
            scene.data.qpos[:] = q
            mujoco.mj_kinematics(scene.model, scene.data)
            states[t] = scene.observe(q[:9])
        # Joint velocities by finite difference (D4RL stores none; Minari's are noisy anyway).
        states[1:, ROBOT_QVEL] = np.diff(qpos[:, :9], axis=0) / dt
        labels = [ts.discretize(s) for s in states]
        current = labels[0]
        rec.changepoints.append((len(rec.actions) - 1, current))
        start = len(rec.actions)
        for t in range(len(actions)):
            nxt = labels[t + 1]
            target = nxt if nxt != current and ts.reached(states[t + 1], nxt) else current
            rec.step(states[t], actions[t], states[t + 1], current, current)
            if target != current:
                rec.segment(start, current, target, True)
                current, start = target, len(rec.actions)
        if len(rec.actions) > start:  # an unfinished stretch: no goal state reached in it
            rec.segment(start, current, current, False)
    demos = rec.finish(source=source, episode_start=episode_start)
    # A segment's target is known only at its end: reward every step for it afterwards.
    for s, e, f, t in zip(demos.seg_start, demos.seg_end, demos.seg_from, demos.seg_target):
        demos.rewards[s:e] = [ts.reward(x, int(t), int(f)) for x in demos.next_observations[s:e]]
    return demos
