"""app.reproduce.dispatch: a job starts once the jobs it waits on have finished, without waiting for
unrelated slower ones (in real worker processes), in process in dependency order, and bad job lists
are clear errors."""
from __future__ import annotations

import time

import pytest

from app.reproduce.dispatch import Job, dispatch


def timed_sleep(seconds: float) -> tuple[float, float]:
    start = time.time()
    time.sleep(seconds)
    return start, time.time()


def fail(message: str) -> None:
    raise RuntimeError(message)


def echo(value: str) -> str:
    return value


def test_a_job_starts_when_its_dependencies_finish_not_when_every_job_has():
    # as sim2's seeds: the slow one's play still runs while the quick one's pretraining starts
    jobs = [Job("slow play", timed_sleep, (4.0,)), Job("quick play", timed_sleep, (0.2,)),
            Job("quick pretraining", timed_sleep, (0.2,), after=("quick play",))]
    times = {job.name: result for job, result in dispatch(jobs, workers=2)}
    assert times["quick pretraining"][0] >= times["quick play"][1]
    assert times["quick pretraining"][1] < times["slow play"][1]


def test_in_process_the_first_listed_ready_job_runs_next():
    jobs = [Job("unit", echo, ("unit",), after=("pretraining",)), Job("play", echo, ("play",)),
            Job("pretraining", echo, ("pretraining",), after=("play",)), Job("other", echo, ("other",))]
    assert [result for _, result in dispatch(jobs, workers=1)] == ["play", "pretraining", "unit", "other"]


def test_a_failure_is_raised_and_its_dependents_never_run():
    jobs = [Job("play", fail, ("no play",)), Job("unit", echo, ("unit",), after=("play",))]
    finished = []
    with pytest.raises(RuntimeError, match="no play"):
        for job, _ in dispatch(jobs, workers=1):
            finished.append(job.name)
    assert finished == []


@pytest.mark.parametrize("jobs, message", [
    ([Job("a", echo, ("a",)), Job("a", echo, ("b",))], "same name"),
    ([Job("a", echo, ("a",), after=("b",))], "not listed"),
    ([Job("a", echo, ("a",), after=("b",)), Job("b", echo, ("b",), after=("a",))], "cycle"),
])
def test_bad_job_lists_are_clear_errors(jobs, message):
    with pytest.raises(ValueError, match=message):
        list(dispatch(jobs, workers=1))
