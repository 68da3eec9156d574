"""The operator's console in a real browser: flag and note an episode, show the flagged ones, replay
one in the viser 3D view, download a run's zip, and compare runs' curves. One real `dbap serve`
(with viser) and one headless Chromium for the module; the runs are rows written as the server
writes them (tests/episode_rows.py), so no run trains here."""
from __future__ import annotations

import io
import re
import zipfile
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Browser, Page, expect
from playwright.sync_api import Error as PlaywrightError

from app.runs.phases import progress_fields, with_pause
from core.graph import TaskGraph
from storage import records
from storage import runs as run_store
from storage.db import make_engine, make_session_factory, upgrade
from storage.models import utcnow
from tests.api_support import wait_for
from tests.episode_rows import finished_run, random_episode, renumbered
from tests.test_browser import chromium, plotted, running_server

pytestmark = pytest.mark.timeout(300)
ELEMENTS = ["slider", "cabinet"]
VISER_MS = 60_000  # viser's page loads its client bundle and connects on loaded cores


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[tuple[str, str, list[int], str]]:
    """The server's URL, an operator token, two finished runs' ids and the database's URL."""
    data_dir = tmp_path_factory.mktemp("console")
    db_url = f"sqlite:///{data_dir / 'db.sqlite'}"
    engine = make_engine(db_url)
    upgrade(engine)
    episode = random_episode(ELEMENTS, steps=60)
    with make_session_factory(engine).begin() as s:
        runs = [finished_run(s, {"elements": ELEMENTS, "preset": "smoke", "episodes": 3, "seed": seed},
                             [renumbered(episode, 1), renumbered(episode, 2, entropy=0.5 + seed / 4),
                              random_episode(ELEMENTS, index=3, steps=60, seed=seed)],
                             [(0, 0.25 * seed, 6.0 - seed), (3, 0.5 + 0.25 * seed, 4.0 - seed)]) for seed in (0, 1)]
    engine.dispose()
    with running_server(data_dir, viser=True) as (url, token):
        yield url, token, runs, db_url


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with chromium() as b:
        yield b


@pytest.fixture
def page(browser: Browser, server) -> Iterator[Page]:
    """A fresh tab with the operator's token given; fails the test on any page error."""
    url, token, _, _ = server
    context = browser.new_context(viewport={"width": 1280, "height": 900}, accept_downloads=True)
    context.add_init_script(f"localStorage.setItem('dbap.operatorToken', {token!r})")
    tab = context.new_page()
    errors: list[str] = []
    tab.on("pageerror", lambda error: errors.append(str(error)))
    yield tab
    context.close()
    assert errors == []


