"""SUITE.json (the contract: suite, preset, seeds, eval_trials, commit, made_at, unit_commits, methods →
metric → mean/std/per_seed, the success rate also pooled over every task outcome with its 95 % Wilson
interval; for suites that compare methods in pairs, `paired` → name → the task-by-task difference with
its bootstrap 95 % interval; for suites that check skills, `skills` → method → before/after) and SUITE.md (the table beside the paper's figures, with the sizes, the code and the
wall-clock that produced it)."""
from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import binomtest

from app.reproduce.provenance import UNKNOWN, code_commit, made_at
from app.reproduce.sizes import SIZES
from app.reproduce.suites import METHOD_DESCRIPTIONS, Suite, method_keys
from core.chain import seed_summary
from core.highlevel_bc import DEFAULT_WINDOW

METRICS = ("success_rate", "path_length", "human_resets", "final_entropy")
TARGET_SUCCESS = 0.9  # the success a reset policy is measured to first reach (resets_at_evaluations)
HEADERS = {"success_rate": "success rate", "path_length": "path length", "human_resets": "human resets",
           "final_entropy": "final entropy (bits)"}


def pooled_success(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The last evaluations' task outcomes of every seed pooled: successes of tasks (seeds × passes ×
    2^k) and the 95 % Wilson score interval of that proportion (scipy). The interval is over tasks, so
    it shows the evaluation noise that the std over a few seeds cannot; it treats every task outcome
    as independent, which tasks of one policy are not quite."""
    successes = sum(r["outcomes"]["successes"] for r in rows)
    tasks = sum(r["outcomes"]["tasks"] for r in rows)
    interval = binomtest(successes, tasks).proportion_ci(confidence_level=0.95, method="wilson")
    return {"successes": successes, "tasks": tasks, "wilson95": [round(interval.low, 6), round(interval.high, 6)]}


BOOTSTRAP_RESAMPLES = 10_000


def paired_difference(treated: list[dict[str, Any]], control: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Treated − control success, task by task: the two methods' last evaluations on the same seed run
    the same tasks in the same order with the same reset noise (one seeded evaluation env each), so
    their outcomes pair up. mean = the mean difference; ci95 = a two-level bootstrap (seeds drawn with
    replacement, then tasks within each drawn seed), so the interval carries both the seed-to-seed and
    the evaluation noise. `rows` are unit results of matching seeds; None without per-task outcomes."""
    pairs = [(t, c) for t, c in zip(treated, control) if "per_task" in t["outcomes"] and "per_task" in c["outcomes"]]
    if not pairs:
        return None
    if any(len(t["outcomes"]["per_task"]) != len(c["outcomes"]["per_task"]) for t, c in pairs):
        raise ValueError("paired units evaluated different numbers of tasks")
    diffs = np.array([np.subtract(t["outcomes"]["per_task"], c["outcomes"]["per_task"]) for t, c in pairs], float)
    n_seeds, n_tasks = diffs.shape
    rng = np.random.default_rng(0)
    seeds = rng.integers(0, n_seeds, (BOOTSTRAP_RESAMPLES, n_seeds))
    tasks = rng.integers(0, n_tasks, (BOOTSTRAP_RESAMPLES, n_seeds, n_tasks))
    means = diffs[seeds[..., None], tasks].mean(axis=(1, 2))
    low, high = np.quantile(means, [0.025, 0.975])
    return {"mean": round(float(diffs.mean()), 6), "ci95": [round(float(low), 6), round(float(high), 6)],
            "seeds": n_seeds, "tasks_per_seed": n_tasks, "treated_only": int((diffs > 0).sum()),
            "control_only": int((diffs < 0).sum())}


