"""Live 3D views of practice runs with viser: the kitchen, the task graph, the curves.

May import core and sim, and of app/runs what it draws: the worker's messages (`app.runs.messages`)
and the episodes' replays (`app.runs.trajectories`); never app/api or app/commands.
"""
from app.viz.viewer import PracticeViewer

__all__ = ["PracticeViewer"]
