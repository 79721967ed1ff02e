"""Issue 10 fixes that are not one bad command line: grids, strict JSON, the numba cache, config paths."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from splitsearch.config import Grid
from splitsearch.errors import ConfigError
from splitsearch.parallel import check_jobs, max_jobs
from splitsearch.study import report
from splitsearch.study.jobs import load_main_config

REPO = Path(__file__).resolve().parents[2]


def _strict_json(text: str):
    def reject(name):
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=reject)


@pytest.mark.parametrize("start, stop, step", [(0, 1, 0.6), (0, 1, 0.3), (0.4, 0.7, 0.003), (-55, 55, 2.5), (0, 1, 0.7), (0.5, 0.5, 3)])
def test_grid_values_never_pass_stop_and_keep_exact_multiples(start, stop, step):
    values = Grid(start=start, stop=stop, step=step).values()
    assert values[0] == start and values[-1] <= stop + 1e-12
    assert stop - values[-1] < step  # nothing missing at the top
    np.testing.assert_allclose(np.diff(values), step)
    if abs((stop - start) / step - round((stop - start) / step)) < 1e-9:
        assert values[-1] == pytest.approx(stop)  # a range that is a multiple of the step ends on stop


@pytest.mark.parametrize("step", [1.6, 1.0000001, 5])
def test_grid_step_beyond_its_range_is_rejected(step):
    with pytest.raises(ValueError, match="exceeds the range"):
        Grid(start=0, stop=1, step=step)


@pytest.mark.parametrize("field", ["start", "stop", "step"])
@pytest.mark.parametrize("value", [float("inf"), float("nan")])
def test_grid_rejects_non_finite_bounds(field, value):
    bounds = {"start": 0.0, "stop": 1.0, "step": 0.1, field: value}
    with pytest.raises(ValueError, match="finite"):
        Grid(**bounds)


def test_json_outputs_are_strict_json_with_nulls_explained(tmp_path):
    path = report.write_json({"summary": {"fuel_economy_mpg": float("inf"), "soc": [0.6, np.nan]}, "ok": 1.5}, tmp_path, "x")
    data = _strict_json(path.read_text())
    assert data["summary"] == {"fuel_economy_mpg": None, "soc": [0.6, None]} and data["ok"] == 1.5
    assert set(data["null_fields"]) == {"summary.fuel_economy_mpg", "summary.soc[1]"}
    assert data["null_fields"]["summary.fuel_economy_mpg"].startswith("inf")
    report.update_summary(tmp_path, "stage", {"ratio": float("-inf")})
    assert _strict_json((tmp_path / "summary.json").read_text())["stage"]["ratio"] is None


def test_simulate_json_is_strict_when_no_fuel_is_burned(tmp_path, capsys):
    from splitsearch.cli import main

    cycle = tmp_path / "standstill.csv"
    cycle.write_text("time_s,speed_mps\n0,0\n1,0\n2,0\n3,0\n")
    code = main(["simulate", "--vehicle", str(REPO / "configs/prius_ths.toml"), "--cycle", str(cycle), "--run", str(tmp_path / "run"), "--no-plots"])
    capsys.readouterr()
    assert code == 0
    text = (tmp_path / "run" / "simulate.json").read_text()
    data = _strict_json(text)  # was NaN/Infinity: not JSON
    assert data["summary"]["fuel_g"] == 0
    assert data["null_fields"]


def test_kernel_imports_and_runs_where_numba_finds_no_cache_locator():
    # IPythonCacheLocator alone finds no place outside IPython: numba's "no locator available" error
    # at import, as on a read-only install; the kernel must compile in memory instead.
    env = {**os.environ, "NUMBA_CACHE_LOCATOR_CLASSES": "IPythonCacheLocator"}
    code = ("from splitsearch.dp import kernel; import numpy as np\n"
            "cols = np.array([[200.0], [0.1], [0.1], [-5e4], [5e4]])\n"
            "print(kernel.next_soc(1000.0, 0.6, cols, 0, 1.0 / 21600.0)[0])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert 0.5 < float(done.stdout.strip()) < 0.6


def test_jobs_bounds():
    assert check_jobs(1) == 1 and check_jobs(-1) == -1 and check_jobs(max_jobs()) == max_jobs()
    for bad in (0, -2, max_jobs() + 1, 10**20, True):
        with pytest.raises(ConfigError, match="--jobs"):
            check_jobs(bad)


def test_main_config_paths_resolve_against_its_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a working folder with no configs/ in it
    cfg = load_main_config(REPO / "configs/ci.toml")
    assert Path(cfg.search.criteria) == REPO / "configs/screening.toml"
    assert Path(cfg.ddp.vehicle) == REPO / "configs/hmmwv.toml"
    assert Path(cfg.run.dir) == REPO / "results/ci"
    cfg = load_main_config(REPO / "configs/default.toml")
    assert Path(cfg.run.dir) == REPO / "results/default"


def test_vehicle_map_path_resolves_against_the_vehicle_file(tmp_path, monkeypatch):
    from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

    folder = tmp_path / "cars"
    folder.mkdir()
    (folder / "engine.json").write_text((REPO / "splitsearch/data/components/FC_CI119.json").read_text())
    (folder / "car.toml").write_text((REPO / "configs/hmmwv.toml").read_text().replace('map = "FC_CI119"', 'map = "engine.json"'))
    monkeypatch.chdir(tmp_path)
    config = load_vehicle_config(folder / "car.toml")
    assert Path(config.engine.map) == folder / "engine.json"
    assert build_powertrain(config, "C0 0C S0 RS").engine.name


def test_main_config_is_checked_before_anything_is_written(tmp_path):
    config = tmp_path / "job.toml"
    config.write_text('[run]\ndir = "out"\njobs = 1\n[search]\nstages = ["rank", "mechanical-point", "mode-shift"]\n'
                      f'criteria = "{REPO / "configs/screening.toml"}"\n[ddp]\nvehicle = "{REPO / "configs/hmmwv.toml"}"\n'
                      'grid_steps = { soc = 0.5 }\n')
    with pytest.raises(ConfigError, match=r"\[ddp.grid_steps.soc\] 0.5: step 0.5 exceeds the range"):
        load_main_config(config)
    assert not (tmp_path / "out").exists()


def test_memory_guard_refuses_oversized_grids_fast_with_estimate_and_limit(tmp_path, capsys, monkeypatch):
    import time

    from splitsearch.cli import main

    monkeypatch.setenv("SPLITSEARCH_MEMORY_LIMIT_GB", "")  # unset (empty); restored after the test
    criteria = tmp_path / "fine.toml"
    criteria.write_text((REPO / "configs/screening.toml").read_text().replace('"hmmwv.toml"', f'"{REPO / "configs/hmmwv.toml"}"')
                        .replace("throttle = { start = 0.0, stop = 1.0, step = 0.05 }", "throttle = { start = 0.0, stop = 1.0, step = 1e-7 }"))
    vehicle = tmp_path / "fine_soc.toml"
    vehicle.write_text((REPO / "configs/prius_ths.toml").read_text().replace("soc = { start = 0.4, stop = 0.7, step = 0.003 }",
                                                                              "soc = { start = 0.4, stop = 0.7, step = 1e-6 }"))
    run = tmp_path / "run"  # the guard speaks before the (here missing) input table is read
    for argv in (["screen", "--stage", "drivability", "--run", str(run), "--config", str(criteria)],
                 ["ddp", "--vehicle", str(vehicle), "--cycle", "FTP75", "--run", str(tmp_path / "ddp")]):
        start = time.perf_counter()
        code = main(argv)
        seconds = time.perf_counter() - start
        err = capsys.readouterr().err
        assert code == 2 and seconds < 2.0, (seconds, err)
        assert err.startswith("error: ") and err.count("\n") == 1
        assert "GB of memory, more than the limit of" in err and "50% of this machine's" in err
    assert not run.exists() and not (tmp_path / "ddp").exists()
    # the limit can be raised (here: lowered, so that a normal run is refused, proving the option is read)
    code = main(["--memory-limit", "0.0001", "ddp", "--vehicle", str(REPO / "configs/prius_ths.toml"), "--cycle", "UDDS", "--run", str(tmp_path / "ddp")])
    assert code == 2 and "limit of 0.0001 GB (SPLITSEARCH_MEMORY_LIMIT_GB / --memory-limit)" in capsys.readouterr().err


def test_memory_estimate_matches_the_arrays_the_dp_allocates():
    from splitsearch.memory import DDP_CACHE_BYTES_PER_CANDIDATE, DDP_STEP_CACHE_ENTRIES, PROCESS_BYTES, ddp_bytes

    # J, V ((N + 1) x states x SOC float64) and the int16 policy (N x states x SOC x 4) dominate at fine SOC grids
    n, modes, states, soc = 1874, 1, 62, 101
    exact = 2 * (n + 1) * modes * states * soc * 8 + n * modes * states * soc * 4 * 2
    assert exact + PROCESS_BYTES <= ddp_bytes(n, modes, states, soc, 0) <= 1.01 * exact + PROCESS_BYTES
    # the steps held for reuse: at most DDP_STEP_CACHE_ENTRIES of them, never more than the cycle has
    more = ddp_bytes(n, modes, states, soc, 1000) - ddp_bytes(n, modes, states, soc, 0)
    short = ddp_bytes(5, modes, states, soc, 1000) - ddp_bytes(5, modes, states, soc, 0)
    assert more - short == (DDP_STEP_CACHE_ENTRIES - 5) * 1000 * DDP_CACHE_BYTES_PER_CANDIDATE
