"""Machine sizing (thesis section 4.2): the battery rule, speed-scaled maps and the required rating."""

import math

import numpy as np
import pytest

from splitsearch.errors import ConfigError
from splitsearch.powertrain.components import MotorGenerator
from splitsearch.powertrain.sizing import strings_to_carry, window_power_limits_w, with_mg_ratings
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.screen.criteria import ScreeningCriteria
from splitsearch.screen.drivability import check_design
from splitsearch.screen.sizing import at_rating, required_rating


@pytest.fixture(scope="module")
def hmmwv(repo_root):
    return load_vehicle_config(repo_root / "configs" / "hmmwv.toml")


@pytest.fixture(scope="module")
def criteria(repo_root):
    return ScreeningCriteria(vehicle=str(repo_root / "configs" / "hmmwv.toml"))


def test_carry_rule_gives_the_shipped_pack_and_is_the_fewest_strings(hmmwv):
    # configs/hmmwv.toml: 60 modules x 3 strings for 2 x 30 kW
    assert strings_to_carry(hmmwv, 60e3) == 3
    for power_w in (60e3, 120e3, 250e3):
        n = strings_to_carry(hmmwv, power_w)
        cfg = with_mg_ratings(hmmwv, power_w / 2e3, power_w / 2e3)
        assert cfg.battery.strings == n
        pt = build_powertrain(cfg, "C0 0C S0 RS")
        assert min(window_power_limits_w(pt.battery, 0.4, 0.7)) >= power_w
        fewer = build_powertrain(cfg.model_copy(update={"battery": cfg.battery.model_copy(update={"strings": n - 1})}), "C0 0C S0 RS")
        assert n == 1 or min(window_power_limits_w(fewer.battery, 0.4, 0.7)) < power_w
        # the vehicle carries the scaled machines and pack (Table 4.1's mass excludes them)
        assert pt.mass_kg == pytest.approx(5112 + pt.mg1.mass_kg + pt.mg2.mass_kg + pt.battery.mass_kg)


def test_bad_ratings_are_config_errors(hmmwv):
    with pytest.raises(ConfigError, match="mg1.rated_power_kw"):
        with_mg_ratings(hmmwv, math.inf, 30)
    with pytest.raises(ConfigError, match="battery rule"):
        with_mg_ratings(hmmwv, 30, 30, battery="bigger")


def test_speed_scaled_map_moves_the_efficiency_with_the_speed_axis():
    base = MotorGenerator.load("MC_PM49")
    fast = base.speed_scaled(2 * base.max_speed_radps)
    assert fast.max_speed_radps == pytest.approx(2 * base.max_speed_radps)
    assert fast.rated_power_w == pytest.approx(2 * base.rated_power_w)  # same torque at twice the speed
    w, t = 0.3 * base.max_speed_radps, 0.4 * base.max_torque_nm_vs_speed.max()
    assert fast.efficiency(2 * w, t) == pytest.approx(base.efficiency(w, t), rel=1e-12)
    lo, hi = base.torque_limits(w)
    lo2, hi2 = fast.torque_limits(2 * w)
    np.testing.assert_allclose([lo2, hi2], [lo, hi], rtol=1e-12)
    # then torque-scaled to a rating: a 30 kW machine with twice the top speed has half the torque
    rated = fast.scaled(30e3)
    assert rated.rated_power_w == pytest.approx(30e3)
    assert rated.max_torque_nm_vs_speed.max() == pytest.approx(base.scaled(30e3).max_torque_nm_vs_speed.max() / 2)
    with pytest.raises(ConfigError, match="top speed"):
        base.speed_scaled(-1.0)


@pytest.mark.parametrize("code", ["C0 0C S0 RS", "S0 0C C0 RS"])
def test_required_rating_passes_and_one_step_below_fails(code, criteria):
    row = required_rating(code, criteria, check_design)
    p = row["required_mg_kw"]
    assert 30 < p < criteria.sizing.cap_kw
    assert check_design(code, at_rating(criteria, p, p))["passed"]
    below = check_design(code, at_rating(criteria, p - 1, p - 1))
    assert not below["passed"]
    assert row["required_binding"] == below["binding_constraint"]


def test_a_design_no_rating_helps_reports_inf_and_why(criteria):
    # torque scaling leaves speeds alone: an MG speed limit that binds at 300 kW binds at any rating
    code = "R0 0C S0 CS"
    row = required_rating(code, criteria, check_design)
    assert row["required_mg_kw"] == np.inf
    assert row["required_binding"] == "mg1_speed"
    assert "cap" in row["sizing_note"]
    assert not check_design(code, at_rating(criteria, 1000, 1000))["passed"]


def test_sizing_columns_do_not_depend_on_jobs(criteria):
    import pandas as pd

    from splitsearch.parallel import make_runner
    from splitsearch.screen.drivability import drivability_stage

    designs = pd.DataFrame({"design": ["C0 0C S0 RS", "R0 CC S0 0S", "R0 0C S0 CS", "S0 0C C0 RS"],
                            "mode2": ["C0 0C SR RS", "R0 CC SR 0S", "", ""]})
    one = drivability_stage(designs, criteria, make_runner(1))
    two = drivability_stage(designs, criteria, make_runner(2), chunks=4)
    pd.testing.assert_frame_equal(one, two)
    assert {"required_mg_kw", "required_binding", "launch_shift_s"} <= set(one.columns)
    assert one["required_mg_kw"].iloc[2] == float("inf") and np.isfinite(one["required_mg_kw"].iloc[:2]).all()
