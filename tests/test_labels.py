"""Labels true to the run: the CLI bar's success is blank until an evaluation has measured it, a
run's phase only moves forward (never back to "starting" once its demos are done), and the export's
README lists exactly the files the zip holds and the fields their records have."""
from __future__ import annotations

import io
import json
import re
import zipfile

from fastapi.testclient import TestClient
from typer.testing import CliRunner

from app.api.application import create_app
from app.commands.cli import app
from app.runs.messages import Built, LoopState
from app.runs.phases import phase_of
from app.runs.recorder import store_built, store_phase
from storage import runs as run_store
from storage.db import make_engine, make_session_factory, upgrade
from tests.api_support import SMOKE_RUN, operator_headers, settings_for, wait_for
from tests.episode_rows import finished_run, random_episode, tiny_episode

FORWARD = ["queued", "starting", "demos", "pretraining", "practising", "evaluating", "finished"]


def test_the_cli_bar_shows_success_only_after_an_evaluation(tmp_path, monkeypatch):
    monkeypatch.setenv("DBAP_CACHE_DIR", str(tmp_path / "cache"))
    result = CliRunner().invoke(app, ["practice", "--elements", "slider", "--episodes", "4", "--reset-every", "2",
                                      "--preset", "smoke", "--out", str(tmp_path / "run")])
    assert result.exit_code == 0, result.output
    assert "nan" not in result.output
    evaluated = [json.loads(line)["episode"] for line in (tmp_path / "run" / "evaluations.jsonl").read_text().splitlines()]
    renders = re.findall(r"practice:[^\r\n]*?(\d+)/4 \[[^\]]*\]", result.stderr)  # the bar, on stderr
    bars = re.findall(r"practice:[^\r\n]*?\d+/4 \[[^\]]*\]", result.stderr)
    assert len(renders) == len(bars) >= 4 and evaluated, result.stderr
    before = [bar for done, bar in zip(renders, bars) if int(done) < evaluated[0]]
    assert any("resets=" in bar for bar in before), bars  # the episodes' figures are shown...
    assert not any("success=" in bar for bar in before), bars  # ...success only once measured
    success = json.loads((tmp_path / "run" / "summary.json").read_text())["success_rate"]
    assert f"success={success:.2f}" in bars[-1], bars[-3:]


def _phases_forward(phases: list[str]) -> None:
    """Each phase change goes forward in FORWARD, but for evaluating → practising (an evaluation ends)."""
    for before, after in zip(phases, phases[1:]):
        assert FORWARD.index(after) > FORWARD.index(before) or (before, after) == ("evaluating", "practising"), phases


def test_a_run_does_not_go_back_to_starting_after_its_demos(tmp_path):
    """As the server stores them: demos run to their end, the loop is built, pretraining and practice follow."""
    engine = make_engine(f"sqlite:///{tmp_path}/db.sqlite")
    upgrade(engine)
    sessions = make_session_factory(engine)
    shown = []
    with sessions.begin() as s:
        run_id = run_store.create_run(s, {"elements": ["slider"], "episodes": 4}, tmp_path / "runs").id
        run_store.transition(s, run_id, "running")
        shown.append(phase_of(run_store.get_run(s, run_id)))
        for done in (0, 3, 6):
            store_phase(s, run_id, "demos", done, 6)
            shown.append(phase_of(run_store.get_run(s, run_id)))
        store_built(s, run_id, Built(["slider closed", "slider open"], ["slider"], LoopState(0, [])))
        shown.append(phase_of(run_store.get_run(s, run_id)))
        progress = run_store.get_run(s, run_id).progress
        assert progress["took"]["demos"]["done"] == 6 and "since" not in progress  # its time taken, no pace left
        for phase in ("pretraining", "practising", "evaluating", "practising"):
            store_phase(s, run_id, phase, 1, 4)
            shown.append(phase_of(run_store.get_run(s, run_id)))
        took = run_store.get_run(s, run_id).progress["took"]
        assert took["demos"] == progress["took"]["demos"]  # not taken again when pretraining began
    engine.dispose()
    changes = [p for i, p in enumerate(shown) if i == 0 or p != shown[i - 1]]
    assert changes == ["starting", "demos", "pretraining", "practising", "evaluating", "practising"]


def test_a_served_run_moves_forward_through_its_phases(tmp_path):
    """A real run on the server, generating its demos (a cache of its own): every run_status it
    publishes shows a phase at or after the one before."""
    settings = settings_for(tmp_path, tmp_path / "cache")
    with TestClient(create_app(settings), headers=operator_headers(settings)) as client:
        phases: list[str] = []
        client.app.state.bus.listen(lambda m: m.event == "run_status" and phases.append(m.data["phase"]))
        run_id = client.post("/api/runs", json={**SMOKE_RUN, "auto_reset": True}).json()["id"]
        wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["status"] == "finished", "the run to finish", 300)
    changes = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    changes = [p for p in changes if p != "waiting_for_reset"]  # its resets, acknowledged at once
    changes = [p for i, p in enumerate(changes) if i == 0 or p != changes[i - 1]]
    assert "demos" in changes and changes.count("starting") <= 1, changes
    _phases_forward(changes)


def test_the_export_readme_lists_the_fields_its_files_hold(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, tmp_path / "cache")
    engine = make_engine(settings.db_url)
    upgrade(engine)
    elements = ["slider", "microwave"]
    with make_session_factory(engine).begin() as s:
        run_id = finished_run(s, {"elements": elements, "preset": "smoke", "episodes": 2},
                              [random_episode(elements, 1, steps=20), tiny_episode(2)], [(2, 0.5, 1.0)])
    engine.dispose()
    with TestClient(create_app(settings)) as client:
        zipped = client.get(f"/api/runs/{run_id}/export")
        assert zipped.status_code == 200, zipped.text
    with zipfile.ZipFile(io.BytesIO(zipped.content)) as archive:
        readme = archive.read("README.md").decode()
        rows = {m[0]: m[1] for m in re.findall(r"^\| ([\w./]+) \| (.*) \|$", readme, re.M) if m[0] != "file"}
        files = sorted(n for n in archive.namelist() if n != "README.md")
        assert sorted(r for r in rows if r != "checkpoint/") == files  # every file, and only those
        assert "density" not in re.findall(r"`(\w+)`", rows["episodes.jsonl"])
        checked = 0
        for name in files:
            listed = set(re.findall(r"`(\w+)`", rows[name]))
            if not listed:
                continue  # described in prose (config, summary)
            text = archive.read(name).decode()
            records = ([json.loads(line) for line in text.splitlines()] if name.endswith(".jsonl")
                       else (lambda d: d if isinstance(d, list) else [d])(json.loads(text)))
            for record in records:
                assert set(record) == listed, (name, set(record) ^ listed)
                checked += 1
        assert checked >= 8
