from pathlib import Path

import numpy as np
import pytest

from splitsearch.errors import ConfigError, DesignCodeError
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

ROOT = Path(__file__).resolve().parents[2]  # the repository root: tests do not depend on the working folder

PRIUS = str(ROOT / "configs/prius_ths.toml")
HMMWV = str(ROOT / "configs/hmmwv.toml")


def test_prius_config():
    pt = build_powertrain(load_vehicle_config(PRIUS))
    assert pt.design.code == "C R S out"
    assert pt.gear_ratios == (2.6,)  # ring 78 / sun 30
    assert pt.mass_kg == 1368
    assert pt.mg2.rated_power_w == pytest.approx(35e3)
    assert pt.mg1.rated_power_w == pytest.approx(15.08e3, rel=1e-3)
    assert pt.engine.rated_power_w == pytest.approx(42.71e3, rel=1e-3)
    assert pt.battery.modules == 40


def test_hmmwv_config_runs_with_any_design():
    config = load_vehicle_config(HMMWV)
    assert config.design.code is None
    with pytest.raises(ConfigError, match="no design"):
        build_powertrain(config)
    for code in ("C0 0C S0 RS", "R0 CC S0 0S"):
        pt = build_powertrain(config, code)
        assert pt.design.code == code
        assert pt.engine.rated_power_w == pytest.approx(180e3)
        assert pt.mg1.rated_power_w == pytest.approx(30e3) and pt.mg2.rated_power_w == pytest.approx(30e3)
        assert pt.gear_ratios == (2.0, 2.0)
        # Table 4.1's 5112 kg excludes MGs and battery
        assert pt.mass_kg == pytest.approx(5112 + pt.mg1.mass_kg + pt.mg2.mass_kg + pt.battery.mass_kg)


def test_hmmwv_battery_takes_the_mgs_power_over_the_soc_window():
    pt = build_powertrain(load_vehicle_config(HMMWV), "C0 0C S0 RS")
    soc = np.linspace(0.4, 0.7, 31)
    lo, hi = pt.battery.power_limits(soc)
    total = pt.mg1.rated_power_w + pt.mg2.rated_power_w
    assert (hi >= total).all() and (-lo >= total).all()


def write(tmp_path, text, base=PRIUS):
    source = Path(base).read_text()
    path = tmp_path / "v.toml"
    path.write_text(text(source) if callable(text) else text)
    return path


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda s: s.replace("mass_kg = 1368", "mass_kg = -5"), "[vehicle.mass_kg] -5: must be > 0"),
        (lambda s: s.replace("soc_min = 0.4", "soc_min = 1.4"), "[battery.soc_min] 1.4: must be <= 1"),
        (lambda s: s.replace("soc_initial = 0.6", "soc_initial = 0.9"), "soc_initial 0.9 must lie in [soc_min, soc_max]"),
        (lambda s: s.replace("drag_coefficient = 0.3", "drag_coefficent = 0.3"), "[vehicle.drag_coefficent] unknown key; did you mean 'drag_coefficient'?"),
        (lambda s: s.replace('map = "FC_PRIUS_JPN"', 'map = "FC_PRIUS"'), "closest: FC_PRIUS_JPN"),
        (lambda s: s.replace("gear_ratios = [2.6]", "gear_ratios = [-2.6]"), "every K must be > 1"),
        (lambda s: s.replace("gear_ratios = [2.6]", "gear_ratios = [0.8]"), "every K must be > 1"),
    ],
)
def test_config_errors_name_field_value_and_range(tmp_path, edit, message):
    path = write(tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        build_powertrain(load_vehicle_config(path))
    assert message in str(info.value)


def test_design_failing_rank_is_rejected():
    with pytest.raises(DesignCodeError, match="fails the rank check"):
        build_powertrain(load_vehicle_config(HMMWV), "CR 0C S0 R0")
