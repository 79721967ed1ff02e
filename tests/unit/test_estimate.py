"""The fuel estimator (``splitsearch estimate``, issue 16 item 4): its compiled option table against the
numpy step-model path, its choice against a plain per-step loop, charge balance, the bisection's
monotonicity, infeasible steps, and the command's bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from splitsearch.cli import main
from splitsearch.dp.transitions import limits_ok
from splitsearch.powertrain import cycles
from splitsearch.powertrain.cycles import Cycle
from splitsearch.powertrain.step import StepModel
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.study import report
from splitsearch.study.estimate import Hulls, balance, estimate, integrate_soc, soc_change
from splitsearch.study.estimate_options import EstimateGrid, build_options
from splitsearch.study.estimate_run import EstimateJob, estimate_run
from splitsearch.study.plots import plot_estimate_vs_ddp, rank_agreement
from splitsearch.design.codes import code_id
from splitsearch.study.sweep import apply_overrides

GM = ("C0 0C S0 RS", "C0 0C SR RS")
TIMKEN_TWIN = ("R0 CC 0S S0", "R0 CC 0S SR")
GM_3PG_MODE1 = ("R00 00C SR0 0SS CC0", None)  # Table 3.1's GM three-PG two-mode, its first mode alone


def _config(repo_root, kw=60.0):
    return apply_overrides(load_vehicle_config(repo_root / "configs/hmmwv.toml"), None, None, kw, kw)


def _speeds(cycle, dt=1.0):
    n = int(np.floor(cycle.duration_s / dt + 1e-9))
    return cycle.speed_at(cycle.time_s[0] + dt * np.arange(n + 1))


@pytest.fixture(scope="module")
def gm(repo_root):
    config = _config(repo_root)
    return config, build_powertrain(config, *GM)


@pytest.fixture(scope="module")
def coarse(gm):
    return EstimateGrid.from_section(gm[0].ddp, 500, 0.25, 150)  # 5 speeds x 5 throttles + 5 engine-off MG1 torques


@pytest.mark.parametrize("design, kw", [(GM, 60.0), (TIMKEN_TWIN, 60.0), (GM, 15.0), (GM_3PG_MODE1, 60.0)])  # 15 kW: the brake takes the rest
def test_compiled_options_equal_the_step_model_path(repo_root, design, kw):
    config = _config(repo_root, kw)
    if design[0].count(" ") == 4:  # three PGs
        config = config.model_copy(update={"design": config.design.model_copy(update={"gear_ratios": [2.0, 2.0, 2.0]})})
    pt = build_powertrain(config, *design)
    speeds = _speeds(cycles.load("FTP75").truncated(330))
    grid = EstimateGrid.from_section(config.ddp, 250, 0.1, 60)
    fast = build_options(pt, speeds, 1.0, grid, 0.55, compiled=True)
    slow = build_options(pt, speeds, 1.0, grid, 0.55, compiled=False)
    assert 0.02 < slow.feasible.mean() < 0.95  # the limits bind: the comparison covers both sides
    np.testing.assert_array_equal(fast.feasible, slow.feasible)
    ok = slow.feasible
    np.testing.assert_allclose(fast.fuel_g[ok], slow.fuel_g[ok], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast.current_a[ok], slow.current_a[ok], rtol=1e-9, atol=1e-9)
    assert np.isinf(fast.fuel_g[~ok]).all()


def _twin_options(pt, v0, v1, grid, soc0):
    """Every option of one step by scalar step-model calls: a list of (fuel_g, current_a)."""
    options = []
    p_lo, p_hi = pt.battery.power_limits(soc0)
    for mode in pt.modes:
        step = StepModel(pt, mode)
        out = step.output_over_step(v0, v1, 1.0)
        for w in grid.engine_speed_radps:
            for thr in grid.throttle:
                t_e = float(pt.engine.torque_from_throttle(thr, w))
                t1, t2, tb = step.landing_torques(out, 0.0, t_e, w)
                state = step.evaluate(out, w, w, t_e, float(t1), float(t2), float(tb))
                options.append((state, float(pt.engine.fuel_rate(w, t_e))))
        for t1 in grid.mg1_torque_nm:
            t2, tb = step.mg2_with_brake(out, 0.0, float(t1), 0.0, M=step.M_locked)
            options.append((step.evaluate(out, 0.0, 0.0, 0.0, float(t1), float(t2), float(tb)), 0.0))
        lo2, hi2 = pt.mg2.torque_limits(step.mg_speeds(0.0, out.mid_radps)[1])
        for t2 in grid.mg1_torque_nm:  # MG2 given (within its limits), MG1 solved: the DDP's second engine-off parametrisation
            if lo2 - 1e-9 <= t2 <= hi2 + 1e-9:
                t1, tb = step.mg1_with_brake(out, 0.0, float(t2), 0.0, M=step.M_locked)
                options.append((step.evaluate(out, 0.0, 0.0, 0.0, float(t1), float(t2), float(tb)), 0.0))
        if out.accel_radps2 < 0:  # the friction brake alone
            M = step.M_locked
            options.append((step.evaluate(out, 0.0, 0.0, 0.0, 0.0, 0.0, (out.accel_radps2 - M[1, 1] * out.torque_nm) / M[1, 1]), 0.0))
    kept = []
    for state, fuel in options:
        p = float(state.battery_power_w())
        if bool(limits_ok(state)) and p_lo <= p <= p_hi:
            kept.append((fuel, float(pt.battery.current(soc0, p))))
    return kept


def test_choice_equals_a_plain_loop_over_options(gm, coarse):
    """The hull's choice at λ has the least fuel + λ·current of every option of its step (a plain loop)."""
    _, pt = gm
    speeds = _speeds(cycles.load("FTP75").truncated(60))
    table = build_options(pt, speeds, 1.0, coarse, 0.55)
    hulls = Hulls.of(table)
    lam_star = balance(table, hulls, 1.0 / pt.battery.capacity_c).lam
    twins = [_twin_options(pt, speeds[k], speeds[k + 1], coarse, 0.55) for k in range(len(speeds) - 1)]
    for lam in (0.0, 0.3 * lam_star, lam_star, 1.7 * lam_star + 0.01, 50.0):
        pick = hulls.choice(lam)[table.step_pair]
        for k, twin in enumerate(twins):
            u = table.step_pair[k]
            best = min(f + lam * i for f, i in twin)
            got = table.fuel_g[u, pick[k]] + lam * table.current_a[u, pick[k]]
            assert got == pytest.approx(best, rel=1e-9, abs=1e-9), (lam, k)
            assert len(twin) == int(table.feasible[u].sum())


