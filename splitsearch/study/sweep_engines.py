"""Engines that run batches of independent work items and hand each batch's results back as they complete.

Used by the sweep (:mod:`splitsearch.study.sweep`); an engine knows nothing of DDP points. Every
engine takes ``fn`` (a picklable function from a batch to its list of results), ``on_batch(batch,
results)`` and ``on_failed(batch, why)``, both called in the driver process:

* :class:`SerialEngine` — this process, in order (``--jobs 1``);
* :class:`PoolEngine` — a local process pool (``--jobs N``, spawned workers);
* :class:`DaskEngine` — dask.distributed: an existing scheduler (``--scheduler tcp://HOST:PORT``)
  or a ``LocalCluster`` on loopback (``--scheduler local:N``).
"""

from __future__ import annotations

import os
import threading
import uuid
from typing import Callable

from splitsearch.errors import ConfigError
from splitsearch.parallel import exit_with_parent


OnBatch = Callable[[list, list], None]  # (batch, its results in order)
OnFailed = Callable[[list, str], None]  # (batch, why it produced no results)


MAX_JOBS_PER_CORE = 4
CONNECT_TIMEOUT_S = 10  # a scheduler that does not answer within this is reported (a cluster's scheduler answers in well under a second)


class SerialEngine:
    """In this process, in order (``--jobs 1``)."""

    workers = 1

    def run(self, batches, fn, on_batch: OnBatch, on_failed: OnFailed) -> None:
        for batch in batches:
            on_batch(batch, fn(batch))

    def describe(self) -> str:
        return "in process"


class PoolEngine:
    """A local process pool (``--jobs N``); a pool broken by a dead worker is replaced and the
    unfinished batches are run again (at most ``restarts`` times)."""

    def __init__(self, workers: int, restarts: int = 2):
        self.workers, self.restarts = workers, restarts

    def describe(self) -> str:
        return f"process pool, {self.workers} workers"

    def run(self, batches, fn, on_batch: OnBatch, on_failed: OnFailed) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        pending = list(batches)
        for attempt in range(self.restarts + 1):
            if not pending:
                return
            broken = []
            with ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"), initializer=exit_with_parent,
                                     initargs=(os.getpid(),)) as pool:
                futures = {pool.submit(fn, batch): batch for batch in pending}
                for future in as_completed(futures):
                    batch = futures[future]
                    try:
                        results = future.result()
                    except BrokenProcessPool:
                        broken.append(batch)
                        continue
                    except Exception as exc:  # e.g. a function that cannot be pickled
                        on_failed(batch, f"{type(exc).__name__}: {exc}")
                        continue
                    on_batch(batch, results)
            pending = broken
        for batch in pending:
            on_failed(batch, f"the worker process died {self.restarts + 1} times")


class DaskEngine:
    """dask.distributed: an existing scheduler (``tcp://HOST:PORT``) or a ``LocalCluster`` of
    ``local_workers`` single-threaded worker processes on loopback. Each batch is one task with
    ``retries``; a task whose worker dies is rescheduled by the scheduler (up to its
    ``allowed-failures``); what still fails is recorded as errors."""

    def __init__(self, address: str | None = None, local_workers: int | None = None, retries: int = 2,
                 memory_limit: str | int = "4GiB"):
        self.address, self.local_workers, self.retries, self.memory_limit = address, local_workers, retries, memory_limit
        self.workers = local_workers or 1

    def describe(self) -> str:
        return f"dask LocalCluster, {self.local_workers} workers" if self.local_workers else f"dask scheduler {self.address}"

    def _client(self):
        from distributed import Client, LocalCluster

        if self.local_workers:
            cluster = LocalCluster(n_workers=self.local_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=":0", memory_limit=self.memory_limit, silence_logs=50)
            return Client(cluster), cluster
        # in a thread with a deadline of its own: a server that is not a dask scheduler can hold the
        # handshake open (seen: an HTTP server) or answer garbage (an HTTP proxy: a 3 EiB message length)
        got: dict = {}

        def connect():
            try:
                got["client"] = Client(self.address, timeout=CONNECT_TIMEOUT_S)
            except BaseException as exc:  # noqa: BLE001 (reported below, whatever it is)
                got["error"] = exc

        thread = threading.Thread(target=connect, daemon=True)
        thread.start()
        thread.join(CONNECT_TIMEOUT_S + 5)
        if "client" in got:
            return got["client"], None
        why = got.get("error")
        why = f"{type(why).__name__}: {why}" if why is not None else f"no dask scheduler answered within {CONNECT_TIMEOUT_S + 5} s"
        raise ConfigError(f"--scheduler {self.address}: cannot connect: {why.splitlines()[0][:300]}")

    def run(self, batches, fn, on_batch: OnBatch, on_failed: OnFailed) -> None:
        from distributed import as_completed

        client, cluster = self._client()
        try:
            if not self.local_workers:
                self.workers = max(1, len(client.scheduler_info().get("workers", {})))
            futures, token = {}, uuid.uuid4().hex[:8]  # a fresh key per run: a shared cluster never hands back an old result
            for i, batch in enumerate(batches):
                future = client.submit(fn, batch, retries=self.retries, pure=False, key=f"splitsearch-batch-{token}-{i}")
                futures[future.key] = (future, batch)
            for future in as_completed([f for f, _ in futures.values()]):
                batch = futures[future.key][1]
                if future.status == "finished":
                    on_batch(batch, future.result())
                else:
                    exc = future.exception()
                    on_failed(batch, f"{type(exc).__name__}: {exc}")
                future.release()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def make_engine(jobs: int | None = None, scheduler: str | None = None, memory_limit: str | int = "4GiB"):
    """``jobs`` (1: this process; N: a process pool; None: all cores) or ``scheduler``
    (``tcp://HOST:PORT``, or ``local:N`` for a dask LocalCluster with N workers)."""
    if scheduler is not None and jobs is not None:
        raise ConfigError("give either --jobs or --scheduler, not both")
    if scheduler is not None:
        if scheduler.startswith("local:"):
            n = scheduler.split(":", 1)[1]
            cores = os.cpu_count() or 1
            if not (n.isdigit() and 1 <= int(n) <= MAX_JOBS_PER_CORE * cores):  # local:100000 used to start spawning for minutes
                raise ConfigError(f"--scheduler {scheduler!r}: local:N needs a worker count N of 1 to {MAX_JOBS_PER_CORE * cores} on this machine "
                                  f"({MAX_JOBS_PER_CORE} per core, as --jobs)")
            return DaskEngine(local_workers=int(n), memory_limit=memory_limit)
        protocol, _, rest = scheduler.partition("://")
        host, _, port = rest.rpartition(":")
        if not (protocol == "tcp" and host and port.isdigit() and 1 <= int(port) <= 65535):
            raise ConfigError(f"--scheduler {scheduler!r}: allowed: tcp://HOST:PORT (a running dask scheduler; PORT 1-65535) or local:N")
        return DaskEngine(address=scheduler, memory_limit=memory_limit)
    cores = os.cpu_count() or 1
    jobs = cores if jobs is None else jobs
    if not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"--jobs {jobs!r}: must be >= 1")
    if jobs > MAX_JOBS_PER_CORE * cores:
        raise ConfigError(f"--jobs {jobs}: at most {MAX_JOBS_PER_CORE * cores} on this machine ({MAX_JOBS_PER_CORE} per core; each worker holds a DDP of ~1 GB)")
    return SerialEngine() if jobs == 1 else PoolEngine(jobs)
