"""`dbap reproduce`: the paper's baselines and ablations as runnable suites, their tables and plots.

May import core, sim, storage, `app.assembly` (a unit builds its loop as every door does) and, to
record units in the server's tables, `app.runs.messages`, `app.runs.recorder` and
`app.runs.trajectories`; never app/api or app/commands.
"""
from app.reproduce.runner import ReproduceError, SuiteOutcome, run_suite
from app.reproduce.suites import SUITES
from app.reproduce.units import UnitContext

__all__ = ["SUITES", "ReproduceError", "SuiteOutcome", "UnitContext", "run_suite"]
