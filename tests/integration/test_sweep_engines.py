"""The sweep's engines and faults with real processes: parity of --jobs 1, --jobs 2 and a 2-worker
dask LocalCluster; kill -9 of the sweep process midway, then the same command again; a dask worker
killed during a task and a raising point in the same cluster run. Coarse DP grids and 20-90 s of
FTP75 keep each point well under a second; every wait is bounded."""

import faulthandler
import functools
import json
import os
import signal
import subprocess
import sys
import time

import cloudpickle
import pandas as pd
import pytest

import sweep_helpers
from splitsearch.study.sweep import load_sweep_config, plan_sweep, run_sweep
from splitsearch.study.sweep_engines import DaskEngine, PoolEngine

TIMING = ["solve_s"]  # wall time per point: the only column allowed to differ between runs


@pytest.fixture(autouse=True)
def _bounded():
    """A hung cluster must not hang the suite: dump the stacks and exit after 240 s."""
    faulthandler.dump_traceback_later(240, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


def _values(table):
    return table.drop(columns=TIMING).reset_index(drop=True)


def test_parity_jobs_1_jobs_2_local_cluster_and_scheduler_address(tmp_path):
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6, 2.2), k2=(1.8,), end_s=30)
    tables = {}
    for name, kwargs in (("jobs1", {"jobs": 1}), ("jobs2", {"jobs": 2}), ("local2", {"scheduler": "local:2"})):
        result = run_sweep(path, tmp_path / name, reports=False, **kwargs)
        tables[name] = result.table
        on_disk = pd.read_parquet(tmp_path / name / "sweep.parquet")
        pd.testing.assert_frame_equal(_values(on_disk), _values(result.table), check_exact=True)
        assert list(pd.read_csv(tmp_path / name / "sweep.csv")["key"]) == list(on_disk["key"])
    reference = tables["jobs1"]
    assert len(reference) == 4 and (reference["status"] == "ok").all()
    # an existing cluster by its address (what `dask scheduler` + `dask worker` give)
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0",
                      memory_limit="1GiB", silence_logs=50) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        tables["address"] = run_sweep(path, tmp_path / "address", scheduler=cluster.scheduler_address, reports=False).table
    for name in ("jobs2", "local2", "address"):
        pd.testing.assert_frame_equal(_values(tables[name]), _values(reference), check_exact=True)


SWEEP_CMD = """
import sys
from splitsearch.study.sweep import run_sweep
if __name__ == "__main__":
    run_sweep(sys.argv[1], sys.argv[2], scheduler="local:2", reports=False)
"""


