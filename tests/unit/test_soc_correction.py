"""One SOC correction for every charge mode (issue 10): a run that ends above its start SOC never
gets a lower corrected mpg than its raw one, and one that ends below never a higher one."""

from pathlib import Path

import numpy as np
import pytest

from splitsearch.config import Grid
from splitsearch.dp import Grids, solve
from splitsearch.powertrain.cycles import Cycle
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def case():
    config = load_vehicle_config(REPO / "configs/prius_ths.toml")
    section = config.ddp.model_copy(update={
        "engine_speed_rpm": Grid(start=1000, stop=2000, step=100), "soc": Grid(start=0.5, stop=0.7, step=0.01),
        "throttle": Grid(start=0.0, stop=1.0, step=0.25), "mg1_torque_nm": Grid(start=-50, stop=50, step=5),
    })
    speeds = np.array([0, 1, 2.5, 4, 5, 5.5, 5, 3, 1, 0], dtype=float)
    return build_powertrain(config), Cycle("gentle", np.arange(len(speeds), dtype=float), speeds), Grids.from_config(section)


@pytest.mark.parametrize("charge", ["interpolate", "hard", "penalty"])
def test_corrected_mpg_is_on_the_side_of_raw_that_the_soc_change_says(case, charge):
    pt, cycle, grids = case
    s = solve(pt, cycle, grids, charge, 0.6, soc_spread=0.05).summary
    assert s["feasible"]
    assert s["soc_correction"].startswith("battery chemical energy") and s["soc_correction"].endswith("(every charge mode)")
    checked = 0
    for t in (t for t in s["traces"] if t["feasible"]):
        dsoc = t["soc_end"] - t["soc_start"]
        if dsoc > 1e-6:  # ended above its start: charging cost fuel, so the corrected figure is higher
            assert t["soc_corrected_mpg"] > t["fuel_economy_mpg"], t
        elif dsoc < -1e-6:
            assert t["soc_corrected_mpg"] < t["fuel_economy_mpg"], t
        checked += 1
    assert checked >= 1
    main = min(s["traces"], key=lambda t: abs(t["soc_start"] - 0.6))
    assert s["soc_corrected_mpg"] == main["soc_corrected_mpg"]
    if abs(s["soc_end"] - s["soc_start"]) > 1e-6:
        assert s["soc_corrected_mpg"] != s["fuel_economy_mpg"]  # penalty/hard: no longer the raw figure


def test_interpolate_traces_end_on_both_sides(case):
    pt, cycle, grids = case
    s = solve(pt, cycle, grids, "interpolate", 0.6, soc_spread=0.05).summary
    signs = {np.sign(round(t["soc_end"] - t["soc_start"], 6)) for t in s["traces"] if t["feasible"]}
    assert {1.0, -1.0} <= signs  # the property above was checked for runs ending above and below their start
    assert np.isfinite(s["interpolated_mpg"])  # the thesis's interpolation is still reported
    # on this 10 s cycle a spread of ±0.05 SOC is far from linear: the interpolation is 40 % off, and says so
    gap = abs(s["interpolated_mpg"] - s["soc_corrected_mpg"]) / s["soc_corrected_mpg"]
    assert gap > 0.2 and f"is {100 * gap:.0f} % from the SOC-corrected" in s["interpolation_note"], s["interpolation_note"]
    near = solve(pt, cycle, grids, "interpolate", 0.6, soc_spread=0.003).summary
    assert abs(near["interpolated_mpg"] - near["soc_corrected_mpg"]) < 0.05 * near["soc_corrected_mpg"] and near["interpolation_note"] == ""


def test_ddp_engine_map_points_lie_under_the_max_torque_curve(case):
    from splitsearch.plotting import ddp_engine_points

    pt, cycle, grids = case
    bench = solve(pt, cycle, grids, "penalty", 0.6)
    frame = bench.trajectory.frame
    speed, torque, on = ddp_engine_points(frame)
    assert on.any()
    limit = pt.engine.max_torque(np.asarray(speed)[on])
    assert (np.asarray(torque)[on] <= limit + 1e-9).all()
    # and they are the speeds the torque came from: throttle -> torque at the step's start speed
    np.testing.assert_allclose(np.asarray(torque)[on], pt.engine.torque_from_throttle(frame["throttle"][on], np.asarray(speed)[on]))
