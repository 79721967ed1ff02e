"""The vectorised DP against a slow, obvious nested-loop twin on a tiny grid (parity), and its
energy consistency."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from splitsearch.powertrain.cycles import Cycle
from splitsearch.dp import BIG, DEAD_VIOLATION, VIOLATION_COST_G, DPProblem, Grids, backward_pass, forward_pass
from splitsearch.design.model import model_for
from splitsearch.config import Grid
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

ROOT = Path(__file__).resolve().parents[2]  # the repository root: tests do not depend on the working folder


def tiny(engine_off=True, control="torque_grid"):
    config = load_vehicle_config(ROOT / "configs/prius_ths.toml")
    pt = build_powertrain(config)
    section = config.ddp.model_copy(update={
        "engine_speed_rpm": Grid(start=1000, stop=1600, step=100),
        "soc": Grid(start=0.55, stop=0.65, step=0.025),
        "throttle": Grid(start=0.0, stop=1.0, step=0.25),
        "mg1_torque_nm": Grid(start=-40, stop=40, step=5),
        "engine_off": engine_off,
        "mg1_control": control,
    })
    cycle = Cycle("tiny", np.arange(7.0), np.array([0.0, 1.5, 3.0, 4.0, 3.5, 2.0, 0.0]))
    return DPProblem.build(pt, cycle, Grids.from_config(section)), pt


def slow_accelerations(D, J, T):
    """Ω̇ from the block system [[J, D], [Dᵀ, 0]] [Ω̇; F] = [T; 0] (Eq. 3.2), solved directly."""
    n = D.shape[1]
    block = np.block([[np.diag(J), D], [D.T, np.zeros((n, n))]])
    return np.linalg.solve(block, np.concatenate([T, np.zeros(n)]))[:4]


def slow_more_brake(pt, Nm, Dk, J, t_e, t_road, w0, w1, w_out0, w_out1, dt, dw_out, lo2_start, t1, t2, t_brake):
    """Landing on w1 while decelerating: where the torques break a limit, the least braking (closest
    to 0) that keeps both MGs within their limits, found by pinning each MG torque at each of its
    limits in turn (the other MG and the brake solved) and keeping the admissible brake closest to 0."""
    wm1 = 0.5 * ((Nm @ np.array([w0, w_out0]))[0] + (Nm @ np.array([w1, w_out1]))[0])
    wm2 = 0.5 * ((Nm @ np.array([w0, w_out0]))[1] + (Nm @ np.array([w1, w_out1]))[1])
    lo1, hi1 = pt.mg1.torque_limits(wm1)
    hi2 = float(pt.mg2.torque_limits(wm2)[1])
    if lo1 - 1e-9 <= t1 <= hi1 + 1e-9 and t2 <= hi2 + 1e-9 and (t2 >= lo2_start - 1e-9 or t_brake < 0) and t_brake <= 1e-9:
        return t1, t2, t_brake
    unit = [slow_accelerations(Dk, J, np.eye(4)[n]) for n in range(4)]
    base = slow_accelerations(Dk, J, np.array([t_e, -t_road, 0.0, 0.0]))
    goal = np.array([(w1 - w0) / dt - base[0], dw_out - base[1]])
    options = []
    for pinned, bound in ((2, lo1), (2, hi1), (3, lo2_start), (3, hi2)):
        other = 5 - pinned
        x_other, brake = np.linalg.solve(np.array([[unit[other][0], unit[1][0]], [unit[other][1], unit[1][1]]]),
                                         goal - float(bound) * unit[pinned][:2])
        t = {pinned: float(bound), other: x_other}
        if brake <= 0 and lo1 - 1e-9 <= t[2] <= hi1 + 1e-9 and lo2_start - 1e-9 <= t[3] <= hi2 + 1e-9:
            options.append((brake, t[2], t[3]))
    if not options:
        return t1, t2, t_brake
    brake, t1, t2 = max(options)
    return t1, t2, brake


def slow_backward(problem, pt, soc_final, weight):
    """Eqs. (5.7)-(5.8) by nested loops over (step, mode, state, input, SOC). For a dual-mode
    design a transition may also end in the other mode where the joining MG's shaft is within
    the shift tolerance of rest at the end of the step (a synchronous shift)."""
    g = problem.grids
    designs = [pt.design] + ([pt.mode2] if pt.mode2 is not None else [])
    per_mode = []
    for design in designs:
        model = model_for(design.code)
        D = model.D_numeric(pt.gear_ratios)
        Nm = np.column_stack([model.mg_speeds(1.0, 0.0, pt.gear_ratios), model.mg_speeds(0.0, 1.0, pt.gear_ratios)])
        per_mode.append((D, np.column_stack([D, [1.0, 0.0, 0.0, 0.0]]), Nm))
    n_modes = len(designs)
    J = pt.inertias
    r_w, fd = pt.vehicle.wheel_radius_m, pt.vehicle.final_drive_ratio
    dt = problem.dt_s
    n_on, n_st = g.n_on, g.n_states
    states = list(range(n_on)) + ([n_on] if g.engine_off else [])
    t1_order = sorted(range(len(g.mg1_torque_nm)), key=lambda i: abs(g.mg1_torque_nm[i]))
    G = len(g.mg1_torque_nm)  # engine off and stopping: MG1 index G + i where MG2 takes grid value i (mirrored rows)
    w_lo, w_hi = g.engine_speed_radps[0], g.engine_speed_radps[-1]
    cost_to_go = np.zeros((problem.n_steps + 1, n_modes * n_st, len(g.soc)))
    violation = np.zeros_like(cost_to_go)  # V_N = 0: no terminal constraint with the penalty
    for s in range(n_modes * n_st):
        for j, soc in enumerate(g.soc):
            cost_to_go[-1, s, j] = weight * (soc - soc_final) ** 2
    policy = {}

    def interp(Jn, dest_state, dest_w, soc_next):
        s_axis = g.soc
        if dest_state is not None:
            row = Jn[dest_state]
        else:
            w = g.engine_speed_radps
            a = min(max((dest_w - w[0]) / (w[1] - w[0]), 0.0), len(w) - 1.0)
            i0 = min(int(math.floor(a)), len(w) - 2)
            f = a - i0
            row = (1 - f) * Jn[i0] + f * Jn[i0 + 1]
        return float(np.interp(soc_next, s_axis, row))

    for k in range(problem.n_steps - 1, -1, -1):
        v0, v1 = problem.speeds_mps[k], problem.speeds_mps[k + 1]
        w_out0, w_out1 = v0 * fd / r_w, v1 * fd / r_w
        dw_out = (w_out1 - w_out0) / dt
        w_out_mid = 0.5 * (w_out0 + w_out1)
        t_road = float(pt.road_load_force_n(0.5 * (v0 + v1))) * r_w / fd
        Jn, Vn = cost_to_go[k + 1], violation[k + 1]
        for m, (D, D_locked, Nm) in enumerate(per_mode):
            for s in states:
                candidates = []  # (kind, throttle index, mg1 index, torques...)
                landing = g.mg1_control == "next_speed"  # on->on and crank: the next grid speed is the control
                if s < n_on:
                    w0 = g.engine_speed_radps[s]
                    for h, thr in enumerate(g.throttle):
                        for i in (range(n_on) if landing else t1_order):
                            candidates.append((0, h, i, w0, float(pt.engine.torque_from_throttle(thr, w0)), None if landing else g.mg1_torque_nm[i], None))
                    if g.engine_off:
                        for i in t1_order:
                            candidates.append((3, -1, i, w0, None, g.mg1_torque_nm[i], None))
                        for i in t1_order:  # mirrored: MG2 on the grid, MG1 solved
                            candidates.append((3, -1, G + i, w0, None, None, g.mg1_torque_nm[i]))
                else:
                    for i in t1_order:
                        candidates.append((1, -1, i, 0.0, 0.0, g.mg1_torque_nm[i], None))
                    for i in t1_order:
                        candidates.append((1, -1, G + i, 0.0, 0.0, None, g.mg1_torque_nm[i]))
                    if dw_out < 0:  # the friction brake alone, both machines idle
                        candidates.append((1, -1, 2 * G, 0.0, 0.0, 0.0, "brake only"))
                    for i in (range(n_on) if landing else t1_order):
                        candidates.append((2, -1, i, 0.0, 0.0, None if landing else g.mg1_torque_nm[i], None))
                results = []
                for kind, h, i, w0, t_e, t1, t2_given in candidates:
                    Dk = D_locked if kind == 1 else D
                    if t2_given == "brake only":
                        t2 = 0.0
                        base = slow_accelerations(Dk, J, np.array([0.0, -t_road, 0.0, 0.0]))
                        t_brake = (dw_out - base[1]) / slow_accelerations(Dk, J, np.array([0.0, 1.0, 0.0, 0.0]))[1]
                    elif t2_given is not None and kind == 3:  # stop with MG2 given: unknowns T_e and T_MG1
                        t2 = t2_given
                        base = slow_accelerations(Dk, J, np.array([0.0, -t_road, 0.0, t2]))
                        de = slow_accelerations(Dk, J, np.array([1.0, 0.0, 0.0, 0.0]))
                        d1 = slow_accelerations(Dk, J, np.array([0.0, 0.0, 1.0, 0.0]))
                        t_e, t1 = np.linalg.solve(np.array([[de[0], d1[0]], [de[1], d1[1]]]), np.array([-w0 / dt - base[0], dw_out - base[1]]))
                        t_brake = 0.0
                        if t_e > 1e-9:
                            continue
                    elif t2_given is not None:  # engine held, MG2 given: MG1 from the output row, braked at its limit
                        t2 = t2_given
                        lo2m, hi2m = pt.mg2.torque_limits(Nm[1, 1] * w_out_mid)
                        if not (lo2m - 1e-9 <= t2 <= hi2m + 1e-9):
                            continue
                        base = slow_accelerations(Dk, J, np.array([0.0, -t_road, 0.0, t2]))
                        d1 = slow_accelerations(Dk, J, np.array([0.0, 0.0, 1.0, 0.0]))
                        t1 = (dw_out - base[1]) / d1[1]
                        lo1s, hi1s = pt.mg1.torque_limits(Nm[0, 1] * w_out_mid)
                        t_brake = 0.0
                        if (t1 < lo1s or t1 > hi1s) and dw_out < 0:
                            t1 = float(lo1s) if t1 < lo1s else float(hi1s)
                            rest = slow_accelerations(Dk, J, np.array([0.0, -t_road, t1, t2]))
                            t_brake = (dw_out - rest[1]) / slow_accelerations(Dk, J, np.array([0.0, 1.0, 0.0, 0.0]))[1]
                    elif t1 is None:  # land on grid speed i: solve MG1 and MG2 (or MG1 and the brake)
                        w_target = g.engine_speed_radps[i]
                        if abs(w_target - w0) / dt > g.engine_accel_limit_radps2:
                            continue
                        base = slow_accelerations(Dk, J, np.array([t_e, -t_road, 0.0, 0.0]))
                        d1 = slow_accelerations(Dk, J, np.array([0.0, 0.0, 1.0, 0.0]))
                        d2 = slow_accelerations(Dk, J, np.array([0.0, 0.0, 0.0, 1.0]))
                        goal = np.array([(w_target - w0) / dt - base[0], dw_out - base[1]])
                        t1, t2 = np.linalg.solve(np.array([[d1[0], d2[0]], [d1[1], d2[1]]]), goal)
                        t_brake = 0.0
                        lo2_start, _ = pt.mg2.torque_limits(Nm[1, 0] * w0 + Nm[1, 1] * w_out_mid)
                        if t2 < lo2_start and dw_out < 0:
                            t2 = float(lo2_start)
                            rest = slow_accelerations(Dk, J, np.array([t_e, -t_road, 0.0, t2]))
                            d_out = slow_accelerations(Dk, J, np.array([0.0, 1.0, 0.0, 0.0]))
                            goal = np.array([(w_target - w0) / dt - rest[0], dw_out - rest[1]])
                            t1, t_brake = np.linalg.solve(np.array([[d1[0], d_out[0]], [d1[1], d_out[1]]]), goal)
                        if dw_out < 0:
                            t1, t2, t_brake = slow_more_brake(pt, Nm, Dk, J, t_e, t_road, w0, w_target, w_out0, w_out1, dt, dw_out,
                                                              float(lo2_start), t1, t2, t_brake)
                    elif kind == 3:  # stop: unknowns T_e and T_MG2 with both accelerations imposed
                        base = slow_accelerations(Dk, J, np.array([0.0, -t_road, t1, 0.0]))
                        de = slow_accelerations(Dk, J, np.array([1.0, 0.0, 0.0, 0.0]))
                        d2 = slow_accelerations(Dk, J, np.array([0.0, 0.0, 0.0, 1.0]))
                        A = np.array([[de[0], d2[0]], [de[1], d2[1]]])
                        t_e, t2 = np.linalg.solve(A, np.array([-w0 / dt - base[0], dw_out - base[1]]))
                        t_brake = 0.0
                        if t_e > 1e-9:
                            continue
                    else:
                        base = slow_accelerations(Dk, J, np.array([t_e, -t_road, t1, 0.0]))
                        d2 = slow_accelerations(Dk, J, np.array([0.0, 0.0, 0.0, 1.0]))
                        t2 = (dw_out - base[1]) / d2[1]
                        lo2_start, hi2_start = pt.mg2.torque_limits(Nm[1, 0] * w0 + Nm[1, 1] * w_out_mid)
                        t_brake = 0.0
                        if (t2 < lo2_start or t2 > hi2_start) and dw_out < 0:  # regenerating beyond the limit (either sign of MG2 speed)
                            t2 = float(lo2_start) if t2 < lo2_start else float(hi2_start)
                            rest = slow_accelerations(Dk, J, np.array([t_e, -t_road, t1, t2]))
                            t_brake = (dw_out - rest[1]) / slow_accelerations(Dk, J, np.array([0.0, 1.0, 0.0, 0.0]))[1]
                    acc = slow_accelerations(Dk, J, np.array([t_e, -t_road + t_brake, t1, t2]))
                    w1 = 0.0 if kind in (1, 3) else w0 + dt * acc[0]
                    if landing and kind in (0, 2):
                        assert abs(w1 - g.engine_speed_radps[i]) < 1e-9
                        w1 = g.engine_speed_radps[i]
                    dw_e = -w0 / dt if kind == 3 else (0.0 if kind == 1 else acc[0])
                    if kind in (0, 2) and not (w_lo - 1e-9 <= w1 <= w_hi + 1e-9):
                        continue
                    if abs(dw_e) > g.engine_accel_limit_radps2:
                        continue
                    wm1_0, wm2_0 = Nm @ np.array([w0, w_out0])
                    wm1_1, wm2_1 = Nm @ np.array([w1, w_out1])
                    wm1, wm2 = 0.5 * (wm1_0 + wm1_1), 0.5 * (wm2_0 + wm2_1)
                    lo1, hi1 = pt.mg1.torque_limits(wm1)
                    lo2, hi2 = pt.mg2.torque_limits(wm2)
                    if max(abs(wm1_0), abs(wm1_1)) > pt.mg_max_speed_radps(1) or max(abs(wm2_0), abs(wm2_1)) > pt.mg_max_speed_radps(2):
                        continue
                    mg2_checked = t2_given is not None or not t_brake < 0  # braking: MG2 judged by the brake rule
                    if not (lo1 - 1e-9 <= t1 <= hi1 + 1e-9) or ((t2 > hi2 + 1e-9 or t2 < lo2 - 1e-9) and mg2_checked) or t_brake > 1e-9:
                        continue
                    fuel = float(pt.engine.fuel_rate(0.5 * (w0 + w1), t_e)) * dt if kind == 0 else 0.0
                    p = float(pt.mg1.electrical_power(wm1, t1) + pt.mg2.electrical_power(wm2, t2)) + pt.vehicle.accessory_power_w
                    joined = (Nm @ np.array([w1, w_out1]))[problem.join_mg] if n_modes == 2 else None
                    results.append((kind, h, i, fuel, p, kind in (1, 3), w1, m, joined))
                if n_modes == 2:  # the same transitions ending in the other mode, where the shift is synchronous
                    results += [r[:7] + (1 - m, r[8]) for r in results if abs(r[8]) <= problem.shift_tolerance_radps]
                for j, soc in enumerate(g.soc):
                    # level-set feasibility: the least violation max(SOC bound, V_{k+1}) over the
                    # inputs; the cost among the feasible, else that of the least-violating input
                    best, choice = math.inf, (-2, -2, -2, -2)
                    least_v, least_v_cost = math.inf, BIG
                    for kind, h, i, fuel, p, off, w1, dest_mode, _ in results:
                        p_lo, p_hi = pt.battery.power_limits(soc)
                        if not (p_lo - 1e-9 <= p <= p_hi + 1e-9):
                            continue
                        soc_next = soc - float(pt.battery.current(soc, p)) * dt / pt.battery.capacity_c
                        rows = slice(dest_mode * n_st, (dest_mode + 1) * n_st)
                        dest = n_on if off else None
                        v = max(soc_next - g.soc[-1], g.soc[0] - soc_next, interp(Vn[rows], dest, w1, soc_next))
                        c = fuel + interp(Jn[rows], dest, w1, soc_next)
                        if v < least_v:
                            least_v, least_v_cost = v, c
                        if v <= 1e-12 and c < best:
                            best, choice = c, (kind, h, i, dest_mode)
                    if choice[0] != -2:
                        cost_to_go[k, m * n_st + s, j] = best
                    else:  # beyond the feasible set: the least violating input's cost, rising with its violation
                        cost_to_go[k, m * n_st + s, j] = least_v_cost + (VIOLATION_COST_G * least_v if least_v < math.inf else 0.0)
                    violation[k, m * n_st + s, j] = least_v if least_v < math.inf else DEAD_VIOLATION
                    policy[(k, m * n_st + s, j)] = choice
    return cost_to_go, violation, policy


def assert_matches_twin(fast, slow_J, slow_V, slow_policy):
    """Same feasible set, cost-to-go (also beyond the feasible set), violation and policy."""
    feasible = slow_V <= 1e-12
    assert (fast.violation <= 1e-12).tolist() == feasible.tolist()
    # the twin takes another route to the dynamics (the block system 3.2), so agreement is to rounding
    np.testing.assert_allclose(fast.cost_to_go[feasible], slow_J[feasible], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast.cost_to_go, slow_J, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fast.violation, slow_V, rtol=1e-12, atol=1e-12)
    for (k, s, j), choice in slow_policy.items():
        assert tuple(int(x) for x in fast.policy[k, s, j]) == choice, (k, s, j)


@pytest.mark.parametrize("engine_off,control", [(True, "torque_grid"), (False, "torque_grid"), (True, "next_speed")])
def test_vectorised_dp_equals_nested_loops(engine_off, control):
    problem, pt = tiny(engine_off, control)
    fast = backward_pass(problem, "penalty", 0.6, 1e4)
    slow_J, slow_V, slow_policy = slow_backward(problem, pt, 0.6, 1e4)
    feasible = slow_V <= 1e-12
    assert feasible[0].any() and not feasible[0].all(), "the tiny case must have feasible and infeasible states"
    assert_matches_twin(fast, slow_J, slow_V, slow_policy)


def tiny_dual_mode(control="torque_grid"):
    """GM two-mode (HMMWV) on a coarse grid and a 6 s cycle near the synchronous point (a wide
    shift tolerance, 40 rad/s, because the coarse grid lands on few engine speeds)."""
    config = load_vehicle_config(ROOT / "configs/hmmwv.toml")
    section = config.ddp.model_copy(update={
        "engine_speed_rpm": Grid(start=1000, stop=3000, step=200),
        "soc": Grid(start=0.5, stop=0.6, step=0.025),
        "throttle": Grid(start=0.0, stop=1.0, step=0.25),
        "mg1_torque_nm": Grid(start=-300, stop=300, step=15),
        "mg1_control": control,
    })
    pt = build_powertrain(config.model_copy(update={"ddp": section}), "C0 0C S0 RS", "C0 0C SR RS")
    cycle = Cycle("tiny-shift", np.arange(7.0), np.array([6.0, 6.5, 7.0, 7.5, 7.5, 7.0, 6.5]))
    return DPProblem.build(pt, cycle, Grids.from_config(section), shift_tolerance_radps=40.0), pt


@pytest.mark.parametrize("control", [
    "next_speed",
    "torque_grid",
])
def test_vectorised_dual_mode_dp_equals_nested_loops(control):
    """Parity for a dual-mode design: the mode as a decision, shifts only where synchronous."""
    problem, pt = tiny_dual_mode(control)
    fast = backward_pass(problem, "penalty", 0.55, 1e4)
    slow_J, slow_V, slow_policy = slow_backward(problem, pt, 0.55, 1e4)
    feasible = slow_V <= 1e-12
    n = problem.grids.n_states
    assert feasible[0, :n].any() and feasible[0, n:].any(), "both modes must have feasible states"
    chosen_shift = sum(1 for (k, s, j), c in slow_policy.items() if c[3] >= 0 and c[3] != s // n)
    assert chosen_shift > 0, "the case must exercise optimal synchronous shifts"
    assert_matches_twin(fast, slow_J, slow_V, slow_policy)


def test_trajectory_energy_closes_exactly():
    problem, pt = tiny(True)
    result = forward_pass(problem, backward_pass(problem, "penalty", 0.6, 1e4), 0.6)
    assert result.feasible
    assert result.audit["balanced"], result.audit
    assert result.audit["mechanical_imbalance_relative"] < 1e-12


def test_traces_advanced_together_equal_each_alone(repo_root):
    """forward_passes shares a step's transitions and one kernel call among the traces in the same
    state; every trace must be exactly what forward_pass gives from its SOC alone (HMMWV two-mode,
    FTP75's first 120 s, five SOCs of which two coincide)."""
    from splitsearch.dp.forward import forward_passes
    from splitsearch.powertrain import cycles
    from splitsearch.powertrain.sizing import with_mg_ratings
    from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

    config = with_mg_ratings(load_vehicle_config(repo_root / "configs/hmmwv.toml"), 60, 60)
    pt = build_powertrain(config, "C0 0C S0 RS", "C0 0C SR RS")
    problem = DPProblem.build(pt, cycles.load("FTP75").truncated(120), Grids.from_config(config.ddp))
    backward = backward_pass(problem, "penalty", 0.55, config.ddp.soc_weight)
    socs = [0.52, 0.55, 0.55, 0.5575, 0.58]
    together = forward_passes(problem, backward, socs)
    for soc, trace in zip(socs, together):
        alone = forward_pass(problem, backward, soc)
        assert trace.feasible and alone.feasible
        assert trace.fuel_g == alone.fuel_g and trace.soc_end == alone.soc_end
        pd.testing.assert_frame_equal(trace.frame, alone.frame, check_exact=True)
    assert len({t.fuel_g for t in together}) == 4, "the traces must differ"


def test_engine_off_can_only_lower_the_fuel():
    on_only = tiny(False)[0]
    with_off = tiny(True)[0]
    a = forward_pass(on_only, backward_pass(on_only, "penalty", 0.6, 1e4), 0.6, engine_on0=True)
    b = forward_pass(with_off, backward_pass(with_off, "penalty", 0.6, 1e4), 0.6, engine_on0=True)
    assert a.feasible and b.feasible
    assert b.fuel_g <= a.fuel_g + 1e-9


def test_dp_never_needs_more_fuel_than_the_rule_based_controller():
    """Optimality sanity (Prius, first 200 s of UDDS): the rule-based controller of Table 2.1 run
    through the DP's own model and grid, against the DP held to the same final SOC."""
    from splitsearch.powertrain import cycles
    from splitsearch.dp import rule_based_trajectory

    config = load_vehicle_config(ROOT / "configs/prius_ths.toml")
    pt = build_powertrain(config)
    section = config.ddp.model_copy(update={
        "engine_speed_rpm": Grid(start=1000, stop=4000, step=100),
        "soc": Grid(start=0.4, stop=0.7, step=0.006),
        "throttle": Grid(start=0.0, stop=1.0, step=0.05),
        "mg1_torque_nm": Grid(start=-55, stop=55, step=5),
    })
    problem = DPProblem.build(pt, cycles.load("UDDS").truncated(200), Grids.from_config(section))
    rule = rule_based_trajectory(problem, 0.6, backward_pass(problem, "free", 0.6, 0.0))
    assert rule.feasible and rule.fuel_g > 0
    dp = forward_pass(problem, backward_pass(problem, "hard", rule.soc_end, 0.0), 0.6)
    assert dp.feasible
    # a SOC difference inside the terminal band is worth at most this much fuel (35 % path efficiency)
    batt = pt.battery
    allowance = abs(dp.soc_end - rule.soc_end) * batt.capacity_c * float(batt.voc(0.55)) / (0.35 * pt.engine.fuel_lhv_j_per_g)
    assert dp.fuel_g <= rule.fuel_g + allowance
    assert dp.fuel_g < 0.95 * rule.fuel_g  # and by a clear margin: the rules are not optimal


def test_trajectory_audit_reports_margins_and_the_coulomb_count():
    problem, _ = tiny(True)
    result = forward_pass(problem, backward_pass(problem, "penalty", 0.6, 1e4), 0.6)
    audit = result.audit
    assert audit["soc_coulomb_check"] < 1e-15
    margins = audit["constraint_margins"]
    assert set(margins) >= {"mg1_speed", "mg2_speed", "mg1_torque", "mg2_torque", "battery_power", "soc"}
    assert all(value >= -1e-9 for value in margins.values()), margins


@pytest.mark.parametrize("rule", ["optimal", "thesis"])
def test_dual_mode_shifts_follow_their_rule(rule):
    """GM two-mode on a gentle 0-12 m/s cycle: with the optimal rule every shift happens with the
    joining MG shaft at rest; with the thesis's rule the mode is the prescribed one at every step."""
    from splitsearch.dp import thesis_mode_rule

    config = load_vehicle_config(ROOT / "configs/hmmwv.toml")
    config = config.model_copy(update={"ddp": config.ddp.model_copy(update={
        "mode_rule": rule,
        "engine_speed_rpm": Grid(start=1000, stop=3000, step=100),
        "soc": Grid(start=0.45, stop=0.65, step=0.01),
        "throttle": Grid(start=0.0, stop=1.0, step=0.1),
        "mg1_torque_nm": Grid(start=-300, stop=300, step=15),
    })})
    pt = build_powertrain(config, "C0 0C S0 RS", "C0 0C SR RS")
    speeds = np.r_[np.linspace(0, 12, 25), np.full(10, 12.0)]  # no hard braking: forced mode 2 can regenerate little
    cycle = Cycle("gentle", np.arange(len(speeds), dtype=float), speeds)
    problem = DPProblem.build(pt, cycle, Grids.from_config(config.ddp))
    backward = backward_pass(problem, "penalty", 0.55, 1e5)
    if rule == "thesis":
        expected = thesis_mode_rule(pt, problem.speeds_mps, 1.0, config.ddp.mode_rule_speed_mps, config.ddp.mode_rule_power_kw * 1e3)
        assert expected[0] == 0 and expected[-1] == 1  # the cycle crosses the rule's speed
        n = problem.grids.n_states
        for k in range(problem.n_steps):
            feasible = backward.feasible(k)
            other = 1 - expected[k]
            assert not feasible[other * n:(other + 1) * n].any()  # only the prescribed mode has a cost
            chosen = backward.policy[k][feasible]
            assert (chosen[:, 3] == expected[k + 1]).all()  # and every decision leads to the next prescribed mode
        assert backward.feasible(0)[:n].any()
        return
    result = forward_pass(problem, backward, 0.55)
    assert result.feasible, result.infeasible_step
    frame = result.frame
    assert result.audit["balanced"]
    shifts = frame[frame["mode"] != frame["mode_next"]]
    N = {m: problem.modes[m].N for m in (0, 1)}
    r_w, fd = pt.vehicle.wheel_radius_m, pt.vehicle.final_drive_ratio
    for _, row in shifts.iterrows():
        n = N[int(row["mode"]) - 1]
        w_join = n[problem.join_mg, 0] * row["engine_speed_next_radps"] + n[problem.join_mg, 1] * row["speed_next_mps"] * fd / r_w
        assert abs(w_join) <= problem.shift_tolerance_radps + 1e-9


def test_kernel_battery_step_equals_the_battery_model():
    """The compiled SOC step against Battery.current / power_limits (Eqs. 2.12-2.13), including
    powers outside the limits and next SOCs outside the grid."""
    from splitsearch.dp.kernel import battery_columns, soc_steps

    pt = build_powertrain(load_vehicle_config(ROOT / "configs/prius_ths.toml"))
    batt = pt.battery
    soc = np.linspace(0.4, 0.7, 11)
    rng = np.random.default_rng(3)
    p_lo, p_hi = batt.power_limits(soc)
    power = np.r_[rng.uniform(1.2 * p_lo.min(), 1.2 * p_hi.max(), 200), 0.0, p_lo.min(), p_hi.max()]
    dt_per_q = 10.0 / batt.capacity_c  # a long step so that some next SOCs leave the grid
    nxt, ok = soc_steps(power, soc, battery_columns(batt, soc), dt_per_q)
    expected = soc[None, :] - batt.current(soc[None, :], power[:, None]) * dt_per_q
    within = (power[:, None] >= p_lo[None, :] - 1e-9) & (power[:, None] <= p_hi[None, :] + 1e-9)
    assert (ok == within).all()
    assert ok.any() and (~ok).any() and ((expected[ok] > soc[-1]) | (expected[ok] < soc[0])).any()
    np.testing.assert_allclose(nxt[ok], expected[ok], rtol=0, atol=1e-15)


def test_kernel_best_transition_equals_brute_force_and_keeps_the_first_of_ties():
    """The compiled step against plain loops: least violation, the cost among the feasible (else
    the least violating), the first row of exact ties, and a state with no rows."""
    from splitsearch.dp.kernel import battery_columns, best_transitions

    pt = build_powertrain(load_vehicle_config(ROOT / "configs/prius_ths.toml"))
    batt = pt.battery
    grid = np.linspace(0.5, 0.6, 6)
    rng = np.random.default_rng(7)
    n_states, n_rows = 4, 60
    J_next = rng.uniform(0, 50, (n_states, len(grid)))
    V_next = rng.uniform(-0.02, 0.05, (n_states, len(grid)))  # feasible and infeasible neighbours
    src = rng.integers(0, n_states - 1, n_rows)  # the last state has no transitions
    fuel = np.round(rng.uniform(0, 2, n_rows), 1)
    power = rng.uniform(-40e3, 40e3, n_rows)
    i0 = rng.integers(0, n_states - 1, n_rows)
    i1 = i0 + 1
    f = rng.uniform(0, 1, n_rows)
    # exact duplicates of earlier rows: ties that must go to the earlier row
    for dup, orig in ((50, 3), (51, 10), (52, 3)):
        src[dup], fuel[dup], power[dup], i0[dup], i1[dup], f[dup] = src[orig], fuel[orig], power[orig], i0[orig], i1[orig], f[orig]
    dt_per_q = 5.0 / batt.capacity_c  # large SOC moves: some leave the grid's range
    cost, row, nxt, viol = best_transitions(src, fuel, power, i0, i1, f, grid, battery_columns(batt, grid), dt_per_q, grid,
                                            J_next, V_next, n_states, BIG, DEAD_VIOLATION, VIOLATION_COST_G)
    seen = {"feasible": 0, "infeasible": 0}
    for s in range(n_states):
        for j, soc in enumerate(grid):
            best, best_r, least_v, least_cost = np.inf, -1, np.inf, BIG
            for r in range(n_rows):
                if src[r] != s:
                    continue
                p_lo, p_hi = batt.power_limits(soc)
                if not (p_lo - 1e-9 <= power[r] <= p_hi + 1e-9):
                    continue
                sn = soc - float(batt.current(soc, power[r])) * dt_per_q
                interp = lambda table: float(np.interp(sn, grid, (1 - f[r]) * table[i0[r]] + f[r] * table[i1[r]]))  # noqa: E731
                v = max(sn - grid[-1], grid[0] - sn, interp(V_next))
                c = fuel[r] + interp(J_next)
                if v < least_v - 1e-12:
                    least_v, least_cost = v, c
                if v <= 1e-12 and c < best - 1e-12:
                    best, best_r = c, r
            assert row[s, j] == best_r, (s, j)
            if s == n_states - 1:
                continue
            assert abs(viol[s, j] - least_v) <= 1e-12
            assert abs(cost[s, j] - (best if best_r >= 0 else least_cost + VIOLATION_COST_G * least_v)) <= 1e-9
            seen["feasible" if best_r >= 0 else "infeasible"] += 1
    assert seen["feasible"] and seen["infeasible"], seen
    assert (row[n_states - 1] == -1).all() and (cost[n_states - 1] == BIG).all() and (viol[n_states - 1] == DEAD_VIOLATION).all()
    assert not np.isin(row, [50, 51, 52]).any()


def test_feasible_soc_range_does_not_depend_on_the_soc_grid():
    """Level-set feasibility (Backward): over FTP75's first bag without the engine-off state, the
    initial SOCs that can finish are the same for SOC steps 0.006 and 0.003. With an on/off
    feasibility flag in place of V (measured) they were 0.484-0.58 and 0.40-0.64 on this grid:
    the feasible set shrank by up to a cell wherever the SOC moved less than a cell in a step."""
    from splitsearch.powertrain import cycles

    config = load_vehicle_config(ROOT / "configs/prius_ths.toml")
    pt = build_powertrain(config)
    cycle = cycles.load("FTP75").truncated(505)
    ranges = []
    for step in (0.006, 0.003):
        section = config.ddp.model_copy(update={
            "engine_off": False, "soc": Grid(start=0.4, stop=0.7, step=step),
            "engine_speed_rpm": Grid(start=1000, stop=4000, step=100), "throttle": Grid(start=0, stop=1, step=0.05),
            "mg1_torque_nm": Grid(start=-55, stop=55, step=5),
        })
        problem = DPProblem.build(pt, cycle, Grids.from_config(section))
        ok = backward_pass(problem, "free", 0.55, 0.0).feasible(0).any(axis=0)
        ranges.append((problem.grids.soc[ok].min(), problem.grids.soc[ok].max()))
    np.testing.assert_allclose(ranges[0], ranges[1], atol=1e-9)
    assert ranges[0][1] - ranges[0][0] > 0.25  # and nearly the whole 0.4-0.7 window


@pytest.mark.parametrize("control", ["torque_grid", "next_speed"])
def test_vectorised_interior_path_is_bit_identical_to_the_scalar_path(control, repo_root):
    """The kernel's branch-free interior-SOC loop (rows whose SOC moves under a grid cell) gives
    exactly what the pair-by-pair path gives, on real HMMWV two-mode steps, with random J and V
    (feasible and infeasible neighbours) so that every branch is taken."""
    from splitsearch.dp import Grids, DPProblem
    from splitsearch.dp.kernel import best_transitions, narrow_power_band
    from splitsearch.dp.transitions import all_transitions
    from splitsearch.dp.backward import speed_weights
    from splitsearch.powertrain import cycles

    config = load_vehicle_config(repo_root / "configs" / "hmmwv.toml")
    section = config.ddp.model_copy(update={"mg1_control": control})
    pt = build_powertrain(config, "C0 0C S0 RS", "C0 0C SR RS")
    grids = Grids.from_config(section)
    problem = DPProblem.build(pt, cycles.load("FTP75").truncated(60), grids)
    n_states = grids.n_states * problem.n_modes
    rng = np.random.default_rng(11)
    lo, hi = narrow_power_band(problem.battery_cols, grids.soc, problem.dt_per_capacity)
    fast_rows = 0
    for k in (5, 25, 40):  # launch, cruise, braking
        tr = all_transitions(problem, k)
        fast_rows += int(((tr.battery_power_w > lo) & (tr.battery_power_w < hi)).sum())
        J = np.cumsum(rng.uniform(0, 8, (n_states, len(grids.soc))), axis=1)[:, ::-1].copy()
        V = rng.uniform(-0.01, 0.004, (n_states, len(grids.soc)))
        i0, i1, f = speed_weights(problem, tr)
        args = (np.ascontiguousarray(tr.src, dtype=np.int64), np.ascontiguousarray(tr.fuel_g), np.ascontiguousarray(tr.battery_power_w),
                i0, i1, f, grids.soc, problem.battery_cols, problem.dt_per_capacity, grids.soc, J, V, n_states, BIG, DEAD_VIOLATION,
                VIOLATION_COST_G)
        for fast, slow in zip(best_transitions(*args, True), best_transitions(*args, False)):
            assert np.array_equal(fast, slow)
    assert fast_rows > 1000  # the fast path was taken


def _pruned_step_is_bit_identical(problem, tr, J, V, n_states):
    """Assert that one step's pruned kernel results equal the unpruned kernel's, bit for bit; return
    the pairs the pruned kernel evaluated and the rows it evaluated at every SOC (``full``)."""
    from splitsearch.dp.backward import best_of_step
    from splitsearch.dp.prune import grouped_step, prune_groups
    from splitsearch.dp.backward import BIG, DEAD_VIOLATION, VIOLATION_COST_G, kernel_inputs

    fast, slow = best_of_step(problem, tr, J, V, n_states, prune=True), best_of_step(problem, tr, J, V, n_states, prune=False)
    for a, b in zip(fast, slow):
        assert np.array_equal(a, b)
    i0, i1, f, src, fuel, power = kernel_inputs(problem, tr)
    g = problem.grids
    groups = prune_groups(src, fuel, power, i0, i1, f, g.soc, problem.battery_cols, problem.dt_per_capacity, n_states, n_states)
    counted = np.zeros(1, dtype=np.int64)
    grouped_step(groups, src, fuel, power, i0, i1, f, g.soc, problem.battery_cols, problem.dt_per_capacity, np.ascontiguousarray(J),
                 np.ascontiguousarray(V), n_states, BIG, DEAD_VIOLATION, VIOLATION_COST_G, counted)
    return int(counted[0]), groups[-1]


def test_pruned_kernel_with_full_rows_is_bit_identical(repo_root):
    """The Prius's small battery moves the SOC by more than a grid cell at high power: those rows are
    outside the linear bound and evaluated at every SOC (``full``), the others pair by pair; both
    together must give the unpruned kernel's results bit for bit, in row order (ties to the first)."""
    from splitsearch.dp import Grids, DPProblem
    from splitsearch.dp.transitions import all_transitions
    from splitsearch.powertrain import cycles

    config = load_vehicle_config(repo_root / "configs" / "prius_ths.toml")
    pt = build_powertrain(config)
    grids = Grids.from_config(config.ddp)
    problem = DPProblem.build(pt, cycles.load("FTP75").truncated(60), grids)
    n_states = grids.n_states * problem.n_modes
    back = backward_pass(problem, "penalty", 0.55, config.ddp.soc_weight)
    seen_full = seen_pairs = 0
    for k in (22, 30, 45, 50):
        tr = all_transitions(problem, k)
        J, V = back.cost_to_go[k + 1], back.violation[k + 1]
        pairs, full = _pruned_step_is_bit_identical(problem, tr, J, V, n_states)
        seen_full, seen_pairs = seen_full + int(full.sum()), seen_pairs + pairs - int(full.sum()) * grids.soc.size
    assert seen_full > 0 and seen_pairs > 0  # both paths were taken


@pytest.mark.parametrize("random_tables", [False, True])
def test_pruned_kernel_is_bit_identical_and_skips_most_pairs(random_tables, repo_root):
    """dp.prune skips (transition, SOC) pairs by an exact lower bound against an exact upper
    bound: the step's results must be bit-identical to the unpruned kernel's, on the cost-to-go of
    a real backward pass (where most pairs must be skipped, or the pruning is not working) and on
    random J and V with feasible and infeasible neighbours (every branch)."""
    from splitsearch.dp import Grids, DPProblem
    from splitsearch.dp.transitions import all_transitions
    from splitsearch.powertrain import cycles
    from splitsearch.powertrain.sizing import with_mg_ratings

    config = with_mg_ratings(load_vehicle_config(repo_root / "configs" / "hmmwv.toml"), 60, 60)
    section = config.ddp.model_copy(update={"mg1_control": "next_speed"})
    pt = build_powertrain(config, "C0 0C S0 RS", "C0 0C SR RS")
    grids = Grids.from_config(section)
    problem = DPProblem.build(pt, cycles.load("FTP75").truncated(60), grids)
    n_states = grids.n_states * problem.n_modes
    back = backward_pass(problem, "penalty", 0.55, section.soc_weight)
    rng = np.random.default_rng(5)
    needed_share = []
    for k in (22, 35, 50):  # launch, cruise, braking
        tr = all_transitions(problem, k)
        J, V = back.cost_to_go[k + 1], back.violation[k + 1]
        if random_tables:
            J = np.cumsum(rng.uniform(0, 8, J.shape), axis=1)[:, ::-1].copy()
            V = rng.uniform(-0.01, 0.004, V.shape)
        pairs, full = _pruned_step_is_bit_identical(problem, tr, J, V, n_states)
        needed_share.append(pairs / (tr.src.size * grids.soc.size))
    if not random_tables:
        assert max(needed_share) < 0.10, needed_share  # whole groups are evaluated where one row may matter
