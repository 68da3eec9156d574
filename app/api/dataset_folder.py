"""The server's datasets folder: the only files a run started over the API may learn from.

A token holder names a dataset by its path relative to the folder (`DBAP_DATASETS_DIR`, default
`var/datasets/`), or uploads one into it. Anything else — an absolute path, `..`, a symlink that
leads out of the folder, the server's own database, a name that is not a dataset file — is refused
with one message that depends only on the name, so the answer never tells whether some path exists.
The check resolves the name and stats it, and opens nothing; the database's files are recognised
by their device and inode, so no other name for them (a hard link) gets through either. The loaders
(h5py, numpy) open the file only once it passed, so they can never be pointed at the SQLite file,
whose POSIX locks closing a second handle on it would drop.

`dbap practice --dataset PATH` is not checked here: there the path is on the user's own machine."""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path, PurePosixPath

from sqlalchemy.engine import make_url

SUFFIXES = (".npz", ".hdf5", ".h5")  # what sim.demos.load_demonstrations reads as a file
UPLOAD_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")  # one plain file name, not hidden
# The first bytes of the two formats: an .npz is a zip archive; HDF5 starts with its signature.
MAGIC = {".npz": b"PK\x03\x04", ".hdf5": b"\x89HDF\r\n\x1a\n", ".h5": b"\x89HDF\r\n\x1a\n"}


class DatasetRefused(ValueError):
    """The name does not denote a dataset of this server (answered 422 with `str(error)`)."""


@dataclass(frozen=True)
class DatasetFile:
    name: str  # relative to the datasets folder, with "/" between folders
    bytes: int
    modified_at: datetime


def refusal(name: str) -> DatasetRefused:
    shown = name if len(name) <= 200 else name[:200] + "…"
    return DatasetRefused(f"dataset: {shown!r} is not a dataset of this server; name a {', '.join(SUFFIXES)} file "
                          "in its datasets folder by its relative path (GET /api/datasets lists them, "
                          "POST /api/datasets uploads one)")


def database_file(db_url: str) -> Path | None:
    """The SQLite file behind `db_url` (None for an in-memory or non-SQLite database)."""
    url = make_url(db_url)
    if url.get_backend_name() != "sqlite" or not url.database or url.database == ":memory:":
        return None
    return Path(url.database).resolve()


def _identity(path: Path) -> tuple[int, int] | None:
    """(device, inode) of the file at `path`, None if there is none."""
    try:
        stat = path.stat()
    except OSError:
        return None
    return stat.st_dev, stat.st_ino


def guarded_files(database: Path | None) -> set[tuple[int, int]]:
    """The identities of the live database's files (and its -wal, -shm, -journal): no run may read
    them under any name, a hard link or a symlink included."""
    if database is None:
        return set()
    paths = (database, *(database.with_name(database.name + s) for s in ("-wal", "-shm", "-journal")))
    return {identity for identity in map(_identity, paths) if identity is not None}


def resolve(name: str, folder: Path, database: Path | None) -> Path:
    """The absolute, symlink-free path of dataset `name` in `folder`, or DatasetRefused: also for a
    name the file system cannot take (too long, a symlink loop, not UTF-8)."""
    relative = PurePosixPath(name)
    if ("\x00" in name or "\\" in name or not _utf8(name) or relative.is_absolute() or ".." in relative.parts
            or relative.suffix.lower() not in SUFFIXES):
        raise refusal(name)
    try:
        root = folder.resolve()
        path = (root / relative).resolve(strict=True)
        found = path.is_relative_to(root) and path.is_file() and _identity(path) not in guarded_files(database)
    except (OSError, RuntimeError):  # ENAMETOOLONG, ELOOP (RuntimeError from resolve), a missing file, EACCES
        found = False
    if not found:
        raise refusal(name)
    return path


def _utf8(name: str) -> bool:
    """Whether `name` is text (a file name that was not UTF-8 comes back from os.walk with surrogates)."""
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def list_datasets(folder: Path, database: Path | None) -> list[DatasetFile]:
    """Every file in `folder` (and below) that `resolve` accepts, by name; what cannot be named
    (not UTF-8, a loop, gone meanwhile) is left out."""
    root = folder.resolve()
    found = []
    for here, dirs, files in os.walk(root):  # does not descend into symlinked folders
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for file in files:
            name = (Path(here) / file).relative_to(root).as_posix()
            try:
                found.append(describe(resolve(name, root, database), name))
            except (DatasetRefused, OSError):
                continue
    return sorted(found, key=lambda d: d.name)


def describe(path: Path, name: str) -> DatasetFile:
    stat = path.stat()
    return DatasetFile(name, stat.st_size, datetime.fromtimestamp(stat.st_mtime, timezone.utc))


def check_upload_name(name: str) -> str:
    """An upload's name: one plain file name with a dataset suffix (no folders, not hidden)."""
    if not UPLOAD_NAME.fullmatch(name) or PurePosixPath(name).suffix.lower() not in SUFFIXES:
        raise DatasetRefused(f"name: {name[:200]!r} is not a dataset file name: use up to 128 letters, digits or "
                             f"._- (starting with a letter or digit) ending in {', '.join(SUFFIXES)}")
    return name


def check_format(path: Path, name: str) -> None:
    """An upload holds what its suffix says (a zip for .npz, HDF5 for .hdf5/.h5), so a file that no
    loader could read is refused at once rather than failing a run later."""
    magic = MAGIC[PurePosixPath(name).suffix.lower()]
    with open(path, "rb") as f:
        if f.read(len(magic)) != magic:
            kind = "an .npz (zip) archive" if magic == MAGIC[".npz"] else "an HDF5 file"
            raise DatasetRefused(f"body: the upload is not {kind}, as its name {name!r} says")
