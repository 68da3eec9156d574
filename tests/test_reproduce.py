"""`dbap reproduce`: the idealized suites assert the paper's qualitative claims, every other
suite runs in smoke form through the real practice loop and a real SQLite file, and the outputs are
the same whichever way the units ran (in process, worker processes, Ray) and however often resumed."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from app.reproduce import SUITES, ReproduceError, UnitContext, run_suite
from app.reproduce.provenance import code_commit
from app.reproduce.suites import paired_keys, units
from core.density import max_entropy_bits
from tests.api_support import local_ray

METRICS = {"success_rate", "path_length", "human_resets", "final_entropy"}


@pytest.fixture(scope="module")
def ctx(tmp_path_factory) -> UnitContext:
    root = tmp_path_factory.mktemp("reproduce")
    return UnitContext(db_url=f"sqlite:///{root / 'dbap.sqlite'}", runs_dir=root / "runs", demo_cache=root / "demos")


PROVENANCE = {"eval_trials", "commit", "made_at", "unit_commits"}


def check_shape(document: dict, suite: str, preset: str, seeds: list[int]) -> None:
    spec = SUITES[suite]
    optional = ({"paired", "paired_seeds"} if spec.paired else set()) | ({"skills"} if spec.edges else set())
    assert {"suite", "preset", "seeds", "methods"} | PROVENANCE <= set(document) <= (
        {"suite", "preset", "seeds", "methods"} | PROVENANCE | optional)
    assert (document["suite"], document["preset"], document["seeds"]) == (suite, preset, seeds)
    assert document["commit"] == code_commit() and re.fullmatch(r"[0-9a-f]{40}(-dirty)?", document["commit"])
    assert datetime.fromisoformat(document["made_at"]).utcoffset() == timedelta(0)
    method_seeds = {key: document.get("paired_seeds", seeds) if key in paired_keys(spec) else seeds
                    for key in document["methods"]}
    assert sum(document["unit_commits"].values()) == sum(len(s) for s in method_seeds.values())
    assert document["methods"]
    for key, metrics in document["methods"].items():
        assert metrics and set(metrics) <= METRICS
        n = len(method_seeds[key])
        for name, summary in metrics.items():
            pooled = {"successes", "tasks", "wilson95"} if name == "success_rate" and document["eval_trials"] else set()
            assert set(summary) == {"mean", "std", "per_seed"} | pooled and len(summary["per_seed"]) == n
            assert summary["mean"] == pytest.approx(sum(summary["per_seed"]) / n)
            if pooled:  # every task of every seed's last evaluation, pooled
                low, high = summary["wilson95"]
                assert 0 <= low <= summary["successes"] / summary["tasks"] <= high <= 1


def seeded_part(path) -> dict:
    """A SUITE.json without `made_at`: what must not depend on how or when the units ran."""
    document = json.loads(path.read_text())
    document.pop("made_at")
    return document


def test_chain_graph_search_entropy_beats_the_random_walk(tmp_path, ctx):
    outcome = run_suite("chain", seeds=[0, 1, 2], preset="smoke", out=tmp_path, ctx=ctx, progress=False)
    document = json.loads(outcome.json_path.read_text())
    check_shape(document, "chain", "smoke", [0, 1, 2])
    graph, walk = (document["methods"][m]["final_entropy"]["per_seed"] for m in ("graph_search", "random_walk"))
    assert all(g > w for g, w in zip(graph, walk))  # the paper's chain-MDP figure
    assert all(g <= max_entropy_bits(32) + 1e-9 for g in graph)
    assert "graph_search" in outcome.markdown_path.read_text()
    assert [p.name for p in outcome.plots] == ["chain_entropy.png"] and outcome.plots[0].read_bytes()[:4] == b"\x89PNG"


def test_ideal_graph_search_paths_are_no_longer_than_bc(tmp_path, ctx):
    outcome = run_suite("ideal", seeds=[0, 1, 2], preset="quick", out=tmp_path, ctx=ctx, progress=False)
    document = json.loads(outcome.json_path.read_text())
    check_shape(document, "ideal", "quick", [0, 1, 2])
    methods = document["methods"]
    for k in (2, 3):
        graph, bc = methods[f"graph_search_{k}el"]["path_length"], methods[f"bc_{k}el"]["path_length"]
        assert all(g <= b for g, b in zip(graph["per_seed"], bc["per_seed"]))  # the BC-vs-graph ablation
        assert graph["mean"] == pytest.approx(k)  # shortest paths on the k-cube
        assert methods[f"graph_search_{k}el"]["success_rate"]["mean"] == 1.0
    assert bc["mean"] > graph["mean"]  # with 3 elements BC's cycles show


def test_resume_skips_finished_units_and_reruns_a_missing_one(tmp_path, ctx):
    first = run_suite("chain", seeds=[0, 1], preset="smoke", out=tmp_path, ctx=ctx, progress=False)
    document = seeded_part(first.json_path)
    assert len(first.ran) == 4 and not first.skipped
    again = run_suite("chain", seeds=[0, 1], preset="smoke", out=tmp_path, ctx=ctx, progress=False)
    assert not again.ran and len(again.skipped) == 4 and seeded_part(again.json_path) == document
    (tmp_path / "chain" / "units" / "smoke-random_walk-seed1.json").unlink()
    third = run_suite("chain", seeds=[0, 1], preset="smoke", out=tmp_path, ctx=ctx, progress=False)
    assert third.ran == ["smoke-random_walk-seed1"] and seeded_part(third.json_path) == document


def _make_stale(unit_file, engine_url: str | None = None) -> None:
    """Stamp a unit's file (and its run in the database) with a commit this repository does not have:
    as a unit of older code looks to `--rerun-stale`."""
    stored = json.loads(unit_file.read_text())
    unit_file.write_text(json.dumps({**stored, "commit": "0" * 40}))
    if engine_url is not None:
        from storage.db import make_engine, make_session_factory
        from storage.models import Run

        engine = make_engine(engine_url)
        with make_session_factory(engine)() as s:
            run = s.get(Run, stored["run_id"])
            run.summary = {**run.summary, "commit": "0" * 40}
            s.commit()
        engine.dispose()


def test_rerun_stale_runs_again_the_units_older_code_made(tmp_path, ctx):
    """By default a resumed suite reuses every unit whose config matches; with rerun_stale only those made
    at or after the learning code's last commit, from the unit files and the database alike."""
    run_suite("chain", seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, progress=False)
    _make_stale(tmp_path / "chain" / "units" / "smoke-random_walk-seed0.json")
    assert not run_suite("chain", seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, progress=False).ran
    again = run_suite("chain", seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, progress=False, rerun_stale=True)
    assert again.ran == ["smoke-random_walk-seed0"] and again.skipped == ["smoke-graph_search-seed0"]
    assert json.loads(again.json_path.read_text())["unit_commits"] == {code_commit(): 2}

    practice = dict(seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, methods=["offline_rl"], progress=False)
    first = run_suite("real3", **practice)
    unit_file = tmp_path / "real3" / "units" / "smoke-offline_rl-seed0.json"
    stale_run = json.loads(unit_file.read_text())["run_id"]
    _make_stale(unit_file, ctx.db_url)
    assert not run_suite("real3", **practice).ran  # found, older code and all
    assert run_suite("real3", **practice, rerun_stale=True).ran == first.ran
    fresh = json.loads(unit_file.read_text())
    assert fresh["commit"] == code_commit() and fresh["run_id"] != stale_run
    unit_file.unlink()  # from the database now: the older, stale run is passed over for the current one
    assert not run_suite("real3", **practice, rerun_stale=True).ran
    assert json.loads(unit_file.read_text())["run_id"] == fresh["run_id"]


