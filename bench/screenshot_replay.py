"""The README's replay screenshot (docs/img/replay.png): one toggle of the scripted demonstrator's
play (the arm reaches for the slider and opens it) stored as a practice episode's replay would be
(app/runs/trajectories.py), shown in the viser view with its Episode replay controls, paused mid-way.

    .venv/bin/python bench/screenshot_replay.py [--out docs/img/replay.png] [--frame 0.6]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from app.runs.trajectories import Trajectory
from app.viz import PracticeViewer
from app.viz.replay import EpisodeReplay, OfferedReplay
from app.viz.snapshot import capture
from sim.demos import generate_demos

ELEMENTS = ["slider", "cabinet"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img/replay.png"))
    parser.add_argument("--frame", type=float, default=0.6, help="where to pause, as a share of the episode")
    args = parser.parse_args()
    demos = generate_demos(ELEMENTS, toggles=1, seed=0)
    start, end, target = int(demos.seg_start[0]), int(demos.seg_end[0]), int(demos.seg_target[0])
    states = np.concatenate([demos.observations[start:start + 1], demos.next_observations[start:end]])
    trajectory = Trajectory.of_states(states, len(ELEMENTS))
    frame = int(args.frame * (len(trajectory.frames) - 1))  # paused where the arm is at work

    def replay(run_id: str, index: int) -> OfferedReplay:
        """The episode, as the server's source builds it for the tab that asks (app/api/replays.py)."""
        return OfferedReplay(f"run {run_id} · episode {index} (replay)", EpisodeReplay(
            ELEMENTS, trajectory, target, [], [0] * 2 ** len(ELEMENTS), playing=False, frame=frame))

    viewer = PracticeViewer(port=0, replays=replay)
    viewer.start()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    shot = capture(viewer.link(viewer.url, viewer.replay_path("1", 1)), args.out, settle_s=6.0, timeout_s=120.0)
    viewer.stop()
    print(f"wrote {args.out} ({len(shot.png)} bytes, {len(trajectory.frames)} frames, stride {trajectory.stride}); "
          f"requests blocked as non-local: {len(shot.blocked)}")


if __name__ == "__main__":
    main()
