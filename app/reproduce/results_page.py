"""The results page (`dbap reproduce --report docs/results.md`): every suite's table beside the paper's
numbers, with its plots, made from `results/SUITE.json` alone — so the page cannot drift from the files
(a table copied by hand can). Suites are listed in the registry's order; a suite without a JSON file is
left out."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from app.reproduce.report import HEADERS, METRICS, cell, paired_lines, seeds_text, skill_lines
from app.reproduce.suites import METHOD_DESCRIPTIONS, SUITES, Suite, Unit


def _method(suite: Suite, key: str) -> str:
    """The method a SUITE.json key names (multi-setting suites suffix the setting's label)."""
    for s in suite.settings:
        for m in suite.methods:
            if Unit(suite.name, suite.kind, m, s, 0, "").method_key == key:
                return m
    return key


def _provenance(document: dict[str, Any]) -> str:
    passes = document.get("eval_trials")
    made = (f"made {document['made_at']} by commit `{document['commit'][:12]}`" if document.get("commit")
            else "made by code that recorded no commit (older than `dbap reproduce --check`'s provenance)")
    return (f"Preset `{document['preset']}`, {seeds_text(document)}"
            + (f", {passes} pass(es) over the 2^k tasks per evaluation" if passes else "") + f"; {made}.")


def suite_section(suite: Suite, document: dict[str, Any], results_dir: Path, page_dir: Path) -> list[str]:
    """One suite's heading, provenance, table (mean ± std over seeds, the paper's figure) and plots."""
    methods = document["methods"]
    metrics = [m for m in METRICS if any(m in v for v in methods.values())]
    head = ["method", *(HEADERS[m] for m in metrics), "paper"]
    lines = [f"## `{suite.name}`: {suite.description}", "", _provenance(document), "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for key, summary in methods.items():
        row = [f"`{key}` — {METHOD_DESCRIPTIONS.get(_method(suite, key), key)}",
               *(cell(summary.get(m)) for m in metrics), suite.paper.get(key, "—")]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", suite.paper_note, "", *paired_lines(document), *skill_lines(document)]
    for plot in sorted(results_dir.glob(f"{suite.name}_*.png")):
        lines.append(f"![{plot.stem}]({Path(os.path.relpath(plot, page_dir)).as_posix()})")
    return lines + [""]


def write_results_page(results_dir: Path, page: Path) -> list[str]:
    """Write the page; returns the suites it holds."""
    lines = ["# Results", "",
             f"Made by `dbap reproduce --report {page}` from `{results_dir}/*.json`; do not edit by hand. "
             "Success cells read mean ± std over seeds (std with ddof 0), with the 95 % Wilson interval over every "
             "task outcome and (successes/tasks) where the file has them. `dbap reproduce --check` says which "
             "files are older than the learning code.", ""]
    written = []
    for name, suite in SUITES.items():
        path = results_dir / f"{name}.json"
        if path.exists():
            lines += suite_section(suite, json.loads(path.read_text()), results_dir, page.parent)
            written.append(name)
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text("\n".join(lines).rstrip() + "\n")
    return written
