"""SUITE.json (the contract: suite, preset, seeds, methods → metric → mean/std/per_seed) and
SUITE.md (the table beside the paper's figures, with the sizes and the wall-clock that produced it)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from app.reproduce.sizes import SIZES
from app.reproduce.suites import METHOD_DESCRIPTIONS, Suite, method_keys
from core.chain import seed_summary
from core.highlevel_bc import DEFAULT_WINDOW

METRICS = ("success_rate", "path_length", "human_resets", "final_entropy")
HEADERS = {"success_rate": "success rate", "path_length": "path length", "human_resets": "human resets",
           "final_entropy": "final entropy (bits)"}


def aggregate(suite: Suite, seeds: list[int], preset: str, results: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean, std (ddof 0) and per-seed values of every metric, per method key, seeds in `seeds` order."""
    methods: dict[str, dict[str, Any]] = {}
    for key in method_keys(suite):
        rows = sorted((r for r in results if r["method_key"] == key), key=lambda r: seeds.index(r["unit"]["seed"]))
        metrics = [m for m in METRICS if all(m in r["metrics"] for r in rows)]
        methods[key] = {m: seed_summary([r["metrics"][m] for r in rows]) for m in metrics}
    return {"suite": suite.name, "preset": preset, "seeds": list(seeds), "methods": methods}


def _cell(summary: dict[str, Any] | None) -> str:
    return "—" if summary is None else f"{summary['mean']:.3f} ± {summary['std']:.3f}"


def sizes_text(suite: Suite, preset: str) -> str:
    """The sizes that produced the figures (issue 6: stated in the output)."""
    sizes = SIZES[preset]
    if suite.kind == "chain":
        return f"{sizes.chain_steps} practice steps per seed, {suite.settings[0].params['n_states']} states"
    if suite.kind == "ideal":
        return (f"{sizes.ideal_toggles} random toggles of play per seed, relabelling window {DEFAULT_WINDOW}, "
                f"each inverted-goal task evaluated {sizes.ideal_repeats} times, at most 6 sub-goals")
    from core.presets import PRESETS

    p = PRESETS[preset]
    text = f"{p.demo_toggles} scripted play toggles per seed"
    if suite.kind == "practice":
        text += (f"; AWAC actor {p.awac.actor_hidden}, critics {p.awac.critic_hidden}, {p.pretrain_steps} pretraining "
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
    head = ["method", *(HEADERS[m] for m in metrics)] + (["success after pretraining"] if first_eval else [])
    head += ["paper"] if suite.paper or suite.kind in ("practice", "chain", "ideal") else []
    lines = [f"# `{suite.name}`: {suite.description}", "",
             f"Preset `{document['preset']}`, seeds {document['seeds']} (mean ± std over seeds, std with ddof 0).",
             f"Sizes: {sizes_text(suite, document['preset'])}.", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    method_of = {r["method_key"]: r["unit"]["method"] for r in results}
    for key, summary in methods.items():
        row = [f"`{key}` — {METHOD_DESCRIPTIONS[method_of[key]]}", *(_cell(summary.get(m)) for m in metrics)]
        if first_eval:
            row.append(_first_evaluation(results, key))
        if len(head) > len(row):
            row.append(suite.paper.get(key, "—"))
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", suite.paper_note, ""]
    unit_wall = sum(r.get("wall_s", 0.0) for r in results)
    runner = f"Ray ({ray_address})" if ray_address else f"{workers} worker process(es)" if workers > 1 else "in process"
    lines += [f"Wall-clock: this invocation {wall_s:.0f} s ({ran} of {len(results)} units run, {runner}); "
              f"the units' own run time summed {unit_wall:.0f} s.", ""]
    lines += [f"![{p.stem}]({p.relative_to(out).as_posix()})" for p in plots]
    path = out / f"{suite.name}.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path


def _first_evaluation(results: list[dict[str, Any]], key: str) -> str:
    """Mean ± std of the episode-0 evaluation (right after pretraining), where the units have one."""
    firsts = [r["curves"]["evaluations"][0][1] for r in results if r["method_key"] == key
              and r["curves"].get("evaluations") and r["curves"]["evaluations"][0][0] == 0]
    return _cell(seed_summary(firsts)) if firsts else "—"
