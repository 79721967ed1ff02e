"""The forward reachability pass against a brute-force enumeration of every input sequence on a
tiny case, and the capability search on cases with a known answer (issue 11 item 4)."""

from pathlib import Path

import numpy as np
import pytest

from splitsearch.config import Grid
from splitsearch.dp import DPProblem, Grids, all_transitions
from splitsearch.dp.backward import speed_weights
from splitsearch.dp.capability import SearchResolution, capability_at
from splitsearch.dp.kernel import P_HI, P_LO, battery_columns, soc_steps
from splitsearch.dp.reachability import initial_states, interval_images, reachability_pass, step_rows
from splitsearch.powertrain import cycles
from splitsearch.powertrain.cycles import Cycle
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

ROOT = Path(__file__).resolve().parents[2]


def tiny(control, speeds, engine_off=True):
    """The Prius on a very coarse grid (3 engine speeds, 2 throttles, 5 MG1 torques): few enough
    inputs per step that every input sequence can be enumerated."""
    config = load_vehicle_config(ROOT / "configs/prius_ths.toml")
    pt = build_powertrain(config)
    section = config.ddp.model_copy(update={
        "engine_speed_rpm": Grid(start=1000, stop=1600, step=300),
        "soc": Grid(start=0.55, stop=0.65, step=0.025),
        "throttle": Grid(start=0.0, stop=1.0, step=1.0),
        "mg1_torque_nm": Grid(start=-40, stop=40, step=20),
        "engine_off": engine_off,
        "mg1_control": control,
    })
    cycle = Cycle("tiny", np.arange(float(len(speeds))), np.asarray(speeds, dtype=float))
    return DPProblem.build(pt, cycle, Grids.from_config(section))


def brute_force(problem, soc0):
    """Every input sequence from the initial state, one path at a time, with the battery evaluated at
    each path's own SOC (Eqs. 2.12-2.13 through Battery.current; power limits at that SOC; next SOC
    within the grid): per step boundary, the (mode, engine state) reached and the least and largest
    SOC each is reached with; and the first step no path gets past."""
    pt, g = problem.powertrain, problem.grids.soc
    layer = [(int(s), float(soc0)) for s in initial_states(problem)]
    seen = [dict()]
    for s, soc in layer:
        seen[0].setdefault(s, [soc, soc])
    for k in range(problem.n_steps):
        tr = all_transitions(problem, k)
        i0, i1, f = speed_weights(problem, tr)
        nxt_layer = []
        for s, soc in layer:
            p_lo, p_hi = pt.battery.power_limits(soc)
            for r in np.flatnonzero(tr.src == s):
                p = float(tr.battery_power_w[r])
                if not p_lo - 1e-9 <= p <= p_hi + 1e-9:
                    continue
                soc_next = soc - float(pt.battery.current(soc, p)) * problem.dt_s / pt.battery.capacity_c
                if not g[0] - 1e-12 <= soc_next <= g[-1] + 1e-12:
                    continue
                dests = ([int(i0[r])] if f[r] < 1.0 else []) + ([int(i1[r])] if f[r] > 0.0 else [])
                nxt_layer += [(d, soc_next) for d in dests]
        if not nxt_layer:
            return seen, k
        seen.append({})
        for s, soc in nxt_layer:
            lo_hi = seen[-1].setdefault(s, [soc, soc])
            lo_hi[0], lo_hi[1] = min(lo_hi[0], soc), max(lo_hi[1], soc)
        layer = nxt_layer
    return seen, None