def _start(script, config, run):
    return subprocess.Popen([sys.executable, str(script), str(config), str(run)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _cleanup(proc):
    """Kill what is left of the sweep's process group (cluster processes orphaned by the kill)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def test_kill_9_of_the_sweep_midway_then_rerun_gives_the_uninterrupted_table(tmp_path):
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40), (40, 20), (30, 30)), k1=(1.6, 2.2), k2=(1.8, 2.0),
                                     designs=("PT1",), end_s=90, extra="batch_size = 1")
    expected_keys = [t.key for t in plan_sweep(load_sweep_config(path))]
    assert len(expected_keys) == 12
    script = tmp_path / "sweep_cmd.py"
    script.write_text(SWEEP_CMD)
    run = tmp_path / "run"
    proc = _start(script, path, run)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list((run / "points").glob("*.json"))) < 2 and proc.poll() is None:
            time.sleep(0.01)
        done_before = len(list((run / "points").glob("*.json")))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        _cleanup(proc)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    assert 2 <= done_before < 12, f"the kill came too late or too early ({done_before} of 12 points)"
    assert not (run / "sweep.parquet").exists()
    for point in (run / "points").glob("*.json"):  # every point file is whole
        assert json.loads(point.read_text())["key"] == point.stem
    # the same command again
    proc = _start(script, path, run)
    try:
        _, err = proc.communicate(timeout=180)
    finally:
        _cleanup(proc)
    assert proc.returncode == 0, err.decode()[-2000:]
    resumed = pd.read_parquet(run / "sweep.parquet")
    assert list(resumed["key"]) == expected_keys  # exactly the expected points, in config order, none twice
    assert sorted(p.stem for p in (run / "points").glob("*.json")) == sorted(expected_keys)
    summary = json.loads((run / "summary.json").read_text())["sweep"]
    assert summary["skipped_existing"] >= done_before and summary["computed"] == 12 - summary["skipped_existing"]
    uninterrupted = run_sweep(path, tmp_path / "reference", jobs=1, reports=False).table
    pd.testing.assert_frame_equal(_values(resumed), _values(uninterrupted), check_exact=True)


def test_worker_killed_during_a_task_and_a_raising_point_on_a_local_cluster(tmp_path):
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40), (40, 20)), k1=(1.6, 2.2), k2=(1.8,), designs=("PT1",),
                                     end_s=20, extra="batch_size = 1")
    marker = tmp_path / "killed.pid"
    kill = functools.partial(sweep_helpers.killing_once, str(marker), 1.6, 40.0)
    raising = functools.partial(sweep_helpers.raising_at, 2.2, 20.0)

    def compute(vehicle, trace, charge, soc_target):
        if vehicle.mg1.rated_power_kw == 40.0:
            return kill(vehicle, trace, charge, soc_target)
        return raising(vehicle, trace, charge, soc_target)

    cloudpickle.register_pickle_by_value(sweep_helpers)
    try:
        engine = DaskEngine(local_workers=2, memory_limit="1GiB")
        result = run_sweep(path, tmp_path / "run", engine=engine, compute=compute, reports=False)
    finally:
        cloudpickle.unregister_pickle_by_value(sweep_helpers)
    assert marker.is_file() and int(marker.read_text()) != os.getpid()  # a worker process died in the task
    t = result.table
    status = dict(zip(zip(t["mg1_kw"], t["k1"]), t["status"]))
    assert status == {(20.0, 1.6): "ok", (20.0, 2.2): "error", (40.0, 1.6): "ok", (40.0, 2.2): "ok"}
    assert t.loc[t["status"] == "error", "reason"].iloc[0] == "error: RuntimeError: injected failure at K1 = 2.2"
    reference = run_sweep(path, tmp_path / "reference", jobs=1, reports=False).table
    ok = t["status"] == "ok"
    pd.testing.assert_frame_equal(_values(t[ok]), _values(reference[ok]), check_exact=True)


def test_a_dead_pool_worker_is_replaced_and_its_points_rerun(tmp_path):
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6, 2.2), k2=(1.8,), designs=("PT1",), end_s=20,
                                     extra="batch_size = 1")
    marker = tmp_path / "killed.pid"
    compute = functools.partial(sweep_helpers.killing_once, str(marker), 2.2, 20.0)
    result = run_sweep(path, tmp_path / "run", engine=PoolEngine(2), compute=compute, reports=False)
    assert marker.is_file() and int(marker.read_text()) != os.getpid()
    assert list(result.table["status"]) == ["ok", "ok"]
    reference = run_sweep(path, tmp_path / "reference", jobs=1, reports=False).table
    pd.testing.assert_frame_equal(_values(result.table), _values(reference), check_exact=True)


POOL_CMD = """
import sys
from splitsearch.study.sweep import run_sweep
if __name__ == "__main__":
    run_sweep(sys.argv[1], sys.argv[2], jobs=2, reports=False)
"""


def test_pool_workers_exit_when_the_sweep_is_killed(tmp_path):
    """From the attacker probe: a kill -9 of the sweep alone (not its process group) left its two
    pool workers running, orphaned, for minutes; they now notice their parent is gone and exit."""
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40), (40, 20), (30, 30)), k1=(1.6, 2.2), k2=(1.8, 2.0),
                                     designs=("PT1",), end_s=90, extra="batch_size = 1")
    script = tmp_path / "pool_cmd.py"
    script.write_text(POOL_CMD)
    run = tmp_path / "run"
    proc = _start(script, path, run)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list((run / "points").glob("*.json"))) < 1 and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before the kill"
        proc.send_signal(signal.SIGKILL)  # the driver only: its workers stay in the process group
        proc.wait(timeout=30)
        left = True
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and left:
            try:
                os.killpg(proc.pid, 0)  # any process of the group still alive?
                time.sleep(0.2)
            except ProcessLookupError:
                left = False
        assert not left, "pool workers outlived the killed sweep by 20 s"
    finally:
        _cleanup(proc)
        proc.stderr.close()
