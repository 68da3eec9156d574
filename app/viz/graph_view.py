"""The task graph (paper, "Task Sequencing via Graph Search") drawn next to the kitchen: one sphere
per goal state, arrows for the counted transitions, the current state, the commanded goal and the
last long-horizon path highlighted.

Layout: goal states stand in rows by how many elements are open (all closed at the bottom, all open
at the top), so every single-element edge climbs or descends one row — the 2^k hypercube seen
from its side. Sphere size shows the practice density ρ (bigger = visited more), arrow colour the
share of practice in an edge's count (blue: demonstrations only, red: practice only), arrow width
its total count (three buckets); each arrow's label gives its counts and p̂, the posterior success of
practice commands along it (what `graph_weights: learned` plans on, as −log p̂). While a robot run
waits for a human to set its scene, a magenta cage marks the goal state to set.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import viser

from app.viz.scene import HIGHLIGHT_RGB

NODE_RGB = (150, 160, 180)
CURRENT_RGB = (40, 170, 80)  # the goal state the robot is in
REACHED_RGB = (230, 200, 40)  # commanded goal == current state
DEMO_RGB = np.array([50, 110, 230])
PRACTICE_RGB = np.array([220, 50, 50])
PLANNER_OFF_RGB = (190, 190, 190)  # counted in practice but not an edge the planner uses
PATH_RGB = (250, 210, 0)
SETUP_RGB = (200, 40, 200)  # the goal state a human is asked to set the robot's scene to
ROW_HEIGHT = 0.7
COLUMN_WIDTH = 0.9
_SHAFT_RADII = (0.005, 0.009, 0.014)  # total count < 5, < 50, >= 50


def layout(n_goals: int) -> np.ndarray:
    """(n_goals, 3) node positions in the graph's own frame: x across a row, z = number of open
    elements times ROW_HEIGHT, rows centred on x = 0."""
    k = int(n_goals).bit_length() - 1
    open_count = np.array([bin(g).count("1") for g in range(n_goals)])
    pos = np.zeros((n_goals, 3))
    for row in range(k + 1):
        members = np.flatnonzero(open_count == row)
        pos[members, 0] = (np.arange(members.size) - (members.size - 1) / 2) * COLUMN_WIDTH
        pos[members, 2] = row * ROW_HEIGHT
    return pos


def _edge_color(demo: int, practice: int) -> np.ndarray:
    share = practice / max(demo + practice, 1)
    return np.round((1 - share) * DEMO_RGB + share * PRACTICE_RGB).astype(np.uint8)


def edge_label(edge: dict[str, Any]) -> str:
    """`d<demo> p<practice> p̂ <success>`; rows stored before p̂ existed show their counts only."""
    counts = f"d{edge['demo_count']} p{edge['practice_count']}"
    return counts if edge.get("p_hat") is None else f"{counts} p̂ {edge['p_hat']:.2f}"


def _bucket(total: int) -> int:
    return 0 if total < 5 else 1 if total < 50 else 2


class TaskGraphView:
    """Scene nodes for one run's task graph under `root`, placed at `origin` (world frame)."""

    def __init__(self, scene: viser.SceneApi, n_goals: int, label: Callable[[int], str],
                 origin: Sequence[float], root: str = "/graph") -> None:
        self._scene, self.root = scene, root
        self.positions = layout(n_goals) + np.asarray(origin, dtype=float)
        self.nodes = [scene.add_icosphere(f"{root}/states/state_{g}", radius=1.0, color=NODE_RGB,
                                          scale=self._radius(0.0), subdivisions=2, position=self.positions[g])
                      for g in range(n_goals)]
        self.labels = [scene.add_label(f"{root}/labels/state_{g}", f"{g}: {label(g)}", anchor="bottom-center",
                                       font_screen_scale=0.8, position=self.positions[g] + (0.0, 0.0, 0.1))
                       for g in range(n_goals)]
        self._edge_nodes: list[viser.SceneNodeHandle] = []
        self._path_node: viser.SceneNodeHandle | None = None
        self.target: int | None = None  # the goal state a pending setup asks for
        self._target_nodes: list[viser.SceneNodeHandle] = []

    @staticmethod
    def _radius(share: float) -> float:
        return 0.05 + 0.06 * float(np.sqrt(share))

    def set_density(self, density: Sequence[int]) -> None:
        """Sphere size from the practice density ρ (share of the most visited goal state)."""
        rho = np.asarray(density, dtype=float)
        top = rho.max() if rho.size and rho.max() > 0 else 1.0
        for node, r in zip(self.nodes, rho / top):
            node.scale = self._radius(r)

    def set_states(self, current: int | None, commanded: int | None) -> None:
        """Colour the current goal state green, the commanded goal orange (yellow when they coincide)."""
        for g, node in enumerate(self.nodes):
            if g == current and g == commanded:
                node.color = REACHED_RGB
            elif g == commanded:
                node.color = HIGHLIGHT_RGB
            elif g == current:
                node.color = CURRENT_RGB
            else:
                node.color = NODE_RGB

    def set_edges(self, edges: Sequence[dict[str, Any]]) -> None:
        """Redraw the arrows from TaskGraph.edges() rows; i→j and j→i are drawn side by side."""
        for node in self._edge_nodes:
            node.remove()
        self._edge_nodes = []
        buckets: dict[int, tuple[list[np.ndarray], list[np.ndarray]]] = {}
        for e in edges:
            a, b = self.positions[e["source"]], self.positions[e["target"]]
            direction = (b - a) / np.linalg.norm(b - a)
            side = np.cross(direction, (0.0, 1.0, 0.0))
            side = 0.03 * side / max(np.linalg.norm(side), 1e-9)
            start, end = a + 0.09 * direction + side, b - 0.1 * direction + side
            color = _edge_color(e["demo_count"], e["practice_count"]) if e.get("in_graph", True) else PLANNER_OFF_RGB
            points, colors = buckets.setdefault(_bucket(e["demo_count"] + e["practice_count"]), ([], []))
            points.append(np.stack([start, end]))
            colors.append(np.asarray(color, dtype=np.uint8))
            self._edge_nodes.append(self._scene.add_label(
                f"{self.root}/edge_counts/{e['source']}_{e['target']}", edge_label(e), font_screen_scale=0.5,
                anchor="center-center", position=(start + end) / 2 + 1.5 * side))
        for bucket, (points, colors) in buckets.items():
            radius = _SHAFT_RADII[bucket]
            self._edge_nodes.append(self._scene.add_arrows(
                f"{self.root}/edges/width_{bucket}", np.stack(points), np.stack(colors),
                shaft_radius=radius, head_radius=2.5 * radius + 0.01, head_length=0.06))

    def show_path(self, path: Sequence[int]) -> None:
        """Draw a long-horizon query's visited goal states (start first) as a thick yellow polyline."""
        if self._path_node is not None:
            self._path_node.remove()
            self._path_node = None
        if len(path) < 2:
            return
        lift = np.array([0.0, -0.06, 0.0])  # just in front of the arrows, as seen from the default camera
        points = np.stack([[self.positions[a] + lift, self.positions[b] + lift] for a, b in zip(path[:-1], path[1:])])
        self._path_node = self._scene.add_line_segments(f"{self.root}/path", points, PATH_RGB, thickness=0.025)

    def set_target(self, goal: int | None) -> None:
        """Mark the goal state a setup asks a human to set (a magenta wire cage and a label), or none."""
        if goal == self.target:
            return
        for node in self._target_nodes:
            node.remove()
        self.target, self._target_nodes = goal, []
        if goal is None:
            return
        at = self.positions[goal]
        self._target_nodes = [
            self._scene.add_icosphere(f"{self.root}/setup/cage", radius=0.16, color=SETUP_RGB, subdivisions=1,
                                      wireframe=True, position=at),
            self._scene.add_label(f"{self.root}/setup/label", "set the scene to this", anchor="top-center",
                                  font_screen_scale=0.8, position=at - (0.0, 0.0, 0.18))]

    def remove(self) -> None:
        self.show_path([])
        self.set_target(None)
        for node in [*self.nodes, *self.labels, *self._edge_nodes]:
            node.remove()
        self.nodes, self.labels, self._edge_nodes = [], [], []