def skill_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean over seeds of a method's skill checks (units.skill_check): `home` = success of the single
    toggles from home, `handoff` = success of j where k → i succeeded, over the seeds where some k → i
    did (None where none did: a policy that cannot make the first toggle has no hand-off to measure);
    before (the pretrained policy) and after training."""
    out: dict[str, Any] = {}
    for when in ("before", "after"):
        checks = [r["skills"][when] for r in rows if when in r.get("skills", {})]
        if checks:
            home = [float(np.mean(list(c["home"].values()))) for c in checks]
            tried = [[v for v in c["handoff"].values() if v is not None] for c in checks]
            handoff = [float(np.mean(t)) for t in tried if t]
            out[when] = {"home": round(float(np.mean(home)), 6),
                         "handoff": round(float(np.mean(handoff)), 6) if handoff else None}
    return out


def aggregate(suite: Suite, seeds: list[int], preset: str, results: list[dict[str, Any]],
              eval_trials: int | None = None, paired_seeds: list[int] | None = None) -> dict[str, Any]:
    """Mean, std (ddof 0) and per-seed values of every metric, per method key, seeds in ascending order
    (`seeds`; `paired_seeds`, where given, for the methods compared in pairs: suites.units); for
    practice suites the success rate's pooled task outcomes too (`pooled_success`). The provenance:
    passes per evaluation (None where the suite does not evaluate a low level), the code's commit now
    and the units' (a resumed suite keeps units older code made), and when."""
    by_key = {key: sorted((r for r in results if r["method_key"] == key), key=lambda r: r["unit"]["seed"])
              for key in method_keys(suite)}  # every method has a unit per seed, in ascending order
    methods: dict[str, dict[str, Any]] = {}
    for key, rows in by_key.items():
        metrics = [m for m in METRICS if all(m in r["metrics"] for r in rows)]
        methods[key] = {m: seed_summary([r["metrics"][m] for r in rows]) for m in metrics}
        if rows and all("outcomes" in r for r in rows):
            methods[key]["success_rate"].update(pooled_success(rows))
    unit_commits = Counter(r.get("commit", UNKNOWN) for r in results)
    document = {"suite": suite.name, "preset": preset, "seeds": list(seeds),
                **({"paired_seeds": list(paired_seeds)} if paired_seeds else {}),
                "eval_trials": eval_trials if suite.kind == "practice" else None, "commit": code_commit(),
                "made_at": made_at(), "unit_commits": dict(sorted(unit_commits.items())), "methods": methods}
    paired = {}
    for name, (treated, control) in suite.paired.items():
        if treated in by_key and control in by_key:  # both run (--methods may leave one out)
            difference = paired_difference(by_key[treated], by_key[control])
            if difference is not None:
                paired[name] = difference
    if paired:
        document["paired"] = paired
    if suite.edges:
        document["skills"] = {key: skill_summary(rows) for key, rows in by_key.items()}
    return document


def cell(summary: dict[str, Any] | None) -> str:
    """mean ± std over seeds, and the pooled 95 % interval where the summary has one."""
    if summary is None:
        return "—"
    text = f"{summary['mean']:.3f} ± {summary['std']:.3f}"
    if "wilson95" in summary:
        low, high = summary["wilson95"]
        text += f" [{low:.2f}, {high:.2f}] ({summary['successes']}/{summary['tasks']})"
    return text


def seeds_text(document: dict[str, Any]) -> str:
    """The seeds a SUITE.json's methods ran, the paired methods' own where they have more."""
    text = f"seeds {document['seeds']}"
    if "paired_seeds" in document:
        text += f" and, for the methods compared in pairs, {document['paired_seeds']}"
    return text


