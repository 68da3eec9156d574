"""Live 3D views of practice runs with viser (issue 5): the kitchen, the task graph, the curves."""
from app.viz.viewer import PracticeViewer

__all__ = ["PracticeViewer"]