@pytest.mark.parametrize("control", ["next_speed", "torque_grid"])
@pytest.mark.parametrize("speeds, blocked", [
    ([0.0, 1.0, 2.5, 4.0, 3.0, 1.0], None),
    ([0.0, 0.0, 0.0, 1.0, 1.0, 1.0], None),  # repeated steps: the pass reuses their rows
    ([0.0, 1.0, 2.5, 30.0, 30.0, 30.0], 2),  # 2.5 -> 30 m/s in one second: nothing gets past step 2
])
def test_reachability_equals_brute_force(control, speeds, blocked):
    problem = tiny(control, speeds)
    seen, first_blocked = brute_force(problem, 0.6)
    reach = reachability_pass(problem, 0.6)
    assert first_blocked == blocked and reach.blocked_step == blocked
    assert len(reach.soc_lo) == len(seen)
    for k, states in enumerate(seen):
        assert sorted(np.flatnonzero(reach.reachable(k)).tolist()) == sorted(states), k
        for s, (lo, hi) in states.items():  # the interval is the hull of the SOCs the paths reach (no power limit binds here)
            assert reach.soc_lo[k, s] == pytest.approx(lo, abs=1e-12) and reach.soc_hi[k, s] == pytest.approx(hi, abs=1e-12)
    assert sum(len(s) for s in seen) > 2 * len(seen), "the case must branch"


def test_reachability_never_loses_a_reachable_state_when_the_battery_binds():
    """A 1.5 s-wide SOC window (the grid 0.55-0.56) cuts paths: the pass's set contains the brute force's."""
    problem = tiny("next_speed", [0.0, 2.0, 4.0, 6.0, 4.0, 2.0])
    problem = DPProblem(problem.powertrain, problem.speeds_mps, problem.dt_s,
                        Grids(**{**problem.grids.__dict__, "soc": np.array([0.595, 0.6, 0.605])}), problem.modes)
    seen, first_blocked = brute_force(problem, 0.6)
    reach = reachability_pass(problem, 0.6)
    if first_blocked is None:
        assert reach.blocked_step is None
    else:
        assert reach.blocked_step is None or reach.blocked_step >= first_blocked
    for k, states in enumerate(seen):
        for s, (lo, hi) in states.items():
            assert reach.soc_lo[k, s] <= lo + 1e-12 and reach.soc_hi[k, s] >= hi - 1e-12


# ------------------------------------------------------------------------------------ capability
def hmmwv(speeds, control="next_speed", **grid):
    config = load_vehicle_config(ROOT / "configs/hmmwv.toml")
    section = config.ddp.model_copy(update={"mg1_control": control, **grid})
    pt = build_powertrain(config.model_copy(update={"ddp": section}), "C0 0C S0 RS", "C0 0C SR RS")
    cycle = Cycle("step", np.arange(float(len(speeds))), np.asarray(speeds, dtype=float))
    return DPProblem.build(pt, cycle, Grids.from_config(section))


COARSE = SearchResolution(engine_speed_rpm=25.0, engine_accel_rpm_per_s=250.0, throttle_step=0.05, mg_torque_fraction=0.05)


def witness_is_real(problem, cap, k=0):
    """The fine search's best point re-evaluated through the step model: within every limit of
    Eq. (5.12) and the battery's, and it drives the step with a brake of −(max − demand)."""
    b = cap.best
    pt = problem.powertrain
    step = problem.steps[b["mode"] - 1]
    out = step.output_over_step(problem.speeds_mps[k], problem.speeds_mps[k + 1], problem.dt_s)
    w0 = (b["engine_speed_start_rpm"] or 0.0) * np.pi / 30
    w1 = (b["engine_speed_end_rpm"] or 0.0) * np.pi / 30
    surplus = cap.max_torque_nm - cap.demand_torque_nm
    s = step.evaluate(out, w0, w1, b["engine_torque_nm"], b["mg1_torque_nm"], b["mg2_torque_nm"], -surplus)
    M = step.M_locked if b["engine"] == "off" else step.M
    acc = M @ np.array([b["engine_torque_nm"], out.torque_nm - surplus, b["mg1_torque_nm"], b["mg2_torque_nm"]])
    assert acc[1] == pytest.approx(out.accel_radps2, abs=1e-6)
    if b["engine"] != "off":
        assert acc[0] == pytest.approx((w1 - w0) / problem.dt_s, abs=1e-6)
    lo1, hi1 = s.mg1_limits_nm
    lo2, hi2 = s.mg2_limits_nm
    assert lo1 - 1e-6 <= b["mg1_torque_nm"] <= hi1 + 1e-6 and lo2 - 1e-6 <= b["mg2_torque_nm"] <= hi2 + 1e-6
    w1_max, w2_max = step.mg_max_speed_radps
    assert s.mg1_peak_speed_radps <= w1_max and s.mg2_peak_speed_radps <= w2_max
    p_lo, p_hi = pt.battery.power_limits(problem.grids.soc)
    assert p_lo.min() - 1e-6 <= float(s.battery_power_w()) <= p_hi.max() + 1e-6
    assert float(s.battery_power_w()) == pytest.approx(b["battery_power_kw"] * 1e3, rel=1e-9)


