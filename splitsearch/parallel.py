"""Parallel runners, injected into stages (kernels never import joblib).

A runner maps a pure function over a list of chunks and returns the results in input order, so a
stage's table does not depend on the runner or on the number of jobs.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Callable, Iterable, Protocol, Sequence, TypeVar

from splitsearch.errors import ConfigError, WorkerDiedError

T = TypeVar("T")
R = TypeVar("R")


class Runner(Protocol):
    def map(self, fn: Callable[[T], R], items: Sequence[T], progress: Callable[[int, int], None] | None = None) -> list[R]: ...


class SequentialRunner:
    """Runs everything in this process, in order; ``progress(done, total)`` after each item."""

    def map(self, fn, items, progress=None):
        out = []
        for item in items:
            out.append(fn(item))
            if progress is not None:
                progress(len(out), len(items))
        return out


class JoblibRunner:
    """joblib (loky processes) with ``n_jobs`` workers; results come back in input order. The
    workers exit with this process (:func:`exit_with_parent`): after a kill -9 loky's own would
    finish their chunks and idle for five minutes, orphaned, on the cores the next run needs."""

    def __init__(self, n_jobs: int = 1):
        self.n_jobs = n_jobs

    def map(self, fn, items, progress=None):
        from joblib import Parallel, delayed, parallel_config

        with parallel_config(backend="loky", initializer=exit_with_parent, initargs=(os.getpid(),)):
            if progress is None:
                return list(Parallel(n_jobs=self.n_jobs)(delayed(fn)(item) for item in items))
            out = []
            for result in Parallel(n_jobs=self.n_jobs, return_as="generator")(delayed(fn)(item) for item in items):
                out.append(result)  # in input order
                progress(len(out), len(items))
            return out


def exit_with_parent(parent_pid: int) -> None:
    """In a pool worker: exit when the process that started it is gone (a kill -9 of the parent
    would otherwise leave its workers running, orphaned, for as long as their task takes)."""

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


class PoolRunner:
    """A process pool (spawned workers that exit with this process) with ``n_jobs`` workers kept
    for the whole map; results and ``progress`` in input order, a task's exception raised here.
    For the DDP: loky (:class:`JoblibRunner`) restarts a worker whose memory grew by 300 MB since
    its first task, with a "worker stopped" warning, and a DDP worker grows by more than that."""

    def __init__(self, n_jobs: int = 1):
        self.n_jobs = n_jobs

    def map(self, fn, items, progress=None):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures.process import BrokenProcessPool

        items = list(items)
        out = []
        pool = ProcessPoolExecutor(min(workers(self.n_jobs), max(1, len(items))), mp_context=multiprocessing.get_context("spawn"),
                                   initializer=exit_with_parent, initargs=(os.getpid(),))
        try:
            for future in [pool.submit(fn, item) for item in items]:
                out.append(future.result())
                if progress is not None:
                    progress(len(out), len(items))
        except BaseException as exc:  # a task's error or Ctrl-C: stop the others now rather than run every queued task first
            for process in list((getattr(pool, "_processes", None) or {}).values()):
                process.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
            if isinstance(exc, BrokenProcessPool):
                raise WorkerDiedError(f"a worker process died (killed, or out of memory) after {len(out)} of {len(items)} tasks; "
                                      "nothing of this run was committed: run it again") from None
            raise
        pool.shutdown(wait=True)
        return out


def max_jobs() -> int:
    """The most workers allowed: four per core (more only adds processes and semaphores)."""
    return 4 * (os.cpu_count() or 1)


def check_jobs(jobs: int) -> int:
    """``jobs`` if it is -1 or in 1..:func:`max_jobs`; else :class:`ConfigError`."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or not (jobs == -1 or 1 <= jobs <= max_jobs()):
        raise ConfigError(f"--jobs {jobs}: must be >= 1 and <= {max_jobs()} (4 per core on this machine), or -1 for all cores")
    return jobs


def workers(jobs: int) -> int:
    """Processes a ``jobs`` value starts (-1: one per core)."""
    return (os.cpu_count() or 1) if jobs == -1 else max(1, jobs)


def make_runner(jobs: int, pool: bool = False) -> Runner:
    """``jobs == 1``: sequential; otherwise that many workers (-1: all cores): joblib's, or with
    ``pool`` a plain process pool (:class:`PoolRunner`, for the DDP)."""
    check_jobs(jobs)
    return SequentialRunner() if jobs == 1 else (PoolRunner(jobs) if pool else JoblibRunner(jobs))


def chunked(items: Sequence[T], n_chunks: int) -> list[list[T]]:
    """Split into at most ``n_chunks`` contiguous chunks (order kept)."""
    items = list(items)
    n_chunks = max(1, min(n_chunks, len(items)))
    size = -(-len(items) // n_chunks)
    return [items[i : i + size] for i in range(0, len(items), size)]


def flatten(chunks: Iterable[list[R]]) -> list[R]:
    return [x for chunk in chunks for x in chunk]


class WithProgress:
    """A runner that also carries a ``progress(done, total)`` callback for the work it runs
    (:func:`splitsearch.screen.base.apply_checks` reports designs done through it); ``map`` is the inner runner's."""

    def __init__(self, runner: Runner, progress: Callable[[int, int], None]):
        self.runner = runner
        self.progress = progress

    def map(self, fn, items, progress=None):
        return self.runner.map(fn, items, progress)
