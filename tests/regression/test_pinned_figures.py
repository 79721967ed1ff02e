"""Pinned figures: the numbers the code gave at commit 2cdace3 (before the issue-9 restructuring),
so that a refactor that changes a result fails loudly. Deterministic code: tolerances are tight
(rel 1e-9); a change of the physics, the grids or the tie-breaking moves them far more."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

REL = 1e-9


@pytest.fixture(scope="module")
def prius(repo_root):
    return build_powertrain(load_vehicle_config(repo_root / "configs/prius_ths.toml"))


# fuel_g, fuel_economy_mpg, soc_end, soc_corrected_mpg of the rule-based simulation (full cycles), under
# OpenBLAS's Haswell kernels. The rule-based controller's on/off decisions turn the last-bit differences
# between BLAS kernels into different runs: on one machine FTP75 gave 515.688 g with the Haswell kernels,
# 515.001 g with the Sandybridge ones, and 515.488 g was pinned on an earlier machine (its own kernels) —
# so the simulation runs in a process with the kernel fixed (any CPU with AVX2 runs it).
SIMULATION = {
    "FTP75": (515.6865621049698, 60.70333279600832, 0.5557443898304756, 58.16861965022971),
    "HWFET": (443.6523150205097, 65.54786387984898, 0.5798870525427362, 64.1120020132808),
}
BLAS_KERNEL = {"OPENBLAS_CORETYPE": "Haswell"}
_SIMULATE = """
import json, sys
from pathlib import Path
from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.sim import simulate
result = simulate(build_powertrain(load_vehicle_config(Path(sys.argv[1]))), cycles.load(sys.argv[2]))
s = result.summary
print(json.dumps([float(s["fuel_g"]), float(s["fuel_economy_mpg"]), float(s["soc_end"]), float(s["soc_corrected_mpg"]),
                  bool(result.audit["balanced"]), float(result.audit["imbalance_relative"])]))
"""


def _has_avx2() -> bool:
    try:
        return " avx2" in Path("/proc/cpuinfo").read_text()
    except OSError:
        return True  # not Linux: let OpenBLAS try


@pytest.mark.parametrize("cycle", sorted(SIMULATION))
def test_prius_rule_based_simulation_is_pinned(repo_root, cycle):
    if not _has_avx2():
        pytest.skip("the pinned figures are OpenBLAS's Haswell kernels', which need AVX2")
    run = subprocess.run([sys.executable, "-c", _SIMULATE, str(repo_root / "configs/prius_ths.toml"), cycle], capture_output=True,
                         text=True, env={**os.environ, **BLAS_KERNEL}, timeout=600)
    assert run.returncode == 0, run.stderr
    *got, balanced, imbalance = json.loads(run.stdout.strip().splitlines()[-1])
    np.testing.assert_allclose(got, SIMULATION[cycle], rtol=REL, atol=0)
    assert balanced and abs(imbalance) < 1e-12


def prius_ddp_grids(config):
    from splitsearch.config import Grid
    from splitsearch.dp import Grids

    return Grids.from_config(config.ddp.model_copy(update={
        "engine_speed_rpm": Grid(start=1000, stop=4000, step=100),
        "soc": Grid(start=0.4, stop=0.7, step=0.006),
        "throttle": Grid(start=0.0, stop=1.0, step=0.05),
        "mg1_torque_nm": Grid(start=-55, stop=55, step=5), "mg1_control": "torque_grid",  # pinned under Table 5.2's control
    }))


# cycle, end_s: fuel_g, fuel_economy_mpg, soc_end, interpolated_mpg (the thesis's interpolation, the former
# soc_corrected_mpg), steps with the engine not on->on; then the energy-equivalent soc_corrected_mpg (issue 10)
DDP = {
    ("FTP75", 300): (113.576521905385, 59.09947610625147, 0.5980187870414742, 58.64828908166906, 151),
    ("HWFET", 200): (101.21591198338471, 64.6411056637828, 0.5980262592063013, 64.08838237333208, 15),
}
# Re-pinned deliberately (issue 11): the engine-off and stopping decisions are also parametrised by MG2's torque
# (MG-relabelled twins agree) and a braking step may use the friction brake alone; more candidates, so the optimum
# can only fall: FTP75 113.632 -> 113.577 g, HWFET 101.253 -> 101.216 g.


DDP_CORRECTED = {("FTP75", 300): 58.58701896675279, ("HWFET", 200): 63.9766636638556}


@pytest.mark.parametrize("cycle,end_s", sorted(DDP))
def test_prius_ddp_is_pinned(prius, repo_root, cycle, end_s):
    """Coarser grid than the vehicle file's (one tenth of the time), engine-off state on, interpolated charge sustaining."""
    from splitsearch.dp import solve

    grids = prius_ddp_grids(load_vehicle_config(repo_root / "configs/prius_ths.toml"))
    bench = solve(prius, cycles.load(cycle).truncated(end_s), grids, "interpolate", 0.6)
    s = bench.summary
    assert s["feasible"]
    *figures, not_on = DDP[(cycle, end_s)]
    np.testing.assert_allclose((s["fuel_g"], s["fuel_economy_mpg"], s["soc_end"], s["interpolated_mpg"]), figures, rtol=REL, atol=0)
    np.testing.assert_allclose(s["soc_corrected_mpg"], DDP_CORRECTED[(cycle, end_s)], rtol=REL, atol=0)
    assert int((bench.trajectory.frame["kind"] != 0).sum()) == not_on  # engine-off, cranking and stopping steps
    assert s["audit"]["balanced"]