def test_two_worker_processes_give_the_same_json_as_one(tmp_path, ctx):
    serial = run_suite("chain", seeds=[0, 1], preset="smoke", out=tmp_path / "serial", ctx=ctx, progress=False)
    parallel = run_suite("chain", seeds=[0, 1], preset="smoke", out=tmp_path / "parallel", ctx=ctx, workers=2,
                         progress=False)
    assert seeded_part(parallel.json_path) == seeded_part(serial.json_path)


def test_ray_tasks_give_the_same_json(tmp_path, ctx):
    pytest.importorskip("ray")  # the optional extra `ray`
    serial = run_suite("ideal", seeds=[0, 1], preset="smoke", out=tmp_path / "serial", ctx=ctx, progress=False)
    with local_ray():
        remote = run_suite("ideal", seeds=[0, 1], preset="smoke", out=tmp_path / "ray", ctx=ctx, ray_address="auto",
                           progress=False)
    assert seeded_part(remote.json_path) == seeded_part(serial.json_path)


def test_missing_ray_is_a_clear_error(tmp_path, ctx, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the extra were not installed
    with pytest.raises(ReproduceError, match=r"pip install 'dbap\[ray\]'"):
        run_suite("chain", seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, ray_address="auto", progress=False)


@pytest.mark.parametrize("args, flag", [(["nope"], "SUITE"), (["chain", "--preset", "huge"], "--preset"),
                                        (["sim2", "--methods", "dbap,magic"], "--methods"),
                                        (["ondemand", "--settings", "2el,4el"], "--settings"),
                                        (["chain", "--workers", "2", "--ray", "auto"], "--ray"),
                                        (["sim2", "--eval-trials", "21"], "--eval-trials"), ([], "SUITE"),
                                        (["chain", "--seeds", "two"], "--seeds"), (["chain", "--seeds", "0"], "--seeds"),
                                        (["chain", "--seeds", "3-1"], "--seeds"), (["chain", "--seeds", "1,1"], "--seeds"),
                                        (["chain", "--seeds", "99-100"], "--seeds"),
                                        (["chain", "--paired-seeds", "5"], "--paired-seeds"),
                                        (["sim2", "--paired-seeds", "five"], "--paired-seeds"),
                                        (["sim2", "--seeds", "3", "--paired-seeds", "1-4"], "--paired-seeds")])
def test_cli_rejects_bad_input_naming_the_flag(tmp_path, args, flag):
    from app.commands.cli import app

    result = CliRunner().invoke(app, ["reproduce", *args, "--out", str(tmp_path), "--db", f"sqlite:///{tmp_path}/x.db"])
    assert result.exit_code == 2 and flag in result.output and "Traceback" not in result.output


@pytest.mark.parametrize("text, seeds", [("3", [0, 1, 2]), ("2-2", [2]), ("3-4", [3, 4]), ("2,0", [0, 2])])
def test_seeds_are_a_count_a_range_or_a_list(text, seeds):
    from app.commands.reproduce import parse_seeds

    assert parse_seeds(text) == seeds


def test_cli_runs_a_suite(tmp_path):
    from app.commands.cli import app

    result = CliRunner().invoke(app, ["reproduce", "ideal", "--seeds", "1-1", "--preset", "smoke", "--out", str(tmp_path),
                                      "--db", f"sqlite:///{tmp_path}/x.db", "--rerun-stale"])
    assert result.exit_code == 0, result.output
    check_shape(json.loads((tmp_path / "ideal.json").read_text()), "ideal", "smoke", [1])
    assert (tmp_path / "ideal.md").exists() and (tmp_path / "ideal_path_length.png").exists()


# -- the practice suites, smoke form: the real loop, the real kitchen, the real database ---------------

def stored_runs(ctx: UnitContext) -> list:
    from storage.db import make_engine, make_session_factory, upgrade
    from storage.models import Run

    engine = make_engine(ctx.db_url)
    upgrade(engine)
    with make_session_factory(engine)() as s:
        runs = list(s.scalars(select(Run).order_by(Run.id)))
    engine.dispose()
    return runs


# Each smoke unit costs ~10 s on this CPU (mostly the evaluation's failed 200-step sub-goals), so the
# smoke form runs the methods that wire the loop differently; the selector-only baselines (random, BC
# task selection, reset controller) differ from dbap only by `make_selector`, tested in test_selection;
# dbap itself runs in the three `resets` units; `ondemand` runs the method that changes both the reset
# policy and the graph's weights (reset50 is dbap with another reset_every).
# finetune runs the learner whose practice rule differs from its offline one (SAC), against its control;
# budget the smoke preset's learner (IQL) for its longer budget.
SMOKE_METHODS = {"sim2": ["no_pretrain", "imitation", "relay", "offline_rl"], "real3": ["offline_rl"], "resets": None,
                 "ondemand": ["on_demand_learned"], "finetune": ["sac_practice", "sac_offline"],
                 "budget": ["iql_practice"], "fourel": ["on_demand_home"]}


@pytest.mark.parametrize("suite", ["sim2", "real3", "resets", "ondemand", "finetune", "budget", "fourel"])
def test_practice_suite_smoke_runs_through_the_loop_and_storage(tmp_path, ctx, suite):
    before = len(stored_runs(ctx))
    from core.presets import PRESETS

    methods = SMOKE_METHODS[suite]
    trials = 2 if suite == "real3" else None  # real3: --eval-trials overrides the preset's passes (smoke: 1)
    outcome = run_suite(suite, seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, workers=2, methods=methods,
                        progress=False, eval_trials=trials)
    document = json.loads(outcome.json_path.read_text())
    check_shape(document, suite, "smoke", [0])
    spec = SUITES[suite]
    assert len(document["methods"]) == len(methods or spec.methods) * len(spec.settings)
    runs = stored_runs(ctx)[before:]
    assert len(runs) == len(outcome.ran) and all(r.status == "finished" for r in runs)
    for run in runs:
        expected = run.config["episodes"] if run.config["practice"] else 0
        assert run.summary["episodes"] == expected  # offline methods practice nothing
        assert run.episodes == expected
        assert run.config["eval_trials"] == document["eval_trials"] == (trials or 1)
        if run.config["offline_updates"]:  # the offline-RL control: as many updates as 2 episodes can make
            assert run.config["offline_updates"] == run.config["episodes"] * 3  # smoke: T 60 × 0.05 per step
            assert run.summary["updates"] == PRESETS["smoke"].pretrain_steps + run.config["offline_updates"]
    for setting in spec.settings:  # every task of each setting's 2^k, once per pass
        n_tasks = (trials or 1) * 2 ** len(setting.params["elements"])
        assert all(m["success_rate"]["tasks"] == n_tasks for key, m in document["methods"].items()
                   if key.endswith(setting.label))
    for metrics in document["methods"].values():
        assert 0.0 <= metrics["success_rate"]["mean"] <= 1.0
        assert 0.0 <= metrics["path_length"]["mean"] <= 6.0
    assert {p.name for p in outcome.plots} == ({f"{suite}_training.png", f"{suite}_summary.png"}
                                               | {f"{suite}_{name}.png" for name in spec.plots})
    if suite == "finetune":  # SAC practice and its control, paired task by task; skills checked before and after
        assert {(r.config["learner"], r.config["practice"], r.config["arm_home"]) for r in runs} == {
            ("sac", True, "after_failure"), ("sac", False, "after_failure")}
        paired = document["paired"]["sac"]
        assert paired["ci95"][0] <= paired["mean"] <= paired["ci95"][1] and paired["tasks_per_seed"] == 8
        assert set(document["skills"]["sac_practice"]) == {"before", "after"}
        assert set(document["skills"]["sac_offline"]) == {"after"}
        unit = json.loads((tmp_path / suite / "units" / "smoke-sac_practice-seed0.json").read_text())
        assert all(0.0 <= v <= 1.0 for v in unit["skills"]["after"]["home"].values())
        assert "| sac |" in outcome.markdown_path.read_text()
    if suite == "budget":  # finetune's setting for its own, longer budget
        assert [(r.config["learner"], r.config["episodes"], r.config["reset_every"], r.config["arm_home"])
                for r in runs] == [("iql", 3, 50, "after_failure")]
    if suite == "fourel":  # four elements, on twice the play (Preset.play_toggles), resets on demand, the arm home
        assert [(tuple(r.config["elements"]), r.config["reset_policy"], r.config["arm_home"]) for r in runs] == [
            (("slider", "cabinet", "knob", "light"), "on_demand", "after_failure")]
        assert f"-n{2 * PRESETS['smoke'].demo_toggles}-" in runs[0].summary["demos"]
        assert f"{2 * PRESETS['smoke'].demo_toggles} scripted play toggles" in outcome.markdown_path.read_text()
    if suite == "ondemand":  # every run resets on demand and plans on learned weights, as its method says
        assert "human resets to first reach 0.9" in outcome.markdown_path.read_text()
        assert all((r.config["reset_policy"], r.config["graph_weights"]) == ("on_demand", "learned") for r in runs)
        assert {tuple(r.config["elements"]) for r in runs} == {("slider", "cabinet"), ("slider", "cabinet", "knob")}
    # resume from the database: without its unit file a finished unit is read back, not run again
    unit_file = next((tmp_path / suite / "units").glob("*.json"))
    unit_file.unlink()
    again = run_suite(suite, seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, methods=methods, progress=False,
                      eval_trials=trials)
    assert not again.ran and seeded_part(again.json_path) == seeded_part(outcome.json_path)
    assert len(stored_runs(ctx)) == before + len(outcome.ran)
    # ... but a finished run learned from other demonstrations (an older demonstrator) is not reused
    from app.reproduce.recording import finished_run_id
    from storage.db import make_engine, make_session_factory
    stored = json.loads(unit_file.read_text())  # the unit read back: its run (of one setting among several)
    run = next(r for r in stored_runs(ctx) if r.id == stored["run_id"])
    with make_session_factory(make_engine(ctx.db_url))() as s:
        learner = run.summary["learner"]
        assert finished_run_id(s, run.config, run.summary["demos"], learner) == run.id
        assert run.summary["demos"].endswith(".npz")
        assert finished_run_id(s, run.config, "demos-v0.npz", learner) is None
        # ... nor one trained by another learner config (the preset's inputs or sizes changed since)
        assert learner["proximity_scale"] > 0
        assert finished_run_id(s, run.config, run.summary["demos"], {**learner, "proximity_scale": 0.0}) is None
    # ... nor a unit file written from other demonstrations: it is read back from the database instead
    assert stored["demos"] == run.summary["demos"]
    unit_file.write_text(json.dumps({**stored, "demos": "demos-v0.npz"}))
    assert run_suite(suite, seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, methods=methods, progress=False,
                     eval_trials=trials).ran == []
    assert json.loads(unit_file.read_text())["demos"] == stored["demos"]
    unit_file.write_text(json.dumps({**stored, "learner": {**stored["learner"], "proximity_scale": 0.0}}))
    assert run_suite(suite, seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, methods=methods, progress=False,
                     eval_trials=trials).ran == []
    assert json.loads(unit_file.read_text())["learner"] == stored["learner"]


def test_suites_evaluate_with_four_passes_unless_told_otherwise():
    from app.reproduce.sizes import SIZES
    from app.reproduce.suites import Unit, units
    from app.reproduce.units import unit_config

    assert SIZES["quick"].eval_trials == SIZES["paper"].eval_trials == 4
    for name in ("sim2", "real3", "resets", "ondemand"):
        suite = SUITES[name]
        assert {unit_config(u).eval_trials for u in units(suite, [0], "quick", 3)} == {3}
    # an RL low level names its learner (the preset's), a BC one none: real3's DBAP and its control are
    # finetune's IQL practice and control, sim2's adoption's (the same runs, made once)
    for (suite, method), (other, same) in {("real3", "dbap"): ("finetune", "iql_practice"),
                                           ("real3", "offline_rl"): ("finetune", "iql_offline"),
                                           ("sim2", "dbap"): ("adoption", "iql_practice"),
                                           ("resets", "dbap_reset10"): ("adoption", "iql_practice"),
                                           ("ondemand", "reset50_home_3el"): ("finetune", "iql_practice")}.items():
        mine = next(u for u in units(SUITES[suite], [1], "quick", 4) if u.method_key == method)
        theirs = next(u for u in units(SUITES[other], [1], "quick", 4) if u.method == same)
        assert unit_config(mine) == unit_config(theirs) and unit_config(mine).learner == "iql"
    imitation = next(u for u in units(SUITES["real3"], [0], "quick", 4) if u.method == "imitation")
    assert unit_config(imitation).learner is None
    with pytest.raises(ReproduceError, match="eval trials"):
        run_suite("sim2", seeds=[0], preset="smoke", out=Path("unused"), ctx=None, eval_trials=0)
    # the offline-RL control gets the most updates DBAP's practice could make: 200 episodes × 200 steps × 0.5
    offline = unit_config(Unit("sim2", "practice", "offline_rl", SUITES["sim2"].settings[0], 0, "quick", 3))
    assert (offline.practice, offline.offline_updates, offline.episodes) == (False, 20_000, 200)
    # finetune: each learner's control is matched the same way
    control = unit_config(Unit("finetune", "practice", "iql_offline", SUITES["finetune"].settings[0], 0, "quick", 4))
    assert (control.learner, control.practice, control.offline_updates, control.reset_every, control.arm_home) == (
        "iql", False, 20_000, 50, "after_failure")
    # adoption: the same methods, run under its own setting (two elements, a reset every 10, the preset's arm home)
    adoption = [unit_config(u) for u in units(SUITES["adoption"], [1], "quick", 4) if u.method.startswith("iql")]
    assert [(c.learner, c.practice, c.elements, c.reset_every, c.arm_home, c.seed) for c in adoption] == [
        ("iql", True, ["slider", "cabinet"], 10, None, 1), ("iql", False, ["slider", "cabinet"], 10, None, 1)]
    assert adoption[1].offline_updates == 20_000
    # budget: finetune's setting and passes for 600 episodes, its control matched to them
    budget = [unit_config(u) for u in units(SUITES["budget"], [0], "quick", 4) if u.method.startswith("iql")]
    assert [(c.learner, c.practice, c.episodes, c.reset_every, c.arm_home, c.offline_updates) for c in budget] == [
        ("iql", True, 600, 50, "after_failure", 0), ("iql", False, 600, 50, "after_failure", 60_000)]


def own_database(ctx: UnitContext, path) -> UnitContext:
    """A database of its own at `path`, the module's demos and pretrained policies: no other test's runs."""
    return UnitContext(db_url=f"sqlite:///{path}", runs_dir=ctx.runs_dir, demo_cache=ctx.demo_cache)


def test_the_paired_methods_run_the_paired_seeds_and_the_rest_their_own(tmp_path, ctx):
    """--paired-seeds: the methods compared in pairs run more seeds than the rest (sim2: DBAP and its
    offline-RL control at 5, the other baselines at 3); SUITE.json and .md say which ran which, and the
    paired difference spans every paired seed."""
    planned = units(SUITES["sim2"], [0, 1, 2], "quick", 4, paired_seeds=[0, 1, 2, 3, 4])
    assert sorted(u.seed for u in planned if u.method == "offline_rl") == [0, 1, 2, 3, 4]
    assert len(planned) == 6 * 3 + 2 * 5
    outcome = run_suite("real3", seeds=[0], paired_seeds=[0, 1], preset="smoke", out=tmp_path,
                        ctx=own_database(ctx, tmp_path / "own.sqlite"), workers=2,
                        methods=["dbap", "offline_rl", "imitation"], progress=False)
    assert len(outcome.ran) == 5
    document = json.loads(outcome.json_path.read_text())
    check_shape(document, "real3", "smoke", [0])
    assert document["paired_seeds"] == [0, 1] and document["paired"]["dbap - offline_rl"]["seeds"] == 2
    assert len(document["methods"]["imitation"]["success_rate"]["per_seed"]) == 1
    assert "seeds [0] and, for the methods compared in pairs, [0, 1] (" in outcome.markdown_path.read_text()


def test_a_unit_another_suite_made_is_the_same_run_and_is_not_run_again(tmp_path, ctx):
    finetune = run_suite("finetune", seeds=[0], preset="smoke", out=tmp_path,
                         ctx=own_database(ctx, tmp_path / "finetune.sqlite"), methods=["iql_practice", "iql_offline"],
                         progress=False)
    assert len(finetune.ran) == 2
    # another database, so only the unit files can tell real3 that its DBAP and control have been run
    elsewhere = own_database(ctx, tmp_path / "other.sqlite")
    real3 = run_suite("real3", seeds=[0], preset="smoke", out=tmp_path, ctx=elsewhere, methods=["dbap", "offline_rl"],
                      progress=False)
    assert real3.ran == [] and stored_runs(elsewhere) == []
    for mine, theirs in (("dbap", "iql_practice"), ("offline_rl", "iql_offline")):
        copy = json.loads((tmp_path / "real3" / "units" / f"smoke-{mine}-seed0.json").read_text())
        original = json.loads((tmp_path / "finetune" / "units" / f"smoke-{theirs}-seed0.json").read_text())
        assert copy["same_run_as"] == f"finetune/smoke-{theirs}-seed0" and copy["unit"]["suite"] == "real3"
        assert {k: copy[k] for k in ("run_id", "outcomes", "curves", "commit")} == {
            k: original[k] for k in ("run_id", "outcomes", "curves", "commit")}
    real3_paired = json.loads(real3.json_path.read_text())["paired"]["dbap - offline_rl"]
    assert real3_paired == json.loads(finetune.json_path.read_text())["paired"]["iql"]
    # a suite that checks skills takes no copy without them; a stale original is no result
    budget = run_suite("budget", seeds=[0], preset="smoke", out=tmp_path, ctx=elsewhere, methods=["iql_practice"],
                       progress=False)
    assert budget.ran == ["smoke-iql_practice-seed0"]  # 3 episodes, not finetune's 2: another run
    copied = tmp_path / "real3" / "units" / "smoke-dbap-seed0.json"
    copied.unlink()
    original = tmp_path / "finetune" / "units" / "smoke-iql_practice-seed0.json"
    original.write_text(json.dumps({**json.loads(original.read_text()), "commit": "0" * 40}))
    again = run_suite("real3", seeds=[0], preset="smoke", out=tmp_path, ctx=elsewhere, methods=["dbap", "offline_rl"],
                      progress=False, rerun_stale=True)
    assert again.ran == ["smoke-dbap-seed0"]


def test_mean_curves_average_the_evaluations_every_seed_made():
    from app.reproduce.report import curve_lines, mean_curves

    def unit(key, *evaluations):
        return {"method_key": key, "curves": {"evaluations": [[ep, s, 3.0] for ep, s in evaluations]}}

    results = [unit("iql_practice", (0, 0.5), (50, 1.0), (100, 0.75)), unit("iql_practice", (0, 1.0), (50, 0.5)),
               unit("iql_offline", (0, 0.5))]
    # episode 100 was evaluated by one seed only (a run cut short): no mean over the other seed's absence
    assert mean_curves(results) == {"iql_practice": {0: 0.75, 50: 0.75}, "iql_offline": {0: 0.5}}
    table = curve_lines(results)
    assert "| `iql_practice` | 0.75 | 0.75 |" in table and not any("iql_offline" in line for line in table)


def test_paired_difference_and_its_bootstrap_interval():
    """Treated − control task by task, with a two-level bootstrap: equal outcomes give 0 with no spread, a
    treated method that wins every task 1 with none, and a clear but noisy gain an interval above 0."""
    from app.reproduce.report import paired_difference

    def rows(*per_seed):
        return [{"outcomes": {"per_task": list(p)}} for p in per_seed]

    same = paired_difference(rows([1, 0, 1, 0]), rows([1, 0, 1, 0]))
    assert same["mean"] == 0 and same["ci95"] == [0, 0] and same["treated_only"] == same["control_only"] == 0
    assert paired_difference(rows([1] * 8), rows([0] * 8))["ci95"] == [1, 1]
    rng = np.random.default_rng(1)
    treated = [(rng.random(32) < 0.85).astype(int) for _ in range(3)]
    control = [(rng.random(32) < 0.45).astype(int) for _ in range(3)]
    gain = paired_difference(rows(*treated), rows(*control))
    assert 0 < gain["ci95"][0] < gain["mean"] < gain["ci95"][1] and gain["seeds"] == 3
    other = [(rng.random(32) < 0.45).astype(int) for _ in range(3)]  # the control's rate again: no effect
    low, high = paired_difference(rows(*other), rows(*control))["ci95"]
    assert low < 0 < high
    with pytest.raises(ValueError, match="different numbers"):
        paired_difference(rows([1, 0]), rows([1]))


def test_human_resets_to_first_reach_the_target_success_are_read_from_the_curves():
    from app.reproduce.report import _resets_to_target, resets_at_evaluations

    # evaluations [episode, success, path length]; human resets after every episode
    curves = [{"evaluations": [[0, 0.5, 4.0], [2, 0.95, 2.0], [4, 1.0, 2.0]], "human_resets": [0, 1, 1, 3]},
              {"evaluations": [[0, 0.9, 2.0], [4, 0.5, 3.0]], "human_resets": [1, 1, 2, 2]},
              {"evaluations": [[0, 0.2, 6.0], [4, 0.8, 3.0]], "human_resets": [0, 0, 0, 0]}]
    assert resets_at_evaluations(curves[0]) == [(0, 0.5), (1, 0.95), (3, 1.0)]
    results = [{"method_key": "m", "curves": c} for c in curves]
    assert _resets_to_target(results, "m") == "0.5 ± 0.5 (2/3 seeds)"  # 1 reset and none (at episode 0)
    assert _resets_to_target(results[2:], "m") == "never (0/1 seeds)"


def git(*args: str) -> str:
    from app.reproduce.provenance import REPO_ROOT

    return subprocess.run(["git", "-C", str(REPO_ROOT), *args], capture_output=True, text=True, check=True).stdout.strip()


def test_check_lists_results_older_than_the_learning_code(tmp_path):
    from app.commands.cli import app
    from app.reproduce.provenance import learning_code_commit

    if git("rev-parse", "--is-shallow-repository") == "true":
        pytest.skip("a shallow clone lacks the history the ages are read from")
    learning = learning_code_commit()
    assert learning == git("log", "-1", "--format=%H", "--", "core", "sim", "app/assembly.py")
    (tmp_path / "fresh.json").write_text(json.dumps({"suite": "x", "commit": git("rev-parse", "HEAD") + "-dirty"}))
    result = CliRunner().invoke(app, ["reproduce", "--check", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert re.search(r"current +\S*fresh\.json", result.output)
    # made by the commit before the learning code last changed; a fresh file whose units an older commit made
    before = git("rev-parse", f"{learning}^")
    (tmp_path / "old.json").write_text(json.dumps({"suite": "x", "commit": before}))
    (tmp_path / "resumed.json").write_text(json.dumps({"commit": learning, "unit_commits": {before: 2, learning: 1}}))
    (tmp_path / "ancient.json").write_text(json.dumps({"suite": "x", "preset": "quick"}))
    (tmp_path / "screens").mkdir()  # a lever screen's file, beside the suites' tables
    (tmp_path / "screens" / "screen.json").write_text(json.dumps({"experiment": "x", "commit": before}))
    result = CliRunner().invoke(app, ["reproduce", "--check", "--out", str(tmp_path)])
    assert result.exit_code == 1
    status = {name: s for s, name in re.findall(r"^(\w+) +\S*/(\w+)\.json", result.output, re.M)}
    assert status == {"fresh": "current", "old": "stale", "resumed": "stale", "ancient": "unknown",
                      "screen": "stale"}, result.output


def test_relay_low_level_is_trained_on_fully_relabelled_goals(tmp_path, ctx):
    """The relay unit's replay holds the fully relabelled rows (every goal state reached within the
    next changepoints, core.relay), not the changepoint labels imitation trains on."""
    from app.assembly import build_loop, demonstrations
    from app.reproduce.suites import SUITES as suites, Unit
    from app.reproduce.units import unit_config
    from core.practice import ImmediateResetGate
    from core.presets import PRESETS
    from core.relabel import relabel_demonstrations
    from core.relay import relabel_relay

    setting = suites["sim2"].settings[0]
    loops, configs = {}, {}
    for method in ("imitation", "relay"):
        configs[method] = unit_config(Unit("sim2", "practice", method, setting, 0, "smoke"))
        loops[method] = build_loop(configs[method], tmp_path / method, ImmediateResetGate(), cache_dir=ctx.demo_cache)
    relay = configs["relay"]
    assert relay.relabel_window > 1
    demos = demonstrations(relay, PRESETS[relay.preset], ctx.demo_cache)
    ts = loops["relay"].task_space
    assert len(loops["relay"].replay) == len(relabel_relay(demos, ts, relay.relabel_window)["obs"])
    assert len(loops["imitation"].replay) == len(relabel_demonstrations(demos, ts.encode_goal, keep_failed=False)["obs"])
    assert len(loops["relay"].replay) >= len(loops["imitation"].replay) > 0


def test_demos_suite_counts_demonstrated_transitions(tmp_path, ctx):
    import numpy as np

    from app.assembly import demonstrations
    from core.config import RunConfig
    from core.presets import PRESETS

    part = run_suite("demos", seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, progress=False, settings=["2el"])
    assert part.ran == ["smoke-demos_2el-seed0"] and list(json.loads(part.json_path.read_text())["methods"]) == ["demos_2el"]
    outcome = run_suite("demos", seeds=[0], preset="smoke", out=tmp_path, ctx=ctx, progress=False)
    assert outcome.ran == ["smoke-demos_3el-seed0"] and outcome.skipped == part.ran  # the rest, resumed
    document = json.loads(outcome.json_path.read_text())
    check_shape(document, "demos", "smoke", [0])
    for k in (2, 3):
        unit = json.loads((tmp_path / "demos" / "units" / f"smoke-demos_{k}el-seed0.json").read_text())
        counts = unit["curves"]["counts"]
        assert len(counts) == 2 ** k and all(len(row) == 2 ** k for row in counts)
        # the heatmap counts consecutive changepoint labels (cut at failed toggles) of the very demos
        # the practice runs use
        demos = demonstrations(RunConfig(elements=unit["curves"]["elements"], seed=0, preset="smoke"), PRESETS["smoke"],
                               ctx.demo_cache)
        expected = np.zeros((2 ** k, 2 ** k), int)
        for seq in demos.goal_sequences:
            for a, b in zip(seq, seq[1:]):
                expected[a, b] += 1
        assert np.array_equal(counts, expected) and expected.sum() > 0
        assert 0 < document["methods"][f"demos_{k}el"]["final_entropy"]["mean"] <= k
    assert [p.name for p in outcome.plots] == ["demos_heatmap.png"]


# -- relay policy learning's full relabelling (core.relay) ------------------------------------------

def toy_play():
    """Five toggles over slider/cabinet: 0→1, a failed 1→0, 1→3, 3→1, 1→0 (goal ids, 12 steps)."""
    import numpy as np

    from sim.dataset import Demonstrations
    from sim.task_space import KitchenTaskSpace

    space = KitchenTaskSpace(("slider", "cabinet"))
    seg_start, seg_end = np.array([0, 3, 5, 8, 10]), np.array([3, 5, 8, 10, 12])
    n, rng = 12, np.random.default_rng(0)
    demos = Demonstrations(
        observations=rng.normal(size=(n, space.dim)).astype(np.float32), actions=np.zeros((n, 9), np.float32),
        rewards=np.zeros(n, np.float32), next_observations=rng.normal(size=(n, space.dim)).astype(np.float32),
        states=np.zeros(n, np.int64), segment=np.repeat(np.arange(5), seg_end - seg_start),
        seg_start=seg_start, seg_end=seg_end, seg_from=np.array([0, 1, 1, 3, 1]), seg_target=np.array([1, 0, 3, 1, 0]),
        seg_success=np.array([True, False, True, True, True]), changepoint_step=np.array([-1, 2, 7, 9, 11]),
        changepoint_state=np.array([0, 1, 3, 1, 0]), elements=("slider", "cabinet"))
    return demos, space


def test_relay_labels_every_goal_first_reached_within_the_window():
    from core.relay import relay_labels

    demos, _ = toy_play()
    assert relay_labels(demos, 1) == [[(1, 2)], [(3, 7)], [(3, 7)], [(1, 9)], [(0, 11)]]
    # window 2: the start state is skipped (seg 1, 2 would return to 1); a goal reached twice counts once
    assert relay_labels(demos, 2) == [[(1, 2), (3, 7)], [(3, 7)], [(3, 7)], [(1, 9), (0, 11)], [(0, 11)]]
    assert relay_labels(demos, 3)[0] == [(1, 2), (3, 7)]
    with pytest.raises(ValueError):
        relay_labels(demos, 0)


def test_relabel_relay_rows_goals_done_and_rewards():
    import numpy as np

    from core.relay import relabel_relay

    demos, space = toy_play()
    out = relabel_relay(demos, space, 2)
    assert out["obs"].shape == (17, space.dim + space.n_goals)  # 3·2 + 2 + 3 + 2·2 + 2 (transition, goal) rows
    goals = out["obs"][:, space.dim:].argmax(axis=1)
    assert goals[:6].tolist() == [1, 1, 1, 3, 3, 3]  # segment 0 labelled with goal 1, then goal 3
    assert out["done"].sum() == 4 and out["done"][2] == 1 and out["done"][5] == 0  # done only at first arrival
    expected = [space.reward(demos.next_observations[t], 3, 0) for t in range(3)]
    assert np.allclose(out["reward"][3:6], expected) and (out["reward"] <= 0).all()
    assert np.array_equal(out["obs"][:3, :space.dim], demos.observations[:3])


def test_results_page_is_made_from_the_json_files(tmp_path):
    """`dbap reproduce --report PAGE`: every suite with a JSON file gets its table (mean ± std, the
    paper's figure) and its plots linked relative to the page; suites without one are left out."""
    results, page = tmp_path / "results", tmp_path / "docs" / "results.md"
    results.mkdir()
    document = {"suite": "real3", "preset": "quick", "seeds": [0, 1, 2], "eval_trials": 3, "commit": "a" * 40,
                "made_at": "2026-12-16T00:00:00Z",
                "methods": {"dbap": {"success_rate": {"mean": 0.5, "std": 0.25, "per_seed": [0.25, 0.5, 0.75],
                                                      "successes": 36, "tasks": 72, "wilson95": [0.39, 0.61]}}}}
    (results / "real3.json").write_text(json.dumps(document))
    (results / "real3_training.png").write_bytes(b"png")
    from app.commands.cli import app

    result = CliRunner().invoke(app, ["reproduce", "--out", str(results), "--report", str(page)])
    assert result.exit_code == 0, result.output
    text = page.read_text()
    assert "## `real3`" in text and "## `sim2`" not in text
    assert "| `dbap` — the preset's learner" in text and "0.500 ± 0.250 [0.39, 0.61] (36/72)" in text
    assert "0.95 ± 0.05 / 3.37 ± 0.3" in text  # the paper's figure beside it
    assert "![real3_training](../results/real3_training.png)" in text
    assert f"commit `{'a' * 12}`" in text and "3 pass(es)" in text