def test_soc_change_is_monotone_in_the_factor(gm, coarse):
    _, pt = gm
    table = build_options(pt, _speeds(cycles.load("FTP75").truncated(200)), 1.0, coarse, 0.55)
    hulls = Hulls.of(table)
    weights = np.bincount(table.step_pair, minlength=len(table.pairs_mps)).astype(float)
    lams = np.r_[0.0, np.geomspace(1e-3, 1e3, 200)]
    d = [soc_change(table, hulls.choice(lam), weights, 1.0 / pt.battery.capacity_c) for lam in lams]
    assert np.all(np.diff(d) >= -1e-15)
    assert d[0] < 0 < d[-1]  # a bracket exists: least fuel drains the battery, a high price on it charges it
    # every breakpoint is where the choice changes, between them it does not
    inner = hulls.breaks[:, 1:][np.isfinite(hulls.breaks[:, 1:])]
    assert np.all(inner >= 0)


def test_estimate_ends_charge_sustaining(gm, repo_root):
    config, pt = gm
    cycle = cycles.load("FTP75").truncated(505)  # bag 1
    r = estimate(pt, cycle, EstimateGrid.from_section(config.ddp, 250, 0.1, 60), 0.55)
    s = r.summary
    assert s["feasible"] and s["balanced"]
    assert abs(s["soc_change_coulomb"]) < 5e-4  # the bisection lands on the breakpoint pair around ΔSOC = 0
    f = r.to_pandas()
    # Eqs. 2.12-2.13 through the SOC differ little from the Coulomb count at SOC_0; the speed jumps' energy comes on top
    options_only = integrate_soc(f["battery_power_w"].to_numpy(), 0.55, pt.battery.soc, pt.battery.voc_v, pt.battery.r_dis_ohm,
                                 pt.battery.r_chg_ohm, 1.0 / pt.battery.capacity_c)
    assert abs(options_only[-1] - 0.55) < 2e-3
    jumps = integrate_soc((f["battery_power_w"] + f["speed_jump_power_w"]).to_numpy(), 0.55, pt.battery.soc, pt.battery.voc_v,
                          pt.battery.r_dis_ohm, pt.battery.r_chg_ohm, 1.0 / pt.battery.capacity_c)
    assert s["soc_end"] == pytest.approx(jumps[-1], abs=1e-12) and s["speed_jump_mj"] == pytest.approx(f["speed_jump_power_w"].sum() / 1e6)
    assert len(f) == s["n_steps"] == 505
    # the chosen options re-evaluated by the step model carry the table's battery current
    np.testing.assert_allclose(pt.battery.current(0.55, f["battery_power_w"].to_numpy()), f["current_a"], rtol=1e-9, atol=1e-9)
    assert s["fuel_g"] == pytest.approx(f["fuel_g"].sum())
    assert 0 < s["soc_corrected_mpg"] < 200


