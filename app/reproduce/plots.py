"""The suites' figures as PNGs (matplotlib, Agg: no display), one function per kind of figure, drawn
from the units' stored curves (so a resumed suite redraws them without rerunning anything)."""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from app.reproduce.report import resets_at_evaluations  # noqa: E402
from app.reproduce.suites import Suite, method_keys  # noqa: E402
from core.density import max_entropy_bits  # noqa: E402

Results = list[dict[str, Any]]


def write_plots(suite: Suite, results: Results, out: Path) -> list[Path]:
    """out/SUITE_NAME.png beside SUITE.json and SUITE.md (the unit files below out/SUITE/ are not
    meant to be committed; the figures are)."""
    draw = {"chain": [_chain_entropy], "ideal": [_ideal_bars], "demos": [_demo_heatmaps],
            "practice": [_training_curves, _summary_bars]}[suite.kind] + [EXTRA_PLOTS[p] for p in suite.plots]
    paths = []
    for fn in draw:
        fig, name = fn(suite, _by_key(suite, results))
        path = out / f"{suite.name}_{name}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths


def _by_key(suite: Suite, results: Results) -> dict[str, Results]:
    grouped: dict[str, Results] = defaultdict(list)
    for r in results:
        grouped[r["method_key"]].append(r)
    return {k: grouped[k] for k in method_keys(suite) if grouped[k]}


def _band(ax, x: np.ndarray, runs: np.ndarray, label: str, color: str | None = None) -> None:
    """Mean over seeds with a ± std band."""
    mean, std = runs.mean(axis=0), runs.std(axis=0)
    (line,) = ax.plot(x, mean, label=label, color=color, marker="o" if len(x) < 30 else None, ms=3)
    ax.fill_between(x, mean - std, mean + std, alpha=0.2, color=line.get_color())


def _chain_entropy(suite: Suite, results: dict[str, Results]):
    fig, ax = plt.subplots(figsize=(6, 4))
    for key, runs in results.items():
        curves = np.array([r["curves"]["entropy"] for r in runs])
        _band(ax, np.arange(1, curves.shape[1] + 1), curves, key)
    n_states = suite.settings[0].params["n_states"]
    ax.axhline(max_entropy_bits(n_states), color="k", ls="--", lw=1, label=f"max log2({n_states})")
    ax.set(xlabel="practice steps", ylabel="entropy of visitation density (bits)", title="Chain MDP")
    ax.legend()
    return fig, "entropy"


def _ideal_bars(suite: Suite, results: dict[str, Results]):
    fig, ax = plt.subplots(figsize=(6, 4))
    settings = list(suite.settings)
    width = 0.8 / len(suite.methods)
    for i, method in enumerate(suite.methods):
        values = [[r["metrics"]["path_length"] for r in results.get(f"{method}_{s.label}", [])] for s in settings]
        x = np.arange(len(settings)) + (i - (len(suite.methods) - 1) / 2) * width
        ax.bar(x, [np.mean(v) for v in values], width, yerr=[np.std(v) for v in values], capsize=4, label=method)
    for j, s in enumerate(settings):
        k = s.params["n_elements"]
        ax.hlines(k, j - 0.45, j + 0.45, colors="k", linestyles="--", lw=1, label="optimum" if j == 0 else None)
    ax.set_xticks(range(len(settings)), [f"{s.params['n_elements']} elements" for s in settings])
    ax.set(ylabel="path length (sub-goals commanded)", title="BC vs graph search, perfect low level")
    ax.legend()
    return fig, "path_length"


