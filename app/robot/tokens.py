"""The robot's token: the supervisor sends it on every call, the robot's computer keeps only its hash.

One shared secret per robot (not per operator, as the supervisor's tokens are): whoever holds it may
drive the arm. The hash file holds the sha256 hex digest alone, so a leaked file drives nothing.
"""
from __future__ import annotations

import hashlib
import hmac
import re
import secrets
from pathlib import Path

_HEX_SHA256 = re.compile(r"[0-9a-f]{64}")


def new_token() -> str:
    """A fresh random token (43 url-safe characters, 256 bits)."""
    return secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """The sha256 hex digest the robot keeps instead of the token."""
    return hashlib.sha256(token.encode()).hexdigest()


def token_matches(token: str, token_hash: str) -> bool:
    """Whether `token` hashes to `token_hash`, in constant time."""
    return hmac.compare_digest(hash_token(token), token_hash)


def read_token_hash(path: Path) -> str:
    """The hash written by `write_token_hash` (ValueError naming the file if it holds anything else)."""
    text = Path(path).read_text().strip()
    if not _HEX_SHA256.fullmatch(text):
        raise ValueError(f"{path} does not hold a robot token's sha256 hex digest "
                         "(make one with `dbap robot token create --out PATH`)")
    return text


def write_token_hash(path: Path, token_hash: str) -> None:
    """Write the hash to `path` (its folder made if needed), readable by its owner only."""
    if not _HEX_SHA256.fullmatch(token_hash):
        raise ValueError(f"not a sha256 hex digest: {token_hash!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(token_hash + "\n")
    path.chmod(0o600)