def sizes_text(suite: Suite, preset: str) -> str:
    """The sizes that produced the figures, stated in the output."""
    sizes = SIZES[preset]
    if suite.kind == "chain":
        return f"{sizes.chain_steps} practice steps per seed, {suite.settings[0].params['n_states']} states"
    if suite.kind == "ideal":
        return (f"{sizes.ideal_toggles} random toggles of play per seed, relabelling window {DEFAULT_WINDOW}, "
                f"each inverted-goal task evaluated {sizes.ideal_repeats} times, at most 6 sub-goals")
    from core.presets import PRESETS

    p = PRESETS[preset]
    sizes_of = {len(s.params["elements"]) if "elements" in s.params else s.params.get("n_elements", 3)
                for s in suite.settings}
    text = f"{' or '.join(str(p.play_toggles(n)) for n in sorted(sizes_of))} scripted play toggles per seed"
    if suite.kind == "practice":
        text += (f"; actor {p.awac.actor_hidden}, critics {p.awac.critic_hidden}, {p.pretrain_steps} pretraining "
                 f"updates (BC {p.bc.hidden}, {p.bc_steps} steps), batch {p.batch_size}, {p.updates_per_step} updates "
                 f"per env step; {sizes.episodes[suite.name]} practice episodes of at most {p.max_episode_steps} "
                 f"steps; evaluation " + (f"after pretraining, every {p.eval_every} episodes and at the end"
                                            if p.eval_every else "at the end") +
                 f", ≤ {p.max_high_level_steps} sub-goals per task")
    return text


