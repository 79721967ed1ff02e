"""Pinned figures: the numbers the code gave at commit 2cdace3 (before the issue-9 restructuring),
so that a refactor that changes a result fails loudly. Deterministic code: tolerances are tight
(rel 1e-9); a change of the physics, the grids or the tie-breaking moves them far more."""

import numpy as np
import pytest

from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

REL = 1e-9


@pytest.fixture(scope="module")
def prius(repo_root):
    return build_powertrain(load_vehicle_config(repo_root / "configs/prius_ths.toml"))


# fuel_g, fuel_economy_mpg, soc_end, soc_corrected_mpg of the rule-based simulation (full cycles)
SIMULATION = {
    "FTP75": (515.487713762332, 60.72674871438129, 0.5551352119518994, 58.156941115933726),
    "HWFET": (443.6523150205097, 65.54786387984898, 0.5798870525427362, 64.1120020132808),
}


@pytest.mark.parametrize("cycle", sorted(SIMULATION))
def test_prius_rule_based_simulation_is_pinned(prius, cycle):
    from splitsearch.sim import simulate

    result = simulate(prius, cycles.load(cycle))
    s = result.summary
    got = (s["fuel_g"], s["fuel_economy_mpg"], s["soc_end"], s["soc_corrected_mpg"])
    np.testing.assert_allclose(got, SIMULATION[cycle], rtol=REL, atol=0)
    assert result.audit["balanced"] and abs(result.audit["imbalance_relative"]) < 1e-12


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
                               (105.51177948115846, 20.220841262457252, 0.5500217063437206, 19.07915945725733), rtol=REL, atol=0)
    # Re-pinned deliberately (issue 11): 108.94 -> 105.51 g. Under Table 5.2's control the pre-filter now solves every
    # candidate while decelerating and limits_ok judges a braking MG2 by the brake rule at either limit (a
    # backwards-turning MG2 in mode 2 regenerates with a positive torque), the engine-off decisions are parametrised
    # by either machine and the brake alone is a candidate: more braking transitions, so the optimum can only fall.
    np.testing.assert_allclose(s["soc_corrected_mpg"], 20.23153141994922, rtol=REL, atol=0)
