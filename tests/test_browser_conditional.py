"""The dashboard's reads of a run revalidate (Chromium): the UI's own `api()` (fetch in its default
cache mode) sends If-None-Match for a run it holds, the server answers 304, and the page gets the
kept JSON; once the run changed it gets the new one."""
from __future__ import annotations

import re
from pathlib import Path

import httpx

from storage.db import make_engine, make_session_factory, upgrade
from tests.api_support import ServerProcess, demo_cache_dir
from tests.episode_rows import finished_run, tiny_episode
from tests.test_browser import chromium  # Debian's headless Chromium, as the other browser tests

CONFIG = {"elements": ["slider"], "preset": "smoke", "episodes": 10, "reset_every": 5, "seed": 0}
READ = "(path) => import('/js/api.js').then((m) => m.api(path))"


def _answers(log: str, path: str) -> list[int]:
    """The statuses uvicorn's access log shows for GET `path`, in order."""
    return [int(s) for s in re.findall(rf'"GET {re.escape(path)} HTTP/1\.1" (\d{{3}})', log)]


def test_the_ui_revalidates_a_run_and_gets_304(tmp_path: Path, tmp_path_factory) -> None:
    server = ServerProcess(tmp_path / "server", demo_cache_dir(tmp_path_factory))
    engine = make_engine(server.db_url)
    upgrade(engine)
    with make_session_factory(engine).begin() as session:
        run_id = finished_run(session, CONFIG, [tiny_episode(i) for i in (1, 2)])
    engine.dispose()
    headers = server.create_token("browser")
    url = server.start()
    path = f"/api/runs/{run_id}"
    try:
        with chromium() as browser:
            page = browser.new_page()
            page.goto(f"{url}/#/runs")
            page.evaluate("(t) => localStorage.setItem('dbap.operatorToken', t)", headers["Authorization"][7:])
            first = page.evaluate(READ, f"/runs/{run_id}")
            second = page.evaluate(READ, f"/runs/{run_id}")
            assert first == second and first["episodes"] == 2
            assert httpx.patch(f"{url}{path}", json={"name": "renamed"}, headers=headers).status_code == 200
            third = page.evaluate(READ, f"/runs/{run_id}")
            assert third["name"] == "renamed"
    finally:
        server.close()
    answers = _answers(server.log(), path)
    assert answers[-3] == 200 and answers[-2] == 304 and answers[-1] == 200, answers
