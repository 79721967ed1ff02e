import json
from importlib import resources

import numpy as np
import pytest

from splitsearch.powertrain.components import Battery, Engine, MotorGenerator, bilinear
from splitsearch.errors import ConfigError


def _json(name):
    return json.loads(resources.files("splitsearch.data").joinpath("components").joinpath(f"{name}.json").read_text())


def slow_bilinear(xs, ys, table, x, y):
    """Obvious scalar twin of components.bilinear (clamped)."""
    x = min(max(x, xs[0]), xs[-1])
    y = min(max(y, ys[0]), ys[-1])
    i = max(j for j in range(len(xs) - 1) if xs[j] <= x)
    k = max(j for j in range(len(ys) - 1) if ys[j] <= y)
    fx = (x - xs[i]) / (xs[i + 1] - xs[i])
    fy = (y - ys[k]) / (ys[k + 1] - ys[k])
    return (1 - fx) * (1 - fy) * table[i][k] + (1 - fx) * fy * table[i][k + 1] + fx * (1 - fy) * table[i + 1][k] + fx * fy * table[i + 1][k + 1]


def test_bilinear_matches_slow_twin():
    e = Engine.load("FC_PRIUS_JPN")
    rng = np.random.default_rng(3)
    xs = rng.uniform(50, 450, 300)
    ys = rng.uniform(-10, 120, 300)
    fast = bilinear(e.speed_radps, e.torque_nm, e.fuel_rate_gps, xs, ys)
    slow = [slow_bilinear(e.speed_radps, e.torque_nm, e.fuel_rate_gps, x, y) for x, y in zip(xs, ys)]
    np.testing.assert_allclose(fast, slow, rtol=1e-12)


def numpy_bilinear(x_axis, y_axis, table, x, y, extrapolate_y_low=False):
    """The whole-array numpy expression the compiled bilinear replaced (kept as its twin)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    xc = np.minimum(np.maximum(x, x_axis[0]), x_axis[-1])
    ix = np.minimum(np.maximum(np.searchsorted(x_axis, xc, side="right") - 1, 0), len(x_axis) - 2)
    fx = (xc - x_axis[ix]) / (x_axis[ix + 1] - x_axis[ix])
    yc = np.minimum(y, y_axis[-1]) if extrapolate_y_low else np.minimum(np.maximum(y, y_axis[0]), y_axis[-1])
    iy = np.minimum(np.maximum(np.searchsorted(y_axis, yc, side="right") - 1, 0), len(y_axis) - 2)
    fy = (yc - y_axis[iy]) / (y_axis[iy + 1] - y_axis[iy])
    return (1 - fx) * ((1 - fy) * table[ix, iy] + fy * table[ix, iy + 1]) + fx * ((1 - fy) * table[ix + 1, iy] + fy * table[ix + 1, iy + 1])


@pytest.mark.parametrize("extrapolate", [False, True])
def test_compiled_bilinear_is_bit_identical_to_the_numpy_expression(extrapolate):
    """On and off the axes' points, beyond both ends, broadcast shapes and scalars."""
    e = Engine.load("FC_PRIUS_JPN")
    rng = np.random.default_rng(5)
    xs = np.r_[rng.uniform(0, 600, 500), e.speed_radps, e.speed_radps[0] - 1, e.speed_radps[-1] + 1]
    ys = np.r_[rng.uniform(-50, 150, 500), e.torque_nm[: len(e.speed_radps)].repeat(1)[: len(e.speed_radps)], -100.0, 500.0][: xs.size]
    ys = np.resize(ys, xs.shape)
    fast = bilinear(e.speed_radps, e.torque_nm, e.fuel_rate_gps, xs, ys, extrapolate)
    assert np.array_equal(fast, numpy_bilinear(e.speed_radps, e.torque_nm, e.fuel_rate_gps, xs, ys, extrapolate))
    grid = bilinear(e.speed_radps, e.torque_nm, e.fuel_rate_gps, xs[:7, None], ys[None, :5], extrapolate)
    assert grid.shape == (7, 5)
    assert np.array_equal(grid, numpy_bilinear(e.speed_radps, e.torque_nm, e.fuel_rate_gps, xs[:7, None], ys[None, :5], extrapolate))
    scalar = bilinear(e.speed_radps, e.torque_nm, e.fuel_rate_gps, 300.0, 50.0, extrapolate)
    assert np.ndim(scalar) == 0 and scalar == numpy_bilinear(e.speed_radps, e.torque_nm, e.fuel_rate_gps, 300.0, 50.0, extrapolate)