def test_soc_integration_equals_the_battery_model(gm):
    _, pt = gm
    power = np.linspace(-60e3, 60e3, 97) * np.sin(np.arange(97))
    soc = integrate_soc(power, 0.55, pt.battery.soc, pt.battery.voc_v, pt.battery.r_dis_ohm, pt.battery.r_chg_ohm, 1.0 / pt.battery.capacity_c)
    expected = [0.55]
    for p in power:
        expected.append(expected[-1] - float(pt.battery.current(expected[-1], p)) / pt.battery.capacity_c)
    np.testing.assert_allclose(soc, expected, rtol=0, atol=1e-13)


def test_a_step_no_option_drives_is_named(repo_root):
    """5 kW machines cannot launch the HMMWV at 4 m/s² from rest: the estimate names the first step
    (a plain loop over its options finds none; the steps before it have some)."""
    config = _config(repo_root, 5.0)
    pt = build_powertrain(config, *GM)
    cycle = Cycle("launch", np.arange(8.0), np.array([0, 0, 0, 4, 8, 12, 16, 16.0]))
    grid = EstimateGrid.from_section(config.ddp, 500, 0.25, 150)
    r = estimate(pt, cycle, grid, 0.55)
    s = r.summary
    assert not s["feasible"] and s["infeasible_step"] == 2
    assert "step 2" in s["reason"] and s["binding_limit"] in s["reason"]
    assert s["binding_limit"] in ("mg1_speed", "mg2_speed", "mg1_torque", "mg2_torque", "battery_power", "brake_only_brakes")
    speeds = _speeds(cycle)
    assert all(_twin_options(pt, speeds[k], speeds[k + 1], grid, 0.55) for k in range(2))
    assert not _twin_options(pt, speeds[2], speeds[3], grid, 0.55)


def test_run_table_does_not_depend_on_jobs(repo_root, tmp_path):
    codes = [GM[0], TIMKEN_TWIN[0], "R0 CC S0 0S", "C0 0C RS S0"]  # the third with a second mode it cannot shift to synchronously
    shift = pd.DataFrame({"design_id": [code_id(c) for c in codes], "design": codes,
                          "mode2": [GM[1], TIMKEN_TWIN[1], GM[1], "C0 0C RS SR"], "passed": [True, True, True, False]})
    report.write_table(shift, tmp_path / "screen", "mode-shift")
    config = _config(repo_root)
    job = EstimateJob(config, ("FTP75",), tmp_path / "one", end_s=60.0, engine_speed_step_rpm=500, throttle_step=0.25, mg1_torque_step_nm=150)
    one = estimate_run(job, tmp_path / "screen", jobs=1)
    two = estimate_run(EstimateJob(config, ("FTP75",), tmp_path / "two", end_s=60.0, engine_speed_step_rpm=500, throttle_step=0.25,
                                   mg1_torque_step_nm=150), tmp_path / "screen", jobs=2)
    assert len(one) == 3 and one["feasible"].tolist() == [True, True, False]  # not the design that failed screening
    assert one["reason"].iloc[2].startswith("cannot build the powertrain: mode2")  # not a synchronous shift: a row, not a crash
    pd.testing.assert_frame_equal(one.drop(columns="seconds"), two.drop(columns="seconds"))
    assert (tmp_path / "one" / "estimate.csv").is_file() and (tmp_path / "one" / "estimate.json").is_file()


