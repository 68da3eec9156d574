"""Test-session setup shared by every module."""
from __future__ import annotations

import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def _cache_outside_the_checkout(tmp_path_factory: pytest.TempPathFactory) -> None:
    """CLI commands under test cache demos and pretrained policies where DBAP_CACHE_DIR says: a
    temporary directory for the session, not the checkout's var/cache (tests that start a server
    name their own)."""
    os.environ.setdefault("DBAP_CACHE_DIR", str(tmp_path_factory.mktemp("dbap-cache")))


@pytest.fixture
def one_thread():
    """One torch thread, as a run's process has (DBAP_TORCH_THREADS, `dbap practice`): tiny networks
    run fastest so, and the CI box is shared."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
