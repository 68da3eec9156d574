"""`dbap reproduce`: the paper's baselines and ablations as runnable suites."""
from app.reproduce.runner import ReproduceError, SuiteOutcome, run_suite
from app.reproduce.suites import SUITES
from app.reproduce.units import UnitContext

__all__ = ["SUITES", "ReproduceError", "SuiteOutcome", "UnitContext", "run_suite"]