def test_an_operator_flags_notes_filters_replays_and_downloads(page: Page, server, tmp_path: Path) -> None:
    url, _, (run_id, _), _ = server
    page.goto(f"{url}/#/runs/{run_id}")
    rows = page.get_by_test_id("episode-row")
    expect(rows).to_have_count(3)
    second = page.locator('[data-testid="episode-row"][data-episode="2"]')
    second.get_by_test_id("episode-flag").click()
    expect(second.get_by_test_id("episode-flag")).to_have_attribute("aria-pressed", "true")
    second.get_by_test_id("episode-note").fill("gripper slipped")
    second.get_by_test_id("episode-note").press("Enter")
    stored = wait_for(lambda: (e := httpx.get(f"{url}/api/runs/{run_id}/episodes/2").json())["note"] and e,
                      "the note to be saved", timeout_s=30)
    assert (stored["flagged"], stored["note"]) == (True, "gripper slipped")

    entropy = page.get_by_test_id("entropy-plot")  # the run page's curve answers hover too
    entropy.scroll_into_view_if_needed()
    box = entropy.get_by_test_id("plot-hit").bounding_box()
    page.mouse.move(box["x"] + box["width"] - 2, box["y"] + box["height"] / 2)
    expect(entropy.get_by_test_id("plot-tip")).to_contain_text("episode 3")

    page.get_by_test_id("flagged-filter").check()
    expect(rows).to_have_count(1)
    expect(page.get_by_test_id("flagged-count")).to_have_text("1 flagged episode")
    page.get_by_test_id("flagged-filter").uncheck()
    expect(rows).to_have_count(3)

    replay = page.locator('[data-testid="episode-row"][data-episode="3"]').get_by_test_id("episode-replay")
    expect(replay).to_be_visible()  # the server runs viser
    viser_url = httpx.get(f"{url}/api/info").json()["viser_url"]
    with page.expect_popup() as opened:
        replay.click()
    viser = opened.value
    viser.wait_for_load_state()
    assert viser.url.startswith(viser_url)
    expect(viser.get_by_text("Episode replay")).to_be_visible(timeout=VISER_MS)
    expect(viser.get_by_text(f"run {run_id} · episode 3 (replay)").first).to_be_visible(timeout=VISER_MS)
    assert wait_for(lambda: _stroke_pixels(viser) > 15 or None, "the replay tab to draw the run's entropy curve",
                    timeout_s=60)
    viser.close()

    page.get_by_test_id("export-checkpoint").check()
    assert page.get_by_test_id("export-link").get_attribute("href") == f"/api/runs/{run_id}/export?checkpoint=true"
    page.get_by_test_id("export-checkpoint").uncheck()
    with page.expect_download() as downloaded:
        page.get_by_test_id("export-link").click()
    saved = tmp_path / "run.zip"
    downloaded.value.save_as(saved)
    assert downloaded.value.suggested_filename == f"dbap-run-{run_id}.zip"
    with zipfile.ZipFile(io.BytesIO(saved.read_bytes())) as archive:
        assert "episodes.jsonl" in archive.namelist() and b"gripper slipped" in archive.read("episodes.jsonl")


ENTROPY_STROKE = (0xE0, 0x57, 0x2C)  # app/viz/plots.py: the entropy curve's colour


def _stroke_pixels(viser: Page) -> int:
    """Pixels of the entropy curve's colour in the plotting area of the first uPlot chart of a viser
    tab's panel (its top 80 %: the legend's swatch below is that colour too; an empty chart has
    none), read from the chart's 2D canvas itself (a screenshot of a tab busy drawing its kitchen in
    software can take longer than the check may wait)."""
    try:
        return viser.evaluate("""([r, g, b]) => {
            const canvas = document.querySelector(".uplot canvas");
            if (!canvas || !canvas.width) return 0;
            const { data } = canvas.getContext("2d").getImageData(0, 0, canvas.width, Math.floor(canvas.height * 0.8));
            let n = 0;
            for (let i = 0; i < data.length; i += 4) {
              if (Math.abs(data[i] - r) + Math.abs(data[i + 1] - g) + Math.abs(data[i + 2] - b) < 40 && data[i + 3] > 200) n++;
            }
            return n; }""", list(ENTROPY_STROKE))
    except PlaywrightError:  # the page is navigating or the chart is being replaced
        return 0


def _redirect(address: str) -> str:
    """Where a link of the API sends the browser (a GET without a token, as any browser makes it)."""
    response = httpx.get(address, follow_redirects=False)
    assert response.status_code == 307, response.text
    return response.headers["location"]


def _viser_tab(browser: Browser, address: str) -> Page:
    """A viser tab of its own (a browser context: another operator's browser) opened at `address`."""
    tab = browser.new_context(viewport={"width": 1280, "height": 800}).new_page()
    tab.goto(address)
    return tab


