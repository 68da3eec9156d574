"""Practice curves in viser's GUI (uPlot): the entropy of the goal density with its maximum,
long-horizon success over evaluations, human resets over episodes.

The entropy is what the paper's PracticeGoalSelect drives up (Algorithm 1: command the goal that
maximises the entropy of the practice density ρ); its ceiling is log2(2^k) = k bits, reached when
every goal state is visited equally often, so the curve is drawn against that line.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import viser
import viser.uplot as uplot

def _x_scale(*episodes: list[int]) -> dict[str, uplot.Scale]:
    """The x axis over the episodes shown, given as a range: viser's uPlot keeps a chart's x scale
    when only its data changes (to keep a user's zoom), so a chart made empty and filled later
    stayed blank with an auto-scaled x; a new range redraws it."""
    xs = [x for series in episodes for x in series]
    low, high = (min(xs), max(xs)) if xs else (0, 1)
    return {"x": uplot.Scale(time=False, range=(float(low), float(max(high, low + 1))))}


@dataclass
class CurveData:
    """One run's series, appended to as events arrive (plain lists: cheap in the practice thread)."""

    n_goals: int
    entropy_episode: list[int] = field(default_factory=list)
    entropy_bits: list[float] = field(default_factory=list)
    eval_episode: list[int] = field(default_factory=list)
    success_rate: list[float] = field(default_factory=list)
    reset_episode: list[int] = field(default_factory=list)
    human_resets: list[int] = field(default_factory=list)

    @property
    def max_entropy(self) -> float:
        return float(np.log2(self.n_goals))


def _arrays(*series: list[float]) -> tuple[np.ndarray, ...]:
    return tuple(np.asarray(s, dtype=np.float64) for s in series)


def _charts(curves: CurveData) -> dict[str, tuple[tuple[np.ndarray, ...], dict[str, uplot.Scale]]]:
    """Each chart's data and scales for `curves`: one x axis for the three."""
    top = curves.max_entropy
    x = _x_scale(curves.entropy_episode, curves.eval_episode, curves.reset_episode)
    return {
        "entropy": (_arrays(curves.entropy_episode, curves.entropy_bits, [top] * len(curves.entropy_bits)),
                    {**x, "y": uplot.Scale(range=(0.0, max(top, 1e-6) * 1.05))}),
        "success": (_arrays(curves.eval_episode, curves.success_rate), {**x, "y": uplot.Scale(range=(0.0, 1.0))}),
        "resets": (_arrays(curves.reset_episode, curves.human_resets), x),
    }


class PracticeCurves:
    """Three uPlot charts in a GUI folder, made with `curves` (a replay's, known when its tab opens:
    a chart made with its data draws it at once); `show(curves)` swaps in a run's data."""

    def __init__(self, gui: viser.GuiApi, curves: CurveData | None = None) -> None:
        charts = _charts(curves or CurveData(2))
        with gui.add_folder("Practice curves"):
            self.entropy = gui.add_uplot(
                charts["entropy"][0],
                (uplot.Series(label="episode"),
                 uplot.Series(label="entropy of ρ (bits)", stroke="#e0572c", width=2),
                 uplot.Series(label="max log2(2^k)", stroke="#888888", width=1, dash=(6, 4))),
                title="Goal-density entropy", scales=charts["entropy"][1], legend=uplot.Legend(show=True), aspect=1.6)
            self.success = gui.add_uplot(
                charts["success"][0],
                (uplot.Series(label="episode"),
                 uplot.Series(label="success rate", stroke="#2c8ae0", width=2, points={"show": True, "size": 6})),
                title="Long-horizon success", scales=charts["success"][1], legend=uplot.Legend(show=True), aspect=1.6)
            self.resets = gui.add_uplot(
                charts["resets"][0],
                (uplot.Series(label="episode"), uplot.Series(label="human resets", stroke="#3fa34d", width=2)),
                title="Human resets", scales=charts["resets"][1], legend=uplot.Legend(show=True), aspect=1.6)

    def show(self, curves: CurveData) -> None:
        for name, (data, scales) in _charts(curves).items():
            chart = getattr(self, name)
            if not _same(chart.data, data):
                chart.data = data
                chart.scales = scales


def _same(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