@pytest.mark.parametrize("name", ["MC_PM49", "MC_PRIUS_JPN"])
def test_compiled_electrical_power_is_bit_identical_to_the_numpy_expression(name):
    """Eq. (2.10) compiled in one pass against the numpy expression it replaced: η from the
    efficiency map at (|ω|, ±T) (a forward-only map mirrored), P = T·ω/η motoring, T·ω·η
    generating — both signs of speed and torque, off the map, broadcast shapes and scalars."""
    mg = MotorGenerator.load(name)
    rng = np.random.default_rng(7)
    w = np.r_[rng.uniform(-1.2, 1.2, 400) * mg.speed_radps[-1], 0.0, -mg.speed_radps[1], mg.speed_radps[2]]
    t = np.r_[rng.uniform(-1.3, 1.3, 400) * mg.torque_nm.max(), 5.0, -7.0, 0.0]

    def numpy_power(speed, torque):
        mech = np.asarray(torque) * np.asarray(speed)
        flip = (np.asarray(speed) < 0) & (mg.speed_radps[0] >= 0)
        eta = numpy_bilinear(mg.speed_radps, mg.torque_nm, mg.efficiency_map, np.where(flip, -speed, speed), np.where(flip, -torque, torque))
        return np.where(mech > 0, mech / eta, mech * eta)

    assert np.array_equal(mg.electrical_power(w, t), numpy_power(w, t))
    grid = mg.electrical_power(w[:6, None], t[None, :4])
    assert grid.shape == (6, 4) and np.array_equal(grid, numpy_power(w[:6, None], t[None, :4]))
    assert np.ndim(mg.electrical_power(-300.0, 40.0)) == 0 and mg.electrical_power(-300.0, 40.0) == numpy_power(-300.0, 40.0)


def test_prius_engine_figures_from_provenance():
    e = Engine.load("FC_PRIUS_JPN")
    assert e.rated_power_w == pytest.approx(42714, abs=1)
    grid_w, grid_t = np.meshgrid(e.speed_radps, e.torque_nm, indexing="ij")
    inside = grid_t <= e.max_torque(grid_w)
    bsfc = e.fuel_rate_gps * 3.6e6 / (grid_w * grid_t)
    assert bsfc[inside].min() == pytest.approx(219.37, abs=0.01)


def test_fuel_is_zero_at_closed_throttle_and_positive_when_idling():
    e = Engine.load("FC_PRIUS_JPN")
    w = 150.0
    assert e.fuel_rate(w, e.closed_throttle_torque(w)) == 0.0
    assert e.fuel_rate(w, 0.0) > 0.0
    assert e.torque_from_throttle(0.0, w) == pytest.approx(-40.0)
    assert e.torque_from_throttle(1.0, w) == pytest.approx(e.max_torque(w))


def test_optimal_line_is_the_least_fuel_speed_for_each_power():
    e = Engine.load("FC_PRIUS_JPN")
    line = e.optimal_line(n_speeds=121, n_powers=40)
    speeds = np.linspace(e.min_speed_radps, e.max_speed_radps, 121)
    for p, w_best, f_best in zip(line.power_w, line.speed_radps, line.fuel_rate_gps):
        feasible = [w for w in speeds if p / w <= e.max_torque(w) + 1e-9]
        brute = min(float(e.fuel_rate(w, p / w)) for w in feasible)
        assert f_best == pytest.approx(brute, rel=1e-12)


