"""Kitchen dataset files in the two layouts `sim.demos.load_demonstrations` reads besides our .npz —
Minari (one `episode_<i>` group per episode) and D4RL (one flat stream split by `terminals` and
`timeouts`) — written from element trajectories in qpos, with the rewards, terminations,
truncations and timeouts those formats carry."""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from sim.scene import INIT_QPOS

QPOS = {"slider": (19, 0.37), "cabinet": (21, 1.45)}  # qpos index, open value (sim/elements.py)


def episode_qpos(moves: list[tuple[str, bool]], start: dict[str, bool] | None = None, steps: int = 12,
                 hold: int = 4, tag: float = 0.0) -> np.ndarray:
    """qpos (T+1, 30) of one episode: from `start` (element → open), each move takes its element to
    open/closed over `steps` steps after `hold` still ones; the first arm joint carries `tag`, so a
    test can tell the episodes apart."""
    q = INIT_QPOS.copy()
    for element, is_open in (start or {}).items():
        index, value = QPOS[element]
        q[index] = value if is_open else 0.0
    rows = [q.copy()]
    for element, is_open in moves:
        index, value = QPOS[element]
        rows += [q.copy() for _ in range(hold)]
        for x in np.linspace(q[index], value if is_open else 0.0, steps + 1)[1:]:
            q[index] = x
            rows.append(q.copy())
    qpos = np.array(rows)
    qpos[:, 0] = tag
    return qpos


def write_minari(folder: Path, episodes: list[np.ndarray]) -> Path:
    """A Minari dataset folder (data/main_data.hdf5): 59-D observations (robot qpos, robot qvel, object
    qpos, object qvel) in an `observations/observation` group, T actions, rewards, terminations and
    truncations; each episode ends truncated, the last one terminated."""
    (folder / "data").mkdir(parents=True)
    with h5py.File(folder / "data" / "main_data.hdf5", "w") as f:
        for i, qpos in enumerate(episodes):
            obs = np.zeros((len(qpos), 59))
            obs[:, :9], obs[:, 18:39] = qpos[:, :9], qpos[:, 9:]
            steps = len(qpos) - 1
            ep = f.create_group(f"episode_{i}")
            ep.create_group("observations").create_dataset("observation", data=obs)
            ep["actions"] = np.full((steps, 9), 0.01 * i)
            ep["rewards"] = np.ones(steps)  # the format's own reward: the loader computes ours instead
            last = i == len(episodes) - 1
            ep["terminations"] = np.eye(1, steps, steps - 1, dtype=bool)[0] & last
            ep["truncations"] = np.eye(1, steps, steps - 1, dtype=bool)[0] & (not last)
    return folder


def write_d4rl(path: Path, episodes: list[np.ndarray], ends: list[str]) -> Path:
    """A D4RL kitchen hdf5: the episodes' 60-D observations (qpos 30, then the goal) one after the other;
    episode i ends with `ends[i]`: "timeout" (timeouts[t] set), "terminal" (terminals[t]) or "eof"."""
    obs = np.concatenate([np.pad(q, ((0, 0), (0, 30))) for q in episodes])
    n = len(obs)
    terminals, timeouts = np.zeros(n, bool), np.zeros(n, bool)
    last = np.cumsum([len(q) for q in episodes]) - 1
    for end, how in zip(last, ends):
        {"timeout": timeouts, "terminal": terminals, "eof": np.zeros(n, bool)}[how][end] = True
    with h5py.File(path, "w") as f:
        f["observations"], f["actions"] = obs, np.zeros((n, 9))
        f["rewards"] = np.ones(n)
        f["terminals"], f["timeouts"] = terminals, timeouts
    return path
