"""Live 3D views of practice runs with viser: the kitchen, the task graph, the curves."""
from app.viz.viewer import PracticeViewer

__all__ = ["PracticeViewer"]