def test_every_viser_tab_shows_its_own_run(browser: Browser, server) -> None:
    """Two operators' viser tabs: one opened by a replay link, one by a finished run's 3D link (no
    scene: it says so). A plain GET of the 3D link, with no token, and the first tab's picking move
    neither of the others."""
    url, _, (first, second), _ = server
    replay = _viser_tab(browser, _redirect(f"{url}/api/runs/{first}/episodes/3/replay"))
    waiting = _viser_tab(browser, _redirect(f"{url}/api/runs/{second}/view"))
    try:
        label = f"run {first} · episode 3 (replay)"
        expect(replay.get_by_text(label).first).to_be_visible(timeout=VISER_MS)
        expect(waiting.get_by_text(f"Run {second} has no 3D scene yet", exact=False)).to_be_visible(timeout=VISER_MS)
        _redirect(f"{url}/api/runs/{first}/view")  # changes nothing anyone sees
        toggle = replay.locator("button", has_text=re.compile(r"^(Pause|Play)$"))  # paused or played to its end
        expect(toggle).to_be_visible(timeout=VISER_MS)
        was = toggle.inner_text()
        toggle.dispatch_event("click", timeout=VISER_MS)  # a tab drawing in software is never "stable" to click
        expect(toggle).to_have_text("Play" if was == "Pause" else "Pause", timeout=VISER_MS)
        expect(waiting.get_by_text(f"Run {second} has no 3D scene yet", exact=False)).to_be_visible()
        expect(waiting.get_by_text("Episode replay")).to_have_count(0)
        expect(replay.get_by_text(label).first).to_be_visible()
    finally:
        replay.context.close()
        waiting.context.close()


def test_paused_and_finished_runs_read_true(page: Page, server) -> None:
    """A run paused 60 s into its pretraining reads paused there, at its count, its elapsed time
    (40 s: 100 s since it started, less the pause) standing still; a finished run says how long it took."""
    url, _, _, db_url = server
    t = utcnow()
    pretraining = progress_fields(None, "pretraining", 120, 400, t - timedelta(seconds=80))
    engine = make_engine(db_url)
    with make_session_factory(engine).begin() as s:  # written after start-up, as a live server writes them
        paused = run_store.create_run(s, {"elements": ELEMENTS, "preset": "smoke", "episodes": 200}).id
        run_store.transition(s, paused, "running", started_at=t - timedelta(seconds=100))
        run_store.transition(s, paused, "paused", progress=with_pause(pretraining, paused=True, now=t - timedelta(seconds=60)))
        ended = run_store.create_run(s, {"elements": ELEMENTS, "preset": "smoke", "episodes": 3}).id
        run_store.transition(s, ended, "running", started_at=t - timedelta(seconds=90))
        run_store.transition(s, ended, "finished", finished_at=t - timedelta(seconds=15))
    engine.dispose()
    page.goto(f"{url}/#/runs/{paused}")
    expect(page.get_by_test_id("progress-label")).to_have_text("Paused · Pretraining on demonstrations")
    expect(page.get_by_test_id("run-phase")).to_have_text("paused in pretraining 120 / 400 updates")
    expect(page.get_by_test_id("run-progress")).to_contain_text("120 / 400 · 40 s so far, paused")
    page.wait_for_timeout(2500)  # the page ticks once a second: a paused run's clock stands
    expect(page.get_by_test_id("run-elapsed")).to_have_text("40 s")
    page.goto(f"{url}/#/runs/{ended}")
    expect(page.get_by_test_id("run-progress")).to_contain_text("took 1 min 15 s")
    page.goto(f"{url}/#/runs")
    expect(page.locator(f'[data-testid="run-row"][data-run-id="{ended}"]')).to_contain_text("took 1 min 15 s")
    expect(page.locator(f'[data-testid="run-row"][data-run-id="{paused}"]').get_by_test_id("run-phase")).to_have_text(
        "paused in pretraining 120 / 400 updates")


def _run_with_a_cut_graph(db_url: str) -> int:
    """A finished run (it practised one episode) whose task graph only goes 0 ⇄ 1, labelled."""
    engine = make_engine(db_url)
    with make_session_factory(engine).begin() as s:
        run_id = run_store.create_run(s, {"elements": ELEMENTS, "preset": "smoke", "episodes": 3,
                                          "graph_weights": "learned"}).id
        run_store.transition(s, run_id, "running")
        run_store.transition(s, run_id, "finished", episodes=1, goal_labels=[f"state {g}" for g in range(4)])
        records.set_graph_edges(s, run_id, TaskGraph.from_goal_sequence([0, 1, 0], 4).edges())
    engine.dispose()
    return run_id