def test_engine_scaling_keeps_efficiency_and_hits_power():
    e = Engine.load("FC_CI119")
    s = e.scaled(180e3)
    assert s.rated_power_w == pytest.approx(180e3)
    factor = 180e3 / e.rated_power_w
    assert factor == pytest.approx(1.4882, abs=1e-4)  # PROVENANCE: fc_trq_scale for 180 kW
    w, t = 200.0, 250.0
    assert s.efficiency(w, t * factor) == pytest.approx(e.efficiency(w, t), rel=1e-12)
    assert s.max_speed_radps == e.max_speed_radps


def test_fc_ci119_covers_the_thesis_speed_grid():
    e = Engine.load("FC_CI119")
    assert e.min_speed_radps * 30 / np.pi <= 1000 and e.max_speed_radps * 30 / np.pi >= 3000


def test_motor_power_eq_2_10_four_quadrants():
    m = MotorGenerator.load("MC_PRIUS_JPN")
    for w, t in [(300.0, 100.0), (-300.0, -100.0), (300.0, -100.0), (-300.0, 100.0)]:
        eta = float(m.efficiency(w, t))
        p = float(m.electrical_power(w, t))
        if w * t > 0:
            assert p == pytest.approx(w * t / eta) and p > w * t  # motoring draws more
        else:
            assert p == pytest.approx(w * t * eta) and abs(p) < abs(w * t)  # generating returns less
    assert m.efficiency(300.0, 100.0) == m.efficiency(-300.0, -100.0)


def test_motor_scaling_35_kw_as_in_the_thesis():
    m = MotorGenerator.load("MC_PRIUS_JPN")
    assert m.rated_power_w == pytest.approx(30.5e3, rel=0.01)
    s = m.scaled(35e3)
    assert s.rated_power_w == pytest.approx(35e3)
    k = 35e3 / m.rated_power_w
    assert s.efficiency(200.0, 100.0 * k) == pytest.approx(m.efficiency(200.0, 100.0))
    lo, hi = s.torque_limits(50.0)
    assert hi == pytest.approx(305 * k) and lo == pytest.approx(-305 * k)


def test_generator_map_uses_shaft_torque_convention():
    g = MotorGenerator.load("GC_PRIUS_JPN")
    raw = _json("GC_PRIUS_JPN")
    # the file's +45 N·m input torque (generating) at +3000 rpm is our −45 N·m at +3000 rpm
    i = raw["speed_rpm"].index(3000.0)
    j = raw["torque_nm"].index(45.0)
    assert g.efficiency(raw["speed_radps"][i], -45.0) == pytest.approx(raw["efficiency"][i][j])
    assert g.rated_power_w == pytest.approx(15080, rel=1e-3)


def test_battery_pack_figures_from_provenance():
    b = Battery.load("ESS_NIMH6", 40)
    assert b.voc(0.5) == pytest.approx(307.6, abs=0.1)
    assert b.resistance(0.5, 1.0) == pytest.approx(1.072, abs=1e-3)
    assert b.resistance(0.5, -1.0) == pytest.approx(0.784, abs=1e-3)
    assert b.mass_kg == pytest.approx(39.9, abs=0.1)


@pytest.mark.parametrize("power", [-20e3, -5e3, 0.0, 1e3, 10e3, 18e3])
def test_battery_current_is_the_physical_root_of_eq_2_13(power):
    b = Battery.load("ESS_NIMH6", 40)
    soc = 0.55
    i = float(b.current(soc, power))
    voc, r = float(b.voc(soc)), float(b.resistance(soc, power))
    assert voc * i - i * i * r == pytest.approx(power, abs=1e-6)
    assert abs(i - power / voc) < abs(i - (voc / r - power / voc))  # the root near P/V_oc, not V_oc/R
    assert b.soc_rate(soc, power) == pytest.approx(-i / (6.0 * 3600))


def test_battery_power_limits_respect_voltage_window():
    b = Battery.load("ESS_NIMH6", 40)
    lo, hi = (float(x) for x in b.power_limits(0.6))
    i_hi, i_lo = float(b.current(0.6, hi)), float(b.current(0.6, lo))
    assert float(b.voc(0.6)) - i_hi * float(b.resistance(0.6, hi)) == pytest.approx(b.min_voltage_v, rel=1e-6)
    assert float(b.voc(0.6)) - i_lo * float(b.resistance(0.6, lo)) == pytest.approx(b.max_voltage_v, rel=1e-6)


