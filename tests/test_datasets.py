"""Datasets come from the server's datasets folder only, and the server answers only to its own host
names. Real app (TestClient), real SQLite file, a real smoke run trained from a D4RL file — through
the API and through `dbap practice --dataset`."""
from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from app.api.application import create_app
from app.api.public import shown_dataset
from app.commands.cli import app as cli
from app.runs.recorder import Recorder
from storage import runs as run_store
from tests.api_support import SMOKE_RUN, demo_cache_dir, operator_headers, settings_for, wait_for
from tests.kitchen_files import episode_qpos, write_d4rl


def _play(path: Path) -> Path:
    """Slider play in three episodes, each ending on a timeout: enough for a smoke run's graph."""
    episodes = [episode_qpos([("slider", True), ("slider", False)], tag=0.01 * i) for i in range(3)]
    return write_d4rl(path, episodes, ["timeout"] * 3)


@pytest.fixture
def settings(tmp_path, tmp_path_factory):
    return settings_for(tmp_path, demo_cache_dir(tmp_path_factory))


@pytest.fixture
def client(settings):
    with TestClient(create_app(settings), headers=operator_headers(settings)) as c:
        yield c


def test_dataset_outside_the_folder_is_refused_alike_whether_or_not_it_exists(client, settings, tmp_path):
    folder = settings.datasets_folder
    (folder / "sub").mkdir(parents=True)
    database = Path(settings.db_url.removeprefix("sqlite:///"))
    (folder / "etc").symlink_to("/etc")
    (folder / "db.npz").symlink_to(database)
    (tmp_path / "outside.npz").write_bytes(b"PK\x03\x04")
    (folder / "out.npz").symlink_to(tmp_path / "outside.npz")
    names = [str(database), "/etc/passwd", "/proc/self/environ", "../dbap.sqlite", "../../dbap.sqlite",
             "../outside.npz", "etc/passwd", "etc/no-such-file", "db.npz", "out.npz", "sub/../../outside.npz",
             "/no/such/file.npz", "missing.npz", "sub", "", "bad\x00name.npz", "C:\\x.npz"]
    details = set()
    for name in names:
        response = client.post("/api/runs", json={**SMOKE_RUN, "dataset": name})
        assert response.status_code == 422, (name, response.text)
        details.add(response.json()["detail"].replace(repr(name), "NAME"))
    assert len(details) == 1, details  # one message: the answer tells nothing about what exists
    assert "dataset" in details.pop()
    assert client.get("/api/runs").json()["total"] == 0  # nothing started, nothing stored
    assert client.get("/api/datasets").json() == {"items": [], "total": 0}  # symlinks out are not listed


def test_the_database_is_refused_even_inside_the_datasets_folder(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory), datasets_dir=tmp_path).model_copy(
        update={"db_url": f"sqlite:///{tmp_path}/live.h5"})
    with TestClient(create_app(settings), headers=operator_headers(settings)) as c:
        refused = c.post("/api/runs", json={**SMOKE_RUN, "dataset": "live.h5"})
        assert refused.status_code == 422 and "not a dataset of this server" in refused.json()["detail"]
        assert c.get("/api/datasets").json()["total"] == 0
        assert c.get("/api/runs").json()["total"] == 0  # and the database still answers