def test_executing_toward_an_unreachable_goal_is_refused_on_the_page(page: Page, server) -> None:
    """A run whose task graph never leaves 0 ⇄ 1: "Execute in simulation" toward state 3 shows the
    server's 409, word for word what "Plan path" shows, and starts no job."""
    url, _, _, db_url = server
    page.goto(f"{url}/#/runs/{_run_with_a_cut_graph(db_url)}")
    page.get_by_test_id("query-goal").select_option("3")
    page.get_by_test_id("plan-button").click()
    planned = page.get_by_test_id("query-error")
    expect(planned).to_contain_text("of run")
    refusal = planned.text_content()
    page.get_by_test_id("query-goal").select_option("1")
    page.get_by_test_id("plan-button").click()
    expect(page.get_by_test_id("plan-path")).to_be_visible()  # the panel now shows a plan, not the refusal
    page.get_by_test_id("query-goal").select_option("3")
    page.get_by_test_id("execute-button").click()
    expect(page.get_by_test_id("query-error")).to_have_text(refusal)
    expect(page.get_by_test_id("query-outcome")).to_have_count(0)


def test_on_a_phone_tables_scroll_sideways_and_edge_labels_sit_above_edges(browser: Browser, server) -> None:
    """A 390 px wide phone: the page itself does not scroll sideways (nothing is cut off past its
    edge), the runs list is a card per run, the episodes table scrolls in its own box, and the task
    graph's labels are drawn after (above) every edge."""
    url, _, (run_id, _), db_url = server
    graphed = _run_with_a_cut_graph(db_url)
    phone = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True).new_page()
    try:
        phone.goto(f"{url}/#/runs")  # the runs list: a card per run, one labelled line per column
        expect(phone.get_by_test_id("runs-table")).to_be_visible()
        assert phone.evaluate("document.documentElement.scrollWidth") <= 390
        assert phone.get_by_test_id("runs-table").locator("thead").evaluate("(el) => getComputedStyle(el).display") == "none"
        card = phone.get_by_test_id("run-row").first
        assert card.bounding_box()["width"] <= 390
        assert card.locator("td[data-label]").evaluate_all(
            "(cells) => cells.every((c) => getComputedStyle(c).display === 'block')")
        phone.goto(f"{url}/#/runs/{run_id}")
        expect(phone.get_by_test_id("episodes-table")).to_be_visible()
        assert phone.evaluate("document.documentElement.scrollWidth") <= 390
        box = phone.get_by_test_id("episodes-table").locator("xpath=..")
        assert box.evaluate("(el) => getComputedStyle(el).overflowX") == "auto"
        assert box.evaluate("(el) => el.scrollWidth > el.clientWidth"), "episodes-table fits: nothing to scroll"
        phone.goto(f"{url}/#/runs/{graphed}")
        graph = phone.get_by_test_id("task-graph")
        expect(graph.get_by_test_id("graph-edge").first).to_be_attached()
        assert graph.evaluate("""(svg) => { const labels = svg.querySelector('.edge-labels');
            return [...svg.querySelectorAll('.edge')].every((edge) =>
              edge.compareDocumentPosition(labels) & Node.DOCUMENT_POSITION_FOLLOWING); }""")
    finally:
        phone.context.close()