@pytest.mark.parametrize("extra, needle", [
    (["--throttle-step", "0"], "--throttle-step"),
    (["--engine-speed-step-rpm", "-50"], "--engine-speed-step-rpm"),
    (["--soc-start", "0.95"], "--soc-start"),
    (["--cycles", "NOPE"], "NOPE"),
    (["--end", "-3"], "--end"),
    (["--mg1-kw", "-1"], "--mg1-kw"),
    (["--from-screen", "somewhere"], "--from-screen"),
])
def test_cli_bad_input_exits_2_with_one_line(repo_root, tmp_path, capsys, extra, needle):
    run = tmp_path / "run"
    code = main(["estimate", "--vehicle", str(repo_root / "configs/hmmwv.toml"), "--design", GM[0], "--run", str(run), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error:") and needle in err[0]
    assert not run.exists()  # nothing written


def test_no_factor_balances_a_battery_nothing_can_charge(gm, coarse):
    """With the throttle closed the engine cannot charge: every factor drains the battery; the estimate
    says so with the largest SOC change it can reach, and the bisection's probes show the bracket."""
    _, pt = gm
    closed = EstimateGrid(coarse.engine_speed_radps, np.array([0.0]), coarse.mg1_torque_nm, True)
    r = estimate(pt, cycles.load("FTP75").truncated(120), closed, 0.55)
    s = r.summary
    assert not s["feasible"] and not s["balanced"] and s["infeasible_step"] is None
    assert "cannot sustain the charge" in s["reason"] and s["soc_change_coulomb"] < 0
    assert all(d < 0 for _, d in r.balance.iterations)


def test_one_design_run_writes_its_trajectory_and_plots(repo_root, tmp_path):
    config = _config(repo_root)
    job = EstimateJob(config, ("FTP75",), tmp_path / "run", *GM, end_s=90.0, engine_speed_step_rpm=500, throttle_step=0.25, mg1_torque_step_nm=150)
    table = estimate_run(job)
    direct = estimate(build_powertrain(config, *GM), cycles.load("FTP75").truncated(90.0), EstimateGrid.from_section(config.ddp, 500, 0.25, 150), 0.55)
    assert table["soc_corrected_mpg"].iloc[0] == direct.summary["soc_corrected_mpg"]
    trajectory = pd.read_parquet(tmp_path / "run" / "estimate_trajectory_FTP75.parquet")
    assert len(trajectory) == 90 and {"soc", "engine_torque_nm", "mode"} <= set(trajectory.columns)
    assert (tmp_path / "run" / "estimate_FTP75_trace.png").stat().st_size > 0
    assert (tmp_path / "run" / "estimate_FTP75_engine_map.png").stat().st_size > 0


def test_help_explains_the_command(capsys):
    assert main(["--help"]) == 0
    assert "(estimate)" in capsys.readouterr().out
    assert main(["estimate", "--help"]) == 0
    text = capsys.readouterr().out
    assert "<bool>" not in text and "equivalence factor" in text and "--from-screen" in text and "--mg1-kw" in text


def test_rank_agreement_and_the_scatter_plot(tmp_path):
    assert rank_agreement([1, 2, 3, 4], [10, 20, 30, 40])["spearman"] == pytest.approx(1.0)
    assert rank_agreement([1, 2, 3, 4], [4, 3, 2, 1])["spearman"] == pytest.approx(-1.0)
    # ties share their mean rank: ranks (1, 2.5, 2.5, 4) against (1, 3, 2, 4): Pearson of the ranks
    r = np.corrcoef([1, 2.5, 2.5, 4], [1, 3, 2, 4])[0, 1]
    assert rank_agreement([1, 2, 2, 3], [1, 3, 2, 4])["spearman"] == pytest.approx(r)
    st = rank_agreement([10, 20, np.nan, 5], [11, 18, 30, np.nan])  # only the points both have
    assert st["n"] == 2 and st["mae_pct"] == pytest.approx(10.0) and st["bias_pct"] == pytest.approx(0.0)
    table = pd.DataFrame({"ddp_mpg": [30.0, 35.0, np.nan], "estimate_mpg": [31.0, 36.5, 33.0], "group": ["a", "b", "a"]})
    assert plot_estimate_vs_ddp(table, tmp_path / "scatter.png").stat().st_size > 0


def test_step_pairs_equal_numpy_unique():
    from splitsearch.study.estimate_options import step_pairs

    v = np.round(np.abs(np.sin(np.arange(400) * 0.37)) * 8, 1)  # repeated pairs
    pairs, inverse = step_pairs(v)
    ref, ref_inv = np.unique(np.stack([v[:-1], v[1:]], axis=1), axis=0, return_inverse=True)
    np.testing.assert_array_equal(pairs, ref)
    np.testing.assert_array_equal(inverse, ref_inv.ravel())


def test_mg_relabelled_twins_have_the_same_engine_off_options(repo_root):
    """Engine off, the options are MG1 given and MG2 given (and the brake alone): swapping which machine is
    called MG1 (the GM two-mode and its twin, equal machines) gives the same (fuel, current) set at every step."""
    config = _config(repo_root)
    speeds = _speeds(cycles.load("FTP75").truncated(200))
    grid = EstimateGrid.from_section(config.ddp, 500, 0.25, 30)
    tables = [build_options(build_powertrain(config, *d), speeds, 1.0, grid, 0.55) for d in (GM, ("C0 0C RS S0", "C0 0C RS SR"))]
    off = ~tables[0].engine_on
    for u in range(len(tables[0].pairs_mps)):
        sets = [np.sort(np.round(t.current_a[u, off & t.feasible[u]], 9)) for t in tables]
        np.testing.assert_array_equal(*sets)
    assert sum(int((off & t.feasible[u]).sum()) for t in tables[:1] for u in range(len(t.pairs_mps))) > 0


def test_speed_jump_energy_is_the_change_of_kinetic_energy(gm):
    """Engine from rest to ω and back at one output speed: +½ΩᵀJΩ difference, then the same back (the jumps
    conserve energy); at standstill the first jump takes ½(J_e + J_1 N₀₀² + J_2 N₁₀²)ω²."""
    from splitsearch.study.estimate import speed_jump_energy_j

    _, pt = gm
    J, N = pt.inertias, pt.modes[0].N
    w = 150.0
    e = speed_jump_energy_j(pt, [w, 0.0, w, w], [0, 0, 0, 0], [0.0, 0.0, 5.0, 5.0])
    assert e[0] == pytest.approx(0.5 * (J[0] + J[2] * N[0, 0] ** 2 + J[3] * N[1, 0] ** 2) * w**2, rel=1e-12)
    assert e[1] == pytest.approx(-e[0], rel=1e-12) and e[3] == 0.0
    w_out = float(pt.output_speed_radps(5.0))
    w1, w2 = N[0, 0] * w + N[0, 1] * w_out, N[1, 0] * w + N[1, 1] * w_out
    expected = 0.5 * (J[0] * w**2 + J[2] * (w1**2 - (N[0, 1] * w_out) ** 2) + J[3] * (w2**2 - (N[1, 1] * w_out) ** 2))
    assert e[2] == pytest.approx(expected, rel=1e-12)


def test_priced_inertial_work_telescopes_to_the_speed_jumps(gm, coarse):
    """Σ jumps = Σ refunded inertial work + the two end terms, for any sequence of options (the separable
    form the choice prices, :func:`inertia_current_a`, against the replay's :func:`speed_jump_energy_j`)."""
    from splitsearch.powertrain.step import kinetic_energy_j
    from splitsearch.study.estimate import inertia_current_a, speed_jump_energy_j

    _, pt = gm
    speeds = _speeds(cycles.load("FTP75").truncated(150))
    table = build_options(pt, speeds, 1.0, coarse, 0.55)
    extra, key = inertia_current_a(pt, table, 1.0, 0.55)
    refund = extra[:, key] * float(pt.battery.voc(0.55))  # W per step (Δt = 1 s)
    rng = np.random.default_rng(3)
    option = np.array([rng.choice(np.flatnonzero(table.feasible[u])) for u in table.step_pair])
    w_e, mode = table.engine_speed_radps[option], table.mode[option]
    jumps = speed_jump_energy_j(pt, w_e, mode, speeds[:-1])
    assert np.abs(jumps).max() > 1e3  # the sequence jumps a lot: the identity is not trivial

    def ke(w, m, v):
        N, w_out = pt.modes[m].N, float(pt.output_speed_radps(v))
        return kinetic_energy_j(pt.inertias, w, w_out, N[0, 0] * w + N[0, 1] * w_out, N[1, 0] * w + N[1, 1] * w_out)

    ends = ke(w_e[-1], mode[-1], speeds[-1]) - ke(0.0, mode[0], speeds[0])
    total = refund[table.step_pair, option].sum() + ends
    assert jumps.sum() == pytest.approx(total, rel=1e-9)


def test_shift_segments_are_where_the_joining_mg_can_rest(gm):
    """GM two-mode: the joining MG (Eq. 4.8) rests where ω_e = 2 ω_out, so a shift is possible at rest
    and where 2 ω_out lies within the engine-speed range (± the tolerance), nowhere else."""
    from splitsearch.study.estimate_hulls import shift_segments

    config, pt = gm
    grid = EstimateGrid.from_section(config.ddp)
    v = np.array([0.0, 0.0, 2.0, 5.0, 8.0, 11.0, 14.0, 9.0, 3.0, 0.0, 0.0])
    starts = shift_segments(pt, v, grid.engine_speed_radps, 10.0)
    w_out = pt.output_speed_radps(v[:-1])
    expected = [0]
    for k in range(1, len(v) - 1):
        ok = True
        for mode in pt.modes:
            a, b = float(mode.N[pt.join_mg, 0]), float(mode.N[pt.join_mg, 1])
            w = np.linspace(grid.engine_speed_radps[0], grid.engine_speed_radps[-1], 20001)
            ok &= abs(b * w_out[k]) <= 10.0 or bool(np.any(np.abs(a * w + b * w_out[k]) <= 10.0))
        if ok:
            expected.append(k)
    assert starts.tolist() == expected
    assert 1 in expected and 6 not in expected  # at rest, and 14 m/s is beyond 3000 rpm / 2


def test_segment_choice_holds_the_least_mode_per_segment(gm, coarse):
    """One mode per segment: the chosen mode's summed fuel + λ·current is the least over the modes of
    that segment (a plain sum over its steps), and ΔSOC(λ) is non-decreasing."""
    from splitsearch.study.estimate import inertia_current_a
    from splitsearch.study.estimate_hulls import mode_hulls, segment_choice, shift_segments

    config, pt = gm
    speeds = _speeds(cycles.load("FTP75").truncated(300))
    table = build_options(pt, speeds, 1.0, coarse, 0.55)
    priced = inertia_current_a(pt, table, 1.0, 0.55)
    by_mode = mode_hulls(table, priced)
    starts = shift_segments(pt, speeds, coarse.engine_speed_radps, 10.0)
    assert 2 < starts.size < len(speeds) - 1
    d = []
    for lam in (0.0, 0.05, 0.2, 1.0, 5.0):
        c = segment_choice(table, by_mode, starts, lam, priced)
        ends = np.r_[starts[1:], len(speeds) - 1]
        for s, (a, b) in enumerate(zip(starts, ends)):
            sums = [float(np.sum(c.fuel_g[m, a:b] + lam * c.current_a[m, a:b])) for m in range(2)]
            assert sums[c.segment_mode[s]] == pytest.approx(min(sums), rel=1e-12, abs=1e-12)
        # each mode's pick is its hull's least fuel + λ·current among that mode's feasible options
        u = table.step_pair[10]
        for m in range(2):
            cols = np.flatnonzero((table.mode == m) & table.feasible[u])
            cost = table.fuel_g[u, cols] + lam * (table.current_a[u, cols] + priced[0][u, priced[1][cols]])
            assert c.fuel_g[m, 10] + lam * c.current_a[m, 10] == pytest.approx(cost.min(), rel=1e-9, abs=1e-9)
        d.append(-c.per_step(c.current_a).sum())
    assert np.all(np.diff(d) >= -1e-9)