def test_names_the_file_system_cannot_take_are_refused_and_left_out_of_the_listing(client, settings):
    folder = settings.datasets_folder
    folder.mkdir(parents=True)
    database = Path(settings.db_url.removeprefix("sqlite:///"))
    assert client.get("/api/runs").status_code == 200  # the database is open: its -wal and -shm exist
    (folder / "loop.npz").symlink_to(folder / "loop.npz")
    (folder / "a.npz").symlink_to(folder / "b.npz")
    (folder / "b.npz").symlink_to(folder / "a.npz")
    os.close(os.open(bytes(folder) + b"/\xff\xfe.npz", os.O_CREAT | os.O_WRONLY))  # a name that is not UTF-8
    for suffix in ("", "-wal", "-shm"):  # hard links: another name, the same file
        os.link(f"{database}{suffix}", folder / f"live{suffix or '-db'}.npz")
    (folder / "good.npz").write_bytes(b"PK\x03\x04")
    for name in ("\udcff\udcfe.npz", "\udcff.npz"):  # as os.walk names the file; JSON escapes the surrogates
        response = client.post("/api/runs", content=json.dumps({**SMOKE_RUN, "dataset": name}),
                               headers={"Content-Type": "application/json"})
        assert response.status_code == 422 and "dataset" in response.json()["detail"], response.text
    names = ["x" * 300 + ".npz", "d/" * 2000 + "x.npz", "loop.npz", "a.npz", "live-db.npz", "live-wal.npz",
             "live-shm.npz"]
    details = set()
    for name in names:
        response = client.post("/api/runs", json={**SMOKE_RUN, "dataset": name})
        assert response.status_code == 422, (name, response.text)
        details.add(response.json()["detail"].replace(repr(name if len(name) <= 200 else name[:200] + "…"), "NAME"))
    assert len(details) == 1, details
    listing = client.get("/api/datasets")
    assert listing.status_code == 200 and [d["name"] for d in listing.json()["items"]] == ["good.npz"]
    assert client.get("/api/runs").json()["total"] == 0


def test_upload_list_and_train_from_a_dataset(client, settings, tmp_path):
    play = _play(tmp_path / "play.hdf5").read_bytes()
    anonymous = TestClient(client.app)
    assert anonymous.post("/api/datasets", params={"name": "play.hdf5"}, content=play).status_code == 401
    created = client.post("/api/datasets", params={"name": "play.hdf5"}, content=play,
                          headers={"Content-Type": "application/octet-stream"})
    assert created.status_code == 201, created.text
    assert created.json()["name"] == "play.hdf5" and created.json()["bytes"] == len(play)
    assert client.post("/api/datasets", params={"name": "play.hdf5"}, content=play).status_code == 409
    for name in ("../play.hdf5", "a/b.hdf5", ".hidden.hdf5", "notes.txt", "x" * 300 + ".npz"):
        assert client.post("/api/datasets", params={"name": name}, content=play).status_code == 422, name
    wrong = client.post("/api/datasets", params={"name": "fake.npz"}, content=play)  # HDF5 bytes, .npz name
    assert wrong.status_code == 422 and "zip" in wrong.json()["detail"]
    assert client.post("/api/datasets", params={"name": "empty.h5"}, content=b"").status_code == 422
    listed = client.get("/api/datasets").json()
    assert [d["name"] for d in listed["items"]] == ["play.hdf5"] and listed["total"] == 1
    assert not [p for p in settings.datasets_folder.iterdir() if p.name.startswith(".upload-")]  # no leftovers

    run = client.post("/api/runs", json={**SMOKE_RUN, "dataset": "play.hdf5", "auto_reset": True})
    assert run.status_code == 201, run.text
    assert run.json()["config"]["dataset"] == "play.hdf5"  # the name it was given, not the server's path
    done = wait_for(lambda: (r := client.get(f"/api/runs/{run.json()['id']}").json())["status"]
                    in ("finished", "failed") and r, "the run to finish", timeout_s=600, every_s=0.5)
    assert done["status"] == "finished", done["error"]
    assert done["episodes"] == SMOKE_RUN["episodes"]
    edges = client.get(f"/api/runs/{done['id']}/graph").json()["edges"]
    assert {(e["source"], e["target"]): e["demo_count"] for e in edges} == {(0, 1): 3, (1, 0): 3}


