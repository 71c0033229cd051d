"""Run independent jobs in this process, in worker processes, or on a Ray cluster, results as they finish.

One helper for the long batch commands (``facet0 cell check``, ``facet0 demos record``): a job is a
picklable argument of a module-level function; results are yielded in completion order. Ctrl-C or
SIGTERM stops every worker (none is left running) and re-raises KeyboardInterrupt in the caller,
which then cleans up what the unfinished jobs left.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import signal
from typing import Any, Callable, Iterable, Iterator, TypeVar

Job = TypeVar("Job")
Result = TypeVar("Result")
LOCAL_RAY = "local"  # --ray local: start a Ray instance on this machine


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt (so ``kill`` cleans up as Ctrl-C does)."""
    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_jobs(function: Callable[[Job], Result], jobs: Iterable[Job], processes: int = 1,
             ray_address: str | None = None) -> Iterator[Result]:
    """``function(job)`` for every job: serially, in ``processes`` spawned workers, or as Ray tasks.

    Args:
        function: a module-level function (it is pickled by reference).
        jobs: its arguments.
        processes: worker processes (1: this process); on Ray, the tasks running at once.
        ray_address: a Ray cluster's address, or ``"local"`` for a local instance; None: no Ray.
    """
    jobs = list(jobs)
    with sigterm_as_interrupt():
        if ray_address is not None:
            yield from _run_on_ray(function, jobs, processes, ray_address)
        elif processes > 1 and len(jobs) > 1:
            pool = multiprocessing.get_context("spawn").Pool(min(processes, len(jobs)))
            try:
                yield from pool.imap_unordered(function, jobs)
                pool.close()
            finally:
                pool.terminate()  # on an interrupt too: no worker outlives the command
                pool.join()
        else:
            yield from map(function, jobs)


def _run_on_ray(function: Callable[[Job], Result], jobs: list[Job], parallel: int, address: str) -> Iterator[Result]:
    try:
        import ray  # noqa: PLC0415 (an optional extra: pip install .[ray])
    except ImportError:
        raise RuntimeError("--ray needs Ray: pip install 'facet0-cell[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=None if address == LOCAL_RAY else address, include_dashboard=False,
                 log_to_driver=False, **({"num_cpus": parallel} if address == LOCAL_RAY else {}))
    remote = ray.remote(num_cpus=1, max_retries=0)(function)
    waiting = [remote.remote(job) for job in jobs]
    try:
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in waiting:
            ray.cancel(ref, force=True)
        if started_here:
            ray.shutdown()