def test_the_form_states_what_a_preset_took_on_this_machine(page: Page, server) -> None:
    """A finished quick run whose play took 19 min and pretraining 9: the form's quick preset says so,
    naming the run; the smoke preset, never run here to its phases' end, keeps the constants."""
    url, _, _, db_url = server
    engine = make_engine(db_url)
    with make_session_factory(engine).begin() as s:
        quick = run_store.create_run(s, {"elements": ELEMENTS, "preset": "quick", "episodes": 200}).id
        run_store.transition(s, quick, "running")
        took = {"demos": {"s": 1140.0, "done": 1500}, "pretraining": {"s": 545.0, "done": 60_000}}
        run_store.transition(s, quick, "finished", progress={"took": took})
    engine.dispose()
    page.goto(f"{url}/#/new")
    expect(page.get_by_test_id("preset-cost")).to_have_text(
        f"On this machine: 19 min of scripted play and 9 min 5 s of pretraining before practice starts (run #{quick}); "
        "a few minutes once the play and the pretrained policy of these elements and this seed are cached.")
    page.get_by_test_id("input-preset").select_option("smoke")
    expect(page.get_by_test_id("preset-cost")).to_contain_text("Finishes in seconds")


def test_an_operator_compares_two_runs(page: Page, server) -> None:
    url, token, runs, _ = server
    named = httpx.patch(f"{url}/api/runs/{runs[0]}", json={"name": "seed-zero baseline"},
                        headers={"Authorization": f"Bearer {token}"})
    assert named.status_code == 200, named.text
    page.goto(f"{url}/#/runs")
    compare = page.get_by_test_id("compare-runs")
    expect(compare).to_be_disabled()
    for run_id in runs:
        page.locator(f'[data-testid="run-row"][data-run-id="{run_id}"]').get_by_test_id("compare-pick").check()
    expect(compare).to_have_text("Compare 2")
    compare.click()
    expect(page).to_have_url(re.compile(rf"#/compare\?runs={runs[0]},{runs[1]}$"))
    for plot in ("compare-success", "compare-path-length", "compare-entropy"):
        expect(page.get_by_test_id(plot).get_by_test_id("overlay-series")).to_have_count(2)
        expect(page.get_by_test_id(plot).locator(".legend span")).to_have_count(2)
    success = plotted(page.get_by_test_id("compare-success"))["series"]
    assert [(one["markers"], one["points"]) for one in success] == [(True, 2), (True, 2)]  # 4 evaluations, each marked
    legend = page.get_by_test_id("compare-entropy").locator(".legend span")
    expect(legend.first).to_contain_text(f"#{runs[0]} · seed-zero baseline")  # named runs go by their names
    dashes = [one["dash"] for one in plotted(page.get_by_test_id("compare-entropy"))["series"]]
    assert not dashes[0] and dashes[1] and dashes[1] != dashes[0]  # equal curves stay apart
    assert legend.evaluate_all("(spans) => spans.map((s) => s.dataset.dash)")[0] == "none"

    # The curves answer the pointer: values on hover, drag to zoom, double-click back; smoothing.
    entropy = page.get_by_test_id("compare-entropy")
    entropy.scroll_into_view_if_needed()
    box = entropy.get_by_test_id("plot-hit").bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] / 2)
    tip = entropy.get_by_test_id("plot-tip")
    expect(tip).to_be_visible()
    expect(tip).to_contain_text(re.compile(r"episode \d"))
    expect(tip).to_contain_text(f"#{runs[0]} · seed-zero baseline")
    expect(tip).to_contain_text(f"#{runs[1]} ·")
    page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + 20)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.8, box["y"] + 20, steps=5)
    page.mouse.up()
    unzoom = entropy.get_by_test_id("plot-unzoom")
    expect(unzoom).to_contain_text("Reset zoom (episodes")
    entropy.get_by_test_id("plot-hit").dblclick()
    expect(unzoom).to_have_count(0)
    entropy.get_by_test_id("plot-smooth").check()
    expect(entropy).to_have_attribute("data-raw", "2")  # the raw curves stay, faint, under the averages
    labels = [one["label"] for one in plotted(entropy)["series"]]
    assert len(labels) == 4 and labels[2:] == [f"{label} (raw)" for label in labels[:2]]
    page.goto(f"{url}/#/compare?runs={runs[0]}")
    expect(page.get_by_test_id("compare-error")).to_contain_text("Pick 2 to 6 runs")