def test_runs_show_their_dataset_by_its_name_in_the_folder_in_reads_events_and_exports(client, settings):
    """A run stores its dataset's full path on the server (its worker opens it), but no read shows
    it: GETs, the run's event on the bus and every file of its export name the dataset relative to
    the datasets folder, as a new run names it; a loader's error names it so too."""
    folder = settings.datasets_folder.resolve()
    stored = str(folder / "minari" / "play.hdf5")
    with client.app.state.sessions.begin() as s:
        run_id = run_store.create_run(s, {**SMOKE_RUN, "dataset": stored}).id
        run_store.update_run(s, run_id, status="failed", error=f"dataset {stored} holds elements ['cabinet']")
    seen = [client.get(f"/api/runs/{run_id}").json(), client.get("/api/runs").json()["items"][0]]
    published: list = []
    client.app.state.bus.listen(published.append)
    Recorder(client.app.state.sessions, client.app.state.bus).publish_run(run_id)  # as SSE run_status sends it
    seen.append(published[-1].data)
    for run in seen:
        assert run["config"]["dataset"] == "minari/play.hdf5"
        assert run["error"] == "dataset minari/play.hdf5 holds elements ['cabinet']"
    export = client.get(f"/api/runs/{run_id}/export")
    with zipfile.ZipFile(io.BytesIO(export.content)) as archive:
        files = {name: archive.read(name).decode() for name in archive.namelist()}
    assert json.loads(files["config.json"])["dataset"] == "minari/play.hdf5"
    assert json.loads(files["resolved_config.json"])["run"]["dataset"] == "minari/play.hdf5"
    assert json.loads(files["summary.json"])["config"]["dataset"] == "minari/play.hdf5"
    assert not [name for name, text in files.items() if str(folder) in text]  # the server's path in no file
    assert shown_dataset("/elsewhere/play.npz", folder) == "play.npz"  # outside the folder: its name alone


def test_uploads_are_bounded(tmp_path, tmp_path_factory):
    settings = settings_for(tmp_path, demo_cache_dir(tmp_path_factory), max_dataset_bytes=4096)
    with TestClient(create_app(settings), headers=operator_headers(settings)) as c:
        too_big = c.post("/api/datasets", params={"name": "big.npz"}, content=b"PK\x03\x04" + bytes(8192))
        assert too_big.status_code == 413 and "4096" in too_big.json()["detail"]
        streamed = c.post("/api/datasets", params={"name": "big.npz"},
                          content=iter([b"PK\x03\x04", bytes(3000), bytes(3000)]))  # no Content-Length
        assert streamed.status_code == 413
        assert c.get("/api/datasets").json()["total"] == 0
        assert not list(settings.datasets_folder.iterdir())


def test_practice_cli_trains_from_a_local_dataset_file(tmp_path, tmp_path_factory, monkeypatch):
    """The CLI takes any local path: the file is on the user's own machine."""
    monkeypatch.setenv("DBAP_CACHE_DIR", str(demo_cache_dir(tmp_path_factory)))
    (tmp_path / "elsewhere").mkdir()
    play = _play(tmp_path / "elsewhere" / "play.hdf5")
    out = tmp_path / "run"
    result = CliRunner().invoke(cli, ["practice", "--elements", "slider", "--preset", "smoke", "--episodes", "4",
                                      "--reset-every", "2", "--dataset", str(play), "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)  # stdout is the JSON alone: progress and human lines go to stderr
    assert summary["episodes"] == 4
    assert json.loads((out / "config.json").read_text())["dataset"] == str(play)
    assert len((out / "metrics.jsonl").read_text().splitlines()) == 4


def test_requests_for_another_host_are_refused(client, settings):
    assert client.get("/api/runs", headers={"host": "evil.example"}).status_code == 400
    assert client.get("/", headers={"host": "evil.example:8000"}).status_code == 400
    assert client.post("/api/runs", json=SMOKE_RUN, headers={"host": "evil.example"}).status_code == 400
    for host in ("127.0.0.1:8000", "localhost", "localhost:8000"):
        assert client.get("/api/info", headers={"host": host}).status_code == 200, host
    assert client.get("/api/runs").json()["total"] == 0
    named = settings.model_copy(update={"allowed_hosts": "lab-pc, lab-pc.local", "host": "10.0.0.5"})
    assert named.trusted_hosts == ["127.0.0.1", "localhost", "10.0.0.5", "lab-pc", "lab-pc.local"]
    assert "0.0.0.0" not in settings.model_copy(update={"host": "0.0.0.0"}).trusted_hosts
    assert settings.model_copy(update={"viser_url": "https://lab.example/3d/"}).viser_address(8080) == \
        "https://lab.example/3d/"
