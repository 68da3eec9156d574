"""Run a suite's jobs (play, shared pretraining, units) in order of their dependencies: in process, in
worker processes or as Ray tasks.

A job starts as soon as the jobs it waits on have finished, not when a whole phase has: a seed's
pretraining starts once that seed's play is made and its units once their policy is, so no core waits
for the slowest play or pretraining of another seed. Run in phases (all play, then all pretraining,
then all units), three seeds on two workers leave one worker idle while the third seed's play
(10-17 min on sim2) and then its pretraining (23-26 min on IQL) run alone. On that job graph with
the measured durations (bench/bench_dispatch.py), dependency order takes 0.92 of the phases' time.
Among the jobs ready to start, the first listed goes first, so a caller lists play, then pretraining,
then units: a free worker then takes the job that unblocks the most.
"""
from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Hashable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

Submit = Callable[[Callable[..., Any], tuple[Any, ...]], Future]


class MissingExtra(RuntimeError):
    """Ray was asked for and is not installed, or its cluster cannot be reached."""


@dataclass(frozen=True)
class Job:
    """`fn(*args)`, started once every job named in `after` has finished. `fn` and `args` are
    pickled into the worker (module-level functions, plain data)."""

    name: Hashable
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    after: tuple[Hashable, ...] = ()


def dispatch(jobs: list[Job], workers: int = 1, ray_address: str | None = None) -> Iterator[tuple[Job, Any]]:
    """Run the jobs, yielding (job, result) as each finishes; the first failure is raised. At most
    `workers` run at once in worker processes (1: in this process, one after another); with
    `ray_address` every ready job is a Ray task of one CPU and the cluster decides how many run."""
    names = {job.name for job in jobs}
    if len(names) != len(jobs):
        raise ValueError("two jobs have the same name")
    unknown = {dep for job in jobs for dep in job.after} - names
    if unknown:
        raise ValueError(f"jobs wait on jobs that are not listed: {sorted(map(str, unknown))}")
    if not jobs:
        return
    with _executor(workers, ray_address) as (submit, slots):
        waiting, done, running = list(jobs), set(), {}
        while waiting or running:
            while len(running) < slots:
                ready = next((job for job in waiting if done.issuperset(job.after)), None)
                if ready is None:
                    break
                waiting.remove(ready)
                running[submit(ready.fn, ready.args)] = ready
            if not running:
                raise ValueError(f"jobs wait on each other in a cycle: {[str(job.name) for job in waiting]}")
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                job = running.pop(future)
                result = future.result()
                done.add(job.name)
                yield job, result


@contextmanager
def _executor(workers: int, ray_address: str | None) -> Iterator[tuple[Submit, int | float]]:
    """A submit function returning futures, and how many jobs may be in flight at once."""
    if ray_address is not None:
        yield _ray_submit(ray_address), float("inf")
    elif workers == 1:
        yield _run_here, 1
    else:
        context = multiprocessing.get_context("spawn")  # fork would copy torch's threads and MuJoCo state
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            yield (lambda fn, args: pool.submit(fn, *args)), workers


def _run_here(fn: Callable[..., Any], args: tuple[Any, ...]) -> Future:
    future: Future = Future()
    try:
        future.set_result(fn(*args))
    except Exception as e:  # raised again by future.result(), with its traceback
        future.set_exception(e)
    return future


def _ray_submit(address: str) -> Submit:
    try:
        import ray
    except ImportError:
        raise MissingExtra("Ray is the optional extra: pip install 'dbap[ray]'") from None
    if not ray.is_initialized():
        try:
            ray.init(address=address)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise MissingExtra(f"cannot connect to a Ray cluster at {address} ({e})") from None
    remote: dict[Callable[..., Any], Any] = {}

    def submit(fn: Callable[..., Any], args: tuple[Any, ...]) -> Future:
        if fn not in remote:
            remote[fn] = ray.remote(num_cpus=1)(fn)  # one CPU, one torch thread
        return remote[fn].remote(*args).future()

    return submit
