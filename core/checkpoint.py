"""Checkpoints of a practice run: everything needed to continue after a crash.

Layout: <dir>/ep_000050/{agent.pt, replay.npz, state.json}, and <dir>/latest naming the newest one.
Each checkpoint is written into a temporary directory that is renamed into place, and `latest` is
replaced atomically, so a kill at any moment leaves the previous checkpoint intact.
"""
from __future__ import annotations

import json
import os
import shutil
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from core.replay import ReplayBuffer

KEEP = 2  # checkpoints kept on disk; older ones are deleted (the replay buffer is large)


class CheckpointError(RuntimeError):
    """A checkpoint is missing or unreadable; the run's history is untouched."""


def _replace_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """`write` a temporary file beside `path`, then rename it into place: a reader finds the old
    file or the whole new one, never half of it."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    write(tmp)
    os.replace(tmp, path)


def save_checkpoint(root: Path, name: str, agent_state: dict, replay: "ReplayBuffer", state: dict) -> Path:
    """Write one checkpoint directory `root/name` atomically and point `latest` at it."""
    root.mkdir(parents=True, exist_ok=True)
    final = root / name
    tmp = root / f".{name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    torch.save(agent_state, tmp / "agent.pt")
    replay.save(tmp / "replay.npz")
    (tmp / "state.json").write_text(json.dumps(state))
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    _replace_atomically(root / "latest", lambda tmp: tmp.write_text(final.name))
    for old in sorted(p for p in root.glob("ep_*") if p.is_dir())[:-KEEP]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def save_agent(path: Path, agent_state: dict) -> None:
    """An agent state (with whatever the caller adds) on its own, for the pretrained-policy cache,
    written atomically: a half-written file is never found in its place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _replace_atomically(path, lambda tmp: torch.save(agent_state, tmp))


def load_agent(path: Path) -> dict:
    """An agent state written by `save_agent` (CheckpointError if it is unreadable), its tensors on the
    CPU whichever device saved them: the agent's load_state_dict moves them to its own device."""
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as e:  # a corrupt file can fail in many ways (zip, pickle)
        raise CheckpointError(f"cannot read the pretrained policy {path}: {e}") from e


def latest_checkpoint(root: Path) -> Path | None:
    pointer = root / "latest"
    if not pointer.exists():
        return None
    path = root / pointer.read_text().strip()
    return path if path.is_dir() else None


def verify_checkpoint(path: Path) -> None:
    """Raise CheckpointError unless every file of the checkpoint is there and intact, without loading
    it: state.json parses and agent.pt / replay.npz (both zip archives) pass their CRC checks. Lets a
    server refuse to resume from a damaged checkpoint before it changes anything about the run."""
    path = Path(path)
    for name in ("state.json", "agent.pt", "replay.npz"):
        try:
            if name.endswith(".json"):
                json.loads((path / name).read_text())
                continue
            with zipfile.ZipFile(path / name) as archive:
                bad = archive.testzip()
            if bad is not None:
                raise ValueError(f"member {bad} fails its CRC check")
        except (OSError, ValueError, zipfile.BadZipFile) as e:
            raise CheckpointError(f"checkpoint {path} is damaged or incomplete: {name}: {e}") from e


def read_checkpoint(path: Path, replay: "ReplayBuffer") -> tuple[dict, dict]:
    """(agent state dict, loop state) of a checkpoint; fills `replay` in place."""
    try:
        state = json.loads((path / "state.json").read_text())
        agent_state = torch.load(path / "agent.pt", weights_only=True, map_location="cpu")
        replay.load(path / "replay.npz")
    except Exception as e:  # a corrupt file can fail in many ways (zip, pickle, json, shapes)
        raise CheckpointError(f"cannot restore checkpoint {path}: {e}") from e
    return agent_state, state