def test_hmmwv_two_mode_ddp_is_pinned(repo_root):
    """GM two-mode (C0 0C S0 RS / C0 0C SR RS) on FTP75's first 120 s at a coarse grid."""
    from splitsearch.config import Grid
    from splitsearch.dp import Grids, solve

    config = load_vehicle_config(repo_root / "configs/hmmwv.toml")
    section = config.ddp.model_copy(update={
        "engine_speed_rpm": Grid(start=1000, stop=3000, step=100),
        "soc": Grid(start=0.45, stop=0.65, step=0.01),
        "throttle": Grid(start=0.0, stop=1.0, step=0.1), "mg1_control": "torque_grid",  # pinned under Table 5.2's control
    })
    pt = build_powertrain(config.model_copy(update={"ddp": section}), "C0 0C S0 RS", "C0 0C SR RS")
    bench = solve(pt, cycles.load("FTP75").truncated(120), Grids.from_config(section), "interpolate", 0.55)
    s = bench.summary
    assert s["feasible"] and s["audit"]["balanced"]
    np.testing.assert_allclose((s["fuel_g"], s["fuel_economy_mpg"], s["soc_end"], s["interpolated_mpg"]),
                               (105.51177948115846, 20.220841262457252, 0.5500217063437206, 19.12649101891923), rtol=REL, atol=0)
    # Re-pinned deliberately (issue 11, V recorded as 0 where feasible): interpolated 19.0792 -> 19.1265 mpg. The
    # optimum from the grid SOC (fuel, mpg, SOC_end above) is unchanged to the last digit; two of the five traces from
    # off-grid start SOCs (0.535, 0.58) changed, because the kernel now records a least violation in (0, 1e-12] —
    # interpolation rounding, feasible by the tolerance — as 0 instead of carrying it, and the forward pass's
    # feasibility test at an off-grid SOC had been reading that noise.
    # Re-pinned deliberately (issue 11): 108.94 -> 105.51 g. Under Table 5.2's control the pre-filter now solves every
    # candidate while decelerating and limits_ok judges a braking MG2 by the brake rule at either limit (a
    # backwards-turning MG2 in mode 2 regenerates with a positive torque), the engine-off decisions are parametrised
    # by either machine and the brake alone is a candidate: more braking transitions, so the optimum can only fall.
    np.testing.assert_allclose(s["soc_corrected_mpg"], 20.23153141994922, rtol=REL, atol=0)