def _demo_heatmaps(suite: Suite, results: dict[str, Results]):
    fig, axes = plt.subplots(1, len(results), figsize=(6.2 * len(results), 5.0), squeeze=False, layout="constrained")
    for ax, (key, runs) in zip(axes[0], results.items()):
        counts = np.sum([np.array(r["curves"]["counts"]) for r in runs], axis=0)
        share = counts / max(counts.sum(), 1)
        k = len(runs[0]["curves"]["elements"])
        image = ax.imshow(share, cmap="viridis")
        for (i, j), v in np.ndenumerate(share):
            if counts[i, j]:
                ax.text(j, i, f"{v:.2f}" if v >= 0.005 else f"n={counts[i, j]}", ha="center", va="center", color="w" if v < share.max() / 2 else "k",
                        fontsize=8 if k > 2 else 10)
        labels = [format(g, f"0{k}b") for g in range(2 ** k)]
        ax.set_xticks(range(2 ** k), labels, rotation=90 if k > 2 else 0)
        ax.set_yticks(range(2 ** k), labels)
        ax.set(xlabel="to goal state", ylabel="from goal state",
               title=f"{k} elements ({', '.join(runs[0]['curves']['elements'])}), {len(runs)} seed(s)\n"
                     f"goal id in bits, {runs[0]['curves']['elements'][0]} = rightmost")
        fig.colorbar(image, ax=ax, fraction=0.046, label="share of demonstrated transitions")
    return fig, "heatmap"


def _training_curves(suite: Suite, results: dict[str, Results]):
    fig, (ax_s, ax_p) = plt.subplots(1, 2, figsize=(11, 4))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for n, (key, runs) in enumerate(results.items()):
        color = colors[n % len(colors)]
        evals = [np.array(r["curves"]["evaluations"], dtype=float) for r in runs]
        length = min(len(e) for e in evals)
        episodes = evals[0][:length, 0]
        success = np.array([e[:length, 1] for e in evals])
        path = np.array([e[:length, 2] for e in evals])
        if length == 1 and episodes[0] == 0:  # evaluated offline: a level, not a curve
            for ax, v in ((ax_s, success), (ax_p, path)):
                ax.axhline(v.mean(), ls="--", lw=1.2, label=f"{key} (offline)", color=color)
            continue
        _band(ax_s, episodes, success, key, color)
        _band(ax_p, episodes, path, key, color)
    ax_s.set(xlabel="practice episodes", ylabel="long-horizon success rate", ylim=(-0.05, 1.05), title=suite.name)
    ax_p.set(xlabel="practice episodes", ylabel="path length (sub-goals commanded)", title=suite.name)
    ax_s.legend(fontsize=8)
    return fig, "training"


def _summary_bars(suite: Suite, results: dict[str, Results]):
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    keys = list(results)
    for ax, metric, label in zip(axes, ("success_rate", "path_length", "human_resets"),
                                 ("final success rate", "final path length", "human resets used")):
        values = [[r["metrics"][metric] for r in results[k]] for k in keys]
        ax.bar(range(len(keys)), [np.mean(v) for v in values], yerr=[np.std(v) for v in values], capsize=4)
        ax.set_xticks(range(len(keys)), keys, rotation=45, ha="right")
        ax.set(ylabel=label, title=f"{suite.name}: {label}")
    return fig, "summary"


def _success_against_resets(suite: Suite, results: dict[str, Results]):
    """Long-horizon success at every evaluation against the human resets used by then (mean over
    seeds), one panel per setting: what a reset policy buys for the human's work."""
    fig, axes = plt.subplots(1, len(suite.settings), figsize=(5.5 * len(suite.settings), 4), squeeze=False)
    for ax, setting in zip(axes[0], suite.settings):
        for method in suite.methods:
            runs = results.get(f"{method}_{setting.label}" if setting.label else method, [])
            if not runs:
                continue
            points = [resets_at_evaluations(r["curves"]) for r in runs]
            length = min(len(p) for p in points)
            curve = np.array([p[:length] for p in points], dtype=float).mean(axis=0)
            ax.plot(curve[:, 0], curve[:, 1], marker="o", ms=3, label=method)
        ax.set(xlabel="human resets", ylabel="long-horizon success rate", ylim=(-0.05, 1.05),
               title=f"{suite.name} {setting.label}".strip())
        ax.legend(fontsize=8)
    return fig, "resets"


EXTRA_PLOTS = {"resets": _success_against_resets}