def test_parallel_strings_scale_capacity_and_resistance():
    one, three = Battery.load("ESS_NIMH6", 60, 1), Battery.load("ESS_NIMH6", 60, 3)
    assert three.capacity_ah == pytest.approx(3 * one.capacity_ah)
    assert three.resistance(0.5, 1) == pytest.approx(one.resistance(0.5, 1) / 3)
    assert three.voc(0.5) == one.voc(0.5)


def test_unknown_component_suggests_closest():
    with pytest.raises(ConfigError) as info:
        Engine.load("FC_PRIUS")
    assert "closest: FC_PRIUS_JPN" in str(info.value)


def test_user_component_json_validated(tmp_path):
    data = _json("MC_PM49")
    data["speed_radps"] = list(reversed(data["speed_radps"]))
    path = tmp_path / "bad_motor.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="strictly increasing"):
        MotorGenerator.load(str(path))
    data = _json("FC_PRIUS_JPN")
    data["fuel_rate_gps"] = data["fuel_rate_gps"][:-1]
    path = tmp_path / "bad_engine.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="shape"):
        Engine.load(str(path))
    good = tmp_path / "good_engine.json"
    good.write_text(json.dumps(_json("FC_PRIUS_JPN")))
    assert Engine.load(str(good)).rated_power_w == pytest.approx(Engine.load("FC_PRIUS_JPN").rated_power_w)


@pytest.mark.parametrize("jitter", [0.0, 1e-7, 0.15, 0.39, 3.0])
def test_axis_cell_is_numpys_clipped_searchsorted(jitter):
    """The compiled cell finder against ``clip(searchsorted(axis, v, "right") - 1, 0, n - 2)``: on an
    even axis, one jittered by up to ``jitter`` steps (up to 0.15 surely the branch-free guess path;
    0.39 either path), an uneven one (the walk), at every axis point, just beside each, between them
    and below the axis."""
    from splitsearch.powertrain.interp import axis_cell, inverse_step

    rng = np.random.default_rng(11)
    n, step = 18, 52.36
    axis = np.arange(n) * step + rng.uniform(-jitter, jitter, n) * step * (jitter < 1)
    if jitter >= 1:  # an uneven axis (as MC_PM49's torque axis): gaps of 1-3 steps
        axis = np.cumsum(rng.uniform(1, 3, n)) * step
    axis = np.sort(axis)
    inv = inverse_step(axis)
    if jitter <= 0.15 or jitter >= 1:
        assert (inv < 0) == (jitter <= 0.15)
    eps = np.spacing(axis)
    values = np.r_[axis, axis - eps, axis + eps, rng.uniform(axis[0], axis[-1], 2000), axis[0] - 5.0]
    values = np.minimum(values, axis[-1])  # callers clamp at the top (bilinear) or return early (np.interp)
    expected = np.clip(np.searchsorted(axis, values, side="right") - 1, 0, n - 2)
    assert [axis_cell(axis, v, inv) for v in values] == list(expected)


def test_compiled_interp_at_is_numpys_interp():
    """The scalar np.interp of the compiled DP code: bit for bit numpy's, on the MG torque curves,
    at random speeds, at every axis point and beside it, beyond both ends and at NaN."""
    from numba import njit

    from splitsearch.powertrain.interp import interp_at

    @njit
    def many(x, xp, fp):
        out = np.empty(x.size)
        for i in range(x.size):
            out[i] = interp_at(x[i], xp, fp)
        return out

    mg = MotorGenerator.load("MC_PM49")
    rng = np.random.default_rng(13)
    xp = mg.speed_radps
    x = np.r_[rng.uniform(-100, 1.2 * xp[-1], 20000), xp, np.nextafter(xp, np.inf), np.nextafter(xp, -np.inf), np.nan]
    for fp in (mg.max_torque_nm_vs_speed, mg.max_gen_torque_nm_vs_speed):
        assert np.array_equal(many(x, xp, fp), np.interp(x, xp, fp), equal_nan=True)
