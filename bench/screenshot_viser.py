"""The README's viser screenshot (docs/img/viser.png), made from a real practice run: a `smoke`
preset run (scripted demos, a short AWAC pretraining, then practice) with a PracticeViewer
watching it; after `--warmup` episodes one long-horizon query is drawn on the task graph and headless
Chromium photographs the page while the arm is practising.

    .venv/bin/python bench/screenshot_viser.py [--out docs/img/viser.png] [--preset smoke]
"""
from __future__ import annotations

import argparse
import io
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from app.assembly import build_loop
from app.viz import PracticeViewer
from app.viz.snapshot import capture
from core.config import RunConfig
from core.events import EpisodeEnded
from core.practice import ImmediateResetGate


def settled() -> Callable[[bytes], bool]:
    """Ready once two screenshots in a row agree on the left of the kitchen (the arm never goes
    there): the page first shows the scene washed out while its lighting and fonts load."""
    previous: list[np.ndarray] = []

    def ready(png: bytes) -> bool:
        region = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))[250:550, 150:330].astype(int)
        same = bool(previous) and np.abs(region - previous[-1]).max() <= 2
        previous.append(region)
        return same

    return ready


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img/viser.png"))
    parser.add_argument("--preset", default="smoke", choices=("smoke", "quick", "paper"))
    parser.add_argument("--elements", default="slider,cabinet")
    parser.add_argument("--warmup", type=int, default=8, help="practice episodes before the screenshot")
    args = parser.parse_args()
    torch.set_num_threads(1)

    config = RunConfig(elements=args.elements.split(","), preset=args.preset, episodes=10_000, reset_every=4,
                       auto_reset=True)
    with tempfile.TemporaryDirectory() as work:
        loop = build_loop(config, Path(work), ImmediateResetGate(), cache_dir=Path("var/cache"))
        viewer = PracticeViewer(port=0)
        viewer.start()
        viewer.watch("1", loop)
        episodes = threading.Semaphore(0)

        def practise() -> None:
            for event in loop.run():
                viewer.on_event("1", event)
                if isinstance(event, EpisodeEnded):
                    episodes.release()

        worker = threading.Thread(target=practise, daemon=True)
        worker.start()
        for _ in range(args.warmup):
            episodes.acquire()
        viewer.show_path("1", loop.long_horizon(0, loop.task_space.n_goals - 1).path)  # a query: all closed → all open
        args.out.parent.mkdir(parents=True, exist_ok=True)
        shot = capture(viewer.url, args.out, settle_s=6.0, ready=settled(), timeout_s=120.0)
        loop.request_stop()
        worker.join()  # the loop ends at the episode boundary and writes its final checkpoint
        viewer.stop()
    print(f"wrote {args.out} ({len(shot.png)} bytes); requests blocked as non-local: {len(shot.blocked)}")


if __name__ == "__main__":
    main()