def test_a_demand_beyond_engine_and_both_mgs_is_physical():
    """20 -> 30 m/s in one second (about 1.3 MW at the wheels) against a 180 kW engine and two 30 kW MGs."""
    problem = hmmwv([20.0, 30.0, 30.0])
    cap = capability_at(problem, 0, None, COARSE)
    pt = problem.powertrain
    assert cap.physical and cap.verdict == "physical"
    assert cap.demand_power_kw > 1000
    # power balance: no more than the engine's peak, the battery's largest discharge and the engine's
    # kinetic energy at top speed released in one step
    p_batt = float(pt.battery.power_limits(problem.grids.soc)[1].max())
    release = 0.5 * pt.inertias[0] * pt.engine.max_speed_radps ** 2 / problem.dt_s
    assert cap.max_power_kw * 1e3 <= pt.engine.rated_power_w + p_batt + release
    assert cap.max_power_kw > 0.5 * pt.engine.rated_power_w / 1e3  # and it finds most of what the engine gives
    assert cap.binding
    witness_is_real(problem, cap)


def test_a_demand_the_dp_grid_misses_is_not_physical():
    """A gentle acceleration (10 -> 10.8 m/s) that a DP with only closed or full throttle and two engine
    speeds cannot drive, but the fine search can: a grid effect, never reported as physics."""
    grid = {"engine_speed_rpm": Grid(start=1000, stop=3000, step=2000), "throttle": Grid(start=0.0, stop=1.0, step=1.0),
            "engine_off": False}
    problem = hmmwv([10.0, 10.8, 10.8], **grid)
    reach = reachability_pass(problem, 0.55)
    assert reach.blocked_step == 0, "the coarse DP must be blocked"
    cap = capability_at(problem, 0, reach, COARSE)
    assert not cap.physical and cap.verdict == "grid or path effect" and cap.effect == "grid"
    assert cap.max_torque_nm >= cap.demand_torque_nm
    witness_is_real(problem, cap)


def test_a_demand_only_speeds_above_the_grid_deliver_is_a_range_effect_the_wider_grid_drives():
    """10 -> 12 m/s after 5 s at 10 m/s on a DP grid that stops at 1400 rpm: the engine
    delivers it only faster (its map runs to 3500 rpm), so the block is the grid's engine-speed range,
    not physics, and the reason says how to lift it; with the grid widened as it says, the DP drives it."""
    speeds = [10.0] * 6 + [12.0, 12.0]
    narrow = hmmwv(speeds, engine_speed_rpm=Grid(start=1000, stop=1400, step=100))
    reach = reachability_pass(narrow, 0.55)
    assert reach.blocked_step == 5
    cap = capability_at(narrow, 5, reach, COARSE)
    assert not cap.physical and cap.effect == "engine speed range"
    assert cap.max_torque_nm >= cap.demand_torque_nm
    assert "1000-1400 rpm" in cap.explanation and "engine runs 1000-3500 rpm" in cap.explanation and "[ddp] engine_speed_rpm" in cap.explanation
    witness_is_real(narrow, cap, 5)
    assert cap.best["engine_speed_end_rpm"] > 1400
    wide = hmmwv(speeds, engine_speed_rpm=Grid(start=1000, stop=3500, step=100))
    assert reachability_pass(wide, 0.55).blocked_step is None