def write_markdown(suite: Suite, document: dict[str, Any], results: list[dict[str, Any]], out: Path,
                   plots: list[Path], *, wall_s: float, ran: int, workers: int, ray_address: str | None) -> Path:
    methods = document["methods"]
    metrics = [m for m in METRICS if any(m in v for v in methods.values())]
    first_eval = suite.kind == "practice"
    to_target = "resets" in suite.plots  # the human's work a reset policy needs to reach TARGET_SUCCESS
    head = ["method", *(HEADERS[m] for m in metrics)] + (["success after pretraining"] if first_eval else [])
    head += [f"human resets to first reach {TARGET_SUCCESS}"] if to_target else []
    head += ["paper"] if suite.paper or suite.kind in ("practice", "chain", "ideal") else []
    protocol = "mean ± std over seeds, std with ddof 0"
    if document["eval_trials"] is not None:
        protocol = (f"{document['eval_trials']} pass(es) over the 2^k tasks per evaluation; {protocol}; success "
                    "[low, high] (successes/tasks) = 95 % Wilson interval over every task outcome of the "
                    "seeds' last evaluations")
    units = ", ".join(f"{c[:12]} × {n}" for c, n in document["unit_commits"].items())
    lines = [f"# `{suite.name}`: {suite.description}", "",
             f"Preset `{document['preset']}`, {seeds_text(document)} ({protocol}).",
             f"Sizes: {sizes_text(suite, document['preset'])}.",
             f"Made {document['made_at']} by commit {document['commit']} (units: {units}).", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    method_of = {r["method_key"]: r["unit"]["method"] for r in results}
    for key, summary in methods.items():
        row = [f"`{key}` — {METHOD_DESCRIPTIONS[method_of[key]]}", *(cell(summary.get(m)) for m in metrics)]
        if first_eval:
            row.append(_first_evaluation(results, key))
        if to_target:
            row.append(_resets_to_target(results, key))
        if len(head) > len(row):
            row.append(suite.paper.get(key, "—"))
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", suite.paper_note, ""]
    lines += paired_lines(document) + curve_lines(results) + skill_lines(document)
    unit_wall = sum(r.get("wall_s", 0.0) for r in results)
    runner = f"Ray ({ray_address})" if ray_address else f"{workers} worker process(es)" if workers > 1 else "in process"
    lines += [f"Wall-clock: this invocation {wall_s:.0f} s ({ran} of {len(results)} units run, {runner}); "
              f"the units' own run time summed {unit_wall:.0f} s.", ""]
    lines += [f"![{p.stem}]({p.relative_to(out).as_posix()})" for p in plots]
    path = out / f"{suite.name}.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path


def paired_lines(document: dict[str, Any]) -> list[str]:
    if not document.get("paired"):
        return []
    lines = ["| paired comparison | mean difference | 95 % interval | seeds × tasks | tasks won by the first only / "
             "the second only |", "| --- | --- | --- | --- | --- |"]
    for name, d in document["paired"].items():
        lines.append(f"| {name} | {d['mean']:+.3f} | [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}] | "
                     f"{d['seeds']} × {d['tasks_per_seed']} | {d['treated_only']} / {d['control_only']} |")
    return [*lines, ""]


def mean_curves(results: list[dict[str, Any]]) -> dict[str, dict[int, float]]:
    """Per method key, the mean over seeds of success at each evaluated episode that every seed
    evaluated: whether practice holds its start (the adoption check) reads off these rows."""
    curves: dict[str, dict[int, list[float]]] = {}
    for r in results:
        for episode, success, _ in r.get("curves", {}).get("evaluations", []):
            curves.setdefault(r["method_key"], {}).setdefault(int(episode), []).append(success)
    seeds = {key: sum(1 for r in results if r["method_key"] == key) for key in curves}
    return {key: {ep: sum(v) / len(v) for ep, v in sorted(by_ep.items()) if len(v) == seeds[key]}
            for key, by_ep in curves.items()}


def curve_lines(results: list[dict[str, Any]]) -> list[str]:
    curves = {k: c for k, c in mean_curves(results).items() if len(c) > 1}
    if not curves:
        return []
    episodes = sorted({ep for c in curves.values() for ep in c})
    lines = ["Success at each evaluation (mean over seeds; episode 0 = right after pretraining; a control's "
             "column N is after the offline updates N practice episodes could make).", "",
             "| method | " + " | ".join(f"ep {ep}" for ep in episodes) + " |", "|" + " --- |" * (len(episodes) + 1)]
    for key, c in curves.items():
        lines.append(f"| `{key}` | " + " | ".join(f"{c[ep]:.2f}" if ep in c else "—" for ep in episodes) + " |")
    return [*lines, ""]


def skill_lines(document: dict[str, Any]) -> list[str]:
    skills = {k: v for k, v in document.get("skills", {}).items() if v}
    if not skills:
        return []
    lines = ["Skills (mean over seeds): single toggles from home, and the second toggle of every demonstrated "
             "hand-off where the first succeeded; before = the pretrained policy, after = at the end.", "",
             "| method | from home before → after | hand-offs before → after |", "| --- | --- | --- |"]
    for key, v in skills.items():
        before, after = v.get("before", {}), v.get("after", {})
        lines.append(f"| `{key}` | {_rate(before, 'home')} → {_rate(after, 'home')} | "
                     f"{_rate(before, 'handoff')} → {_rate(after, 'handoff')} |")
    return [*lines, ""]


def _rate(summary: dict[str, float | None], key: str) -> str:
    return f"{summary[key]:.2f}" if summary.get(key) is not None else "—"


def _first_evaluation(results: list[dict[str, Any]], key: str) -> str:
    """Mean ± std of the episode-0 evaluation (right after pretraining), where the units have one."""
    firsts = [r["curves"]["evaluations"][0][1] for r in results if r["method_key"] == key
              and r["curves"].get("evaluations") and r["curves"]["evaluations"][0][0] == 0]
    return cell(seed_summary(firsts)) if firsts else "—"


def resets_at_evaluations(curves: dict[str, Any]) -> list[tuple[int, float]]:
    """(human resets done by the evaluated episode, success) per evaluation of a practice unit
    (episode 0, right after pretraining: none)."""
    resets = curves["human_resets"]
    return [(resets[int(episode) - 1] if episode else 0, success) for episode, success, _ in curves["evaluations"]]


def _resets_to_target(results: list[dict[str, Any]], key: str) -> str:
    """Mean ± std over the seeds whose success reached TARGET_SUCCESS of the human resets used by the
    first evaluation that did, and how many seeds did."""
    runs = [r for r in results if r["method_key"] == key]
    firsts = [next((n for n, success in resets_at_evaluations(r["curves"]) if success >= TARGET_SUCCESS), None)
              for r in runs]
    reached = [float(n) for n in firsts if n is not None]
    if not reached:
        return f"never (0/{len(runs)} seeds)"
    summary = seed_summary(reached)
    return f"{summary['mean']:.1f} ± {summary['std']:.1f} ({len(reached)}/{len(runs)} seeds)"
