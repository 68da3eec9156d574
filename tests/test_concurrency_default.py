"""How many runs train at once when the operator does not say (`DBAP_MAX_CONCURRENT_RUNS` unset): one
core kept for the API, viser and the database, each run's worker given its torch threads, at least 1,
at most 4; and what `GET /api/info` tells the console about it and about the presets (the labels of a
queued run, of a run not evaluated yet, of Compare's failed-task budget)."""
from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app import config
from app.api.application import create_app
from app.config import Settings
from core.presets import PRESETS
from tests.api_support import settings_for


@pytest.mark.parametrize(("cores", "threads", "runs"), [(1, 1, 1), (2, 1, 1), (3, 1, 2), (16, 1, 4), (16, 4, 3), (8, 8, 1)])
def test_the_default_follows_the_cores_and_the_threads_of_a_run(monkeypatch, cores: int, threads: int, runs: int) -> None:
    monkeypatch.delenv("DBAP_MAX_CONCURRENT_RUNS", raising=False)
    monkeypatch.setattr(config, "usable_cores", lambda: cores)
    settings = Settings(torch_threads=threads)
    assert settings.max_concurrent_runs == runs
    assert settings.concurrency_reason == (f"chosen from this machine: {cores} cores, one kept for the API and the 3D "
                                           f"view, {threads} per run (DBAP_TORCH_THREADS), at most 4")


def test_a_setting_wins_and_says_so(monkeypatch) -> None:
    monkeypatch.setenv("DBAP_MAX_CONCURRENT_RUNS", "3")
    monkeypatch.setattr(config, "usable_cores", lambda: 16)
    settings = Settings()
    assert (settings.max_concurrent_runs, settings.concurrency_reason) == (3, "set by DBAP_MAX_CONCURRENT_RUNS")


def test_info_states_the_concurrency_and_each_presets_schedule(tmp_path) -> None:
    settings = settings_for(tmp_path, tmp_path / "cache", max_concurrent_runs=2)
    with TestClient(create_app(settings)) as client:
        info = client.get("/api/info").json()
    assert (info["max_concurrent_runs"], info["max_concurrent_runs_reason"]) == (2, "set by DBAP_MAX_CONCURRENT_RUNS")
    assert info["presets"] == {name: {"eval_every": p.eval_every, "max_high_level_steps": p.max_high_level_steps}
                               for name, p in PRESETS.items()}
    assert info["presets"]["smoke"] == {"eval_every": 0, "max_high_level_steps": 3}  # what the console's labels say