def test_a_step_the_dp_drives_is_never_physical():
    """Where the DP's own transitions drive a step, the fine search (a superset: its lattice holds the
    grid's speeds, MG1's torque is exact at its limits) must meet the demand too."""
    problem = hmmwv([12.0, 13.0, 13.0])
    cap = capability_at(problem, 0, None, COARSE)
    tr = all_transitions(problem, 0)
    assert tr.src.size and cap.max_torque_nm >= cap.demand_torque_nm  # the DP drives it, so the search must
    assert not cap.physical


def test_hmmwv_gm_two_mode_30kw_ftp75_first_blocked_step():
    """The HMMWV's GM two-mode at 30 kW (next_speed, engine-off state) on FTP75's first 230 s: the
    first step no input sequence gets past is 217 (21.68 -> 21.95 m/s), where the input-split mode
    has no operating point and only mode 2, which no path is in after step 192, could deliver the
    47 kW: a path effect, not physics (the backward pass alone names step 1564 of the whole cycle)."""
    config = load_vehicle_config(ROOT / "configs/hmmwv.toml")
    section = config.ddp.model_copy(update={"mg1_control": "next_speed"})
    pt = build_powertrain(config.model_copy(update={"ddp": section}), "C0 0C S0 RS", "C0 0C SR RS")
    problem = DPProblem.build(pt, cycles.load("FTP75").truncated(230), Grids.from_config(section))
    reach = reachability_pass(problem, 0.55)
    assert reach.blocked_step == 217
    n = problem.grids.n_states
    in_mode2 = (reach.soc_lo[:, n:] <= reach.soc_hi[:, n:]).any(axis=1)
    assert in_mode2[192] and not in_mode2[193:].any()  # mode 2 is left for good at 11 m/s (step 192)
    cap = capability_at(problem, 217, reach, COARSE)
    assert not cap.physical and cap.effect == "path"
    assert cap.demand_power_kw == pytest.approx(47.3, abs=0.1) and cap.max_power_kw > cap.demand_power_kw
    assert cap.max_torque_nm_by_mode["1"] == -np.inf and "mode 2" in cap.explanation and "last reachable at step 19" in cap.explanation


def test_step_rows_and_interval_images_equal_their_numpy_twins():
    """The pass's compiled pieces: step_rows are all_transitions' rows with speed_weights' weights,
    and interval_images is the kernel's next SOC (soc_steps with open power limits) at each row's own
    source's two interval ends, least and largest, exactly."""
    problem = hmmwv(cycles.load("FTP75").speed_mps[180:186])
    tr, i0, i1, f = step_rows(problem, 2)
    ref = all_transitions(problem, 2, detail=False)
    r0, r1, rf = speed_weights(problem, ref)
    assert tr.src.size > 1000
    for a, b in ((tr.src, ref.src), (tr.battery_power_w, ref.battery_power_w), (i0, r0), (i1, r1), (f, rf)):
        assert np.array_equal(a, b)
    rng = np.random.default_rng(3)
    n_src = 7
    ends = np.concatenate([rng.uniform(0.4, 0.55, n_src), rng.uniform(0.55, 0.7, n_src)])
    col = rng.integers(0, n_src, 400)
    power = rng.uniform(-8e4, 8e4, 400)
    battery = problem.powertrain.battery
    cols = battery_columns(battery, ends)
    cols[P_LO], cols[P_HI] = -np.inf, np.inf
    a, b = interval_images(power, col, n_src, ends, cols, problem.dt_per_capacity)
    for r in range(400):
        pair = np.array([ends[col[r]], ends[col[r] + n_src]])
        c = battery_columns(battery, pair)
        c[P_LO], c[P_HI] = -np.inf, np.inf
        nxt, ok = soc_steps(power[r : r + 1], pair, c, problem.dt_per_capacity)
        assert ok.all() and a[r] == nxt.min() and b[r] == nxt.max()
