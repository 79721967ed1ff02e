"""The parallel runners: input order kept, and the DDP's backend keeps its workers (loky would
restart a worker that grew by 300 MB, with a warning, after every DDP)."""

import os
import time
import warnings

import numpy as np

import pytest

from splitsearch.parallel import make_runner

_HELD = []


def _grow(i: int) -> int:
    """A task that keeps 320 MB in its worker (as a DDP's tables outlive it in the allocator) and
    takes over a second (loky checks a worker's memory once a second)."""
    _HELD.append(np.ones(40_000_000))
    time.sleep(1.2)
    return i * i


def test_the_ddp_backend_keeps_order_and_its_workers_without_warnings():
    done = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = make_runner(2, pool=True).map(_grow, list(range(6)), progress=lambda d, n: done.append((d, n)))
    assert out == [0, 1, 4, 9, 16, 25] and done[-1] == (6, 6)
    assert not [w for w in caught if "worker stopped" in str(w.message)], [str(w.message) for w in caught]


def _fail(i: int) -> int:
    if i == 2:
        raise ValueError("item 2")
    return i


def test_a_task_error_is_raised_in_the_caller():
    with pytest.raises(ValueError, match="item 2"):
        make_runner(2, pool=True).map(_fail, [0, 1, 2, 3])


def _fail_first(i: int) -> int:
    if i == 0:
        raise ValueError("item 0")
    time.sleep(10)
    return i


def test_a_failed_task_stops_the_others_at_once():
    """The error comes back without waiting for the running task (10 s) or the queued ones (40 s more)."""
    start = time.perf_counter()
    with pytest.raises(ValueError, match="item 0"):
        make_runner(2, pool=True).map(_fail_first, list(range(10)))
    assert time.perf_counter() - start < 7.0


def _die(i: int) -> int:
    if i == 1:
        os._exit(9)  # as a worker killed by the OOM killer or kill -9
    time.sleep(0.2)
    return i


def test_a_dead_worker_is_one_clear_error():
    """A killed DDP pool worker used to end the command in a raw BrokenProcessPool traceback."""
    from splitsearch.errors import WorkerDiedError

    with pytest.raises(WorkerDiedError, match="a worker process died"):
        make_runner(2, pool=True).map(_die, [0, 1, 2, 3])


SCRIPT = """
import os, sys, time
from splitsearch.parallel import make_runner

def busy(i):
    open(os.path.join(sys.argv[1], f"{os.getpid()}.pid"), "w").close()
    end = time.time() + 60
    while time.time() < end:
        pass
    return i

make_runner(2).map(busy, list(range(4)))
"""


def test_screening_workers_exit_when_their_parent_is_killed(tmp_path):
    """Attacker probe: after a kill -9 of `screen`, its loky workers finished their chunks and idled
    for five minutes on the cores the rerun needed."""
    import signal
    import subprocess
    import sys

    script = tmp_path / "job.py"
    script.write_text(SCRIPT)
    parent = subprocess.Popen([sys.executable, str(script), str(tmp_path)])
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob("*.pid"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    pids = [int(p.stem) for p in tmp_path.glob("*.pid")]
    assert len(pids) == 2
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 8
    alive = pids
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [pid for pid in pids if _alive(pid)]
    assert not alive


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie not reaped yet is gone for this purpose
        return f.read().split(")")[-1].split()[0] != "Z"
