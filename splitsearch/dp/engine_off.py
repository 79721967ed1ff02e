"""The DP's rows from and to the engine-off state under ``mg1_control = next_speed``, compiled
(numba): off -> off (the engine held at rest, MG1's or MG2's torque on the grid, or the friction
brake alone), off -> on (cranking onto each grid speed) and on -> off (stopping within the step,
MG1's or MG2's torque on the grid), checked against Eq. (5.12) and costed, in the order and with
the arithmetic of the numpy path term by term (:func:`splitsearch.dp.transitions._from_off`,
:func:`splitsearch.dp.transitions._stopping` and ``_Batches.check``), which stays the reference:
the rows are bit-identical (``tests/unit/test_ddp_landing.py``).

Why compiled: these rows are few (about 3,500 candidates per mode and step on the HMMWV at the
Table 5.2 grid) but the numpy path spends some hundred small whole-array operations on them: about
2.5 ms per mode and evaluated step, 10-15 % of a default-control FTP75 solve, and most of a forward
trace's step.
"""

from __future__ import annotations

import math

import numpy as np

from splitsearch.dp.landing import _least_brake, _limits, _machine
from splitsearch.jit import njit_cached
from splitsearch.powertrain.interp import electrical_power_at, inverse_step

OFF_OFF, CRANK, STOP = 1, 2, 3  # TransitionKind values
TOL_NM = 1e-9  # limits_ok's and the stopping rule's slack


@njit_cached(inline="always")
def _lim(speed, curves):
    """:func:`splitsearch.dp.landing._limits` with a machine's torque curves as one tuple."""
    return _limits(speed, curves[0], curves[1], curves[2], curves[3])


@njit_cached(error_model="numpy")
def _from_off(c, n, dt, M, ML, N, out_start, out_end, out_accel, out_torque, accel_limit, t1_all, mg1_order, n_on, w_grid, mirror_ok,
              mg1_curves, mg2_curves):
    """The candidates from the off state (:func:`splitsearch.dp.transitions._from_off`) appended to
    ``c`` (src, MG1 index, kind, ω_e start, ω_e end, T_e, T_MG1, T_MG2, T_brake) from row ``n``;
    returns the next free row."""
    c_src, c_mg1, c_kind, c_w0, c_w1, c_te, c_t1, c_t2, c_tb = c
    G = t1_all.shape[0]
    mid = 0.5 * (out_start + out_end)
    decel = out_accel < 0
    # off -> off, MG1's torque on the grid: MG2 from the output row of the locked dynamics, at its
    # limit with the brake taking the rest where it would regenerate beyond it (_machine_with_brake)
    lo, hi = _lim(N[1, 0] * 0.0 + N[1, 1] * mid, mg2_curves)
    for p in range(G):
        t1 = t1_all[p]
        t = (out_accel - ML[1, 0] * 0.0 - ML[1, 1] * out_torque - ML[1, 2] * t1) / ML[1, 3]
        need_lo, need_hi = (t < lo) and decel, (t > hi) and decel
        t2 = lo if need_lo else (hi if need_hi else t)
        rest = out_accel - ML[1, 0] * 0.0 - ML[1, 1] * out_torque - ML[1, 2] * t1 - ML[1, 3] * t2
        c_src[n], c_mg1[n], c_kind[n] = n_on, mg1_order[p], OFF_OFF
        c_w0[n], c_w1[n], c_te[n], c_t1[n], c_t2[n], c_tb[n] = 0.0, 0.0, 0.0, t1, t2, (rest / ML[1, 1] if (need_lo or need_hi) else 0.0)
        n += 1
    # the same DOF with MG2's torque on the grid (MG1 solved), where MG2 is within its limits
    if mirror_ok:
        lo2, hi2 = _lim(N[1, 0] * 0.0 + N[1, 1] * mid, mg2_curves)
        lo, hi = _lim(N[0, 0] * 0.0 + N[0, 1] * mid, mg1_curves)
        for p in range(G):
            t2 = t1_all[p]
            if not ((t2 >= lo2 - TOL_NM) and (t2 <= hi2 + TOL_NM)):
                continue
            t = (out_accel - ML[1, 0] * 0.0 - ML[1, 1] * out_torque - ML[1, 3] * t2) / ML[1, 2]
            need_lo, need_hi = (t < lo) and decel, (t > hi) and decel
            t1 = lo if need_lo else (hi if need_hi else t)
            rest = out_accel - ML[1, 0] * 0.0 - ML[1, 1] * out_torque - ML[1, 2] * t1 - ML[1, 3] * t2
            c_src[n], c_mg1[n], c_kind[n] = n_on, G + mg1_order[p], OFF_OFF
            c_w0[n], c_w1[n], c_te[n], c_t1[n], c_t2[n], c_tb[n] = 0.0, 0.0, 0.0, t1, t2, (rest / ML[1, 1] if (need_lo or need_hi) else 0.0)
            n += 1
    if decel:  # the friction brake alone, both machines idle (MG1 index 2G)
        c_src[n], c_mg1[n], c_kind[n] = n_on, 2 * G, OFF_OFF
        c_w0[n], c_w1[n], c_te[n], c_t1[n], c_t2[n], c_tb[n] = 0.0, 0.0, 0.0, 0.0, 0.0, (out_accel - ML[1, 1] * out_torque) / ML[1, 1]
        n += 1
    return _cranking(c, n, dt, M, N, out_start, out_end, out_accel, out_torque, accel_limit, n_on, w_grid, mg1_curves, mg2_curves)


@njit_cached(error_model="numpy")
def _cranking(c, n, dt, M, N, out_start, out_end, out_accel, out_torque, accel_limit, n_on, w_grid, mg1_curves, mg2_curves):
    """Off -> on: crank the unfuelled engine onto each grid speed (StepModel.landing_torques from rest)."""
    c_src, c_mg1, c_kind, c_w0, c_w1, c_te, c_t1, c_t2, c_tb = c
    mid = 0.5 * (out_start + out_end)
    decel = out_accel < 0
    M00, M01, M02, M03, M10, M11, M12, M13 = M[0, 0], M[0, 1], M[0, 2], M[0, 3], M[1, 0], M[1, 1], M[1, 2], M[1, 3]
    det, det_b = M02 * M13 - M03 * M12, M02 * M11 - M01 * M12
    c1, c2 = ((-M01) * M13 - M03 * (-M11)) / det, (M02 * (-M11) - M12 * (-M01)) / det
    lo2r = _lim(N[1, 0] * 0.0 + N[1, 1] * mid, mg2_curves)[0]
    dt_brake = (out_end - out_start) / out_accel if decel else 0.0
    for k in range(w_grid.shape[0]):
        d = w_grid[k] / dt
        if not abs(d) <= accel_limit:
            continue
        r0 = d - M00 * 0.0 - M01 * out_torque
        r1 = out_accel - M10 * 0.0 - M11 * out_torque
        t1, t2 = (r0 * M13 - M03 * r1) / det, (M02 * r1 - M12 * r0) / det
        t1_0, t2_0 = t1, t2
        tb = 0.0
        if t2 < lo2r and decel:
            t2 = lo2r
            a, b = r0 - M03 * t2, r1 - M13 * t2
            t1, tb = (a * M11 - M01 * b) / det_b, (M02 * b - M12 * a) / det_b
        if decel:
            x = 0.5 * (0.0 + (0.0 + d * dt_brake))
            blo1, bhi1 = _lim(N[0, 0] * x + N[0, 1] * mid, mg1_curves)
            bhi2 = _lim(N[1, 0] * x + N[1, 1] * mid, mg2_curves)[1]
            bad = ((t1 < blo1 - TOL_NM) or (t1 > bhi1 + TOL_NM) or (t2 > bhi2 + TOL_NM) or ((t2 < lo2r - TOL_NM) and not (tb < 0))
                   or (tb > TOL_NM))
            if bad:
                brake = _least_brake(t1_0, t2_0, c1, c2, blo1, bhi1, lo2r, bhi2)
                if math.isfinite(brake):
                    a, b = r0 - M01 * brake, r1 - M11 * brake
                    t1, t2, tb = (a * M13 - M03 * b) / det, (M02 * b - M12 * a) / det, brake
        c_src[n], c_mg1[n], c_kind[n] = n_on, k, CRANK
        c_w0[n], c_w1[n], c_te[n], c_t1[n], c_t2[n], c_tb[n] = 0.0, w_grid[k], 0.0, t1, t2, tb
        n += 1
    return n


@njit_cached(error_model="numpy")
def _stopping(c, n, on_speeds, dt, M, out_accel, out_torque, accel_limit, t1_all, mg1_order, solvable_02):
    """On -> off within the step: the engine torque (friction and clutch, ≤ 0) and MG2 from the
    dynamics with MG1's torque on the grid (StepModel.stopping_torques); then mirrored (MG2's on the grid)."""
    c_src, c_mg1, c_kind, c_w0, c_w1, c_te, c_t1, c_t2, c_tb = c
    G = t1_all.shape[0]
    for mirrored in range(2):
        if mirrored == 1 and not solvable_02:
            break
        for e in range(on_speeds.shape[0]):
            w0 = on_speeds[e]
            d = -w0 / dt
            for p in range(G):
                tg = t1_all[p]
                if mirrored == 0:
                    r0 = d - M[0, 1] * out_torque - M[0, 2] * tg
                    r1 = out_accel - M[1, 1] * out_torque - M[1, 2] * tg
                    det = M[0, 0] * M[1, 3] - M[0, 3] * M[1, 0]
                    te, other = (r0 * M[1, 3] - M[0, 3] * r1) / det, (M[0, 0] * r1 - M[1, 0] * r0) / det
                    t1, t2 = tg, other
                else:
                    r0 = d - M[0, 1] * out_torque - M[0, 3] * tg
                    r1 = out_accel - M[1, 1] * out_torque - M[1, 3] * tg
                    det = M[0, 0] * M[1, 2] - M[0, 2] * M[1, 0]
                    te, other = (r0 * M[1, 2] - M[0, 2] * r1) / det, (M[0, 0] * r1 - M[1, 0] * r0) / det
                    t1, t2 = other, tg
                if not ((te <= TOL_NM) and (abs(d) <= accel_limit)):
                    continue
                c_src[n], c_mg1[n], c_kind[n] = e, mirrored * G + mg1_order[p], STOP
                c_w0[n], c_w1[n], c_te[n], c_t1[n], c_t2[n], c_tb[n] = w0, 0.0, te, t1, t2, 0.0
                n += 1
    return n


@njit_cached(error_model="numpy")
def off_rows(on_speeds, from_off, stopping, dt, M, ML, N, out_start, out_end, out_accel, out_torque, accel_limit, t1_all, mg1_order, n_on,
             w_grid, mirror_ok, solvable_02, mg1_axis, mg1_motor, mg1_gen, mg1_mirror, mg2_axis, mg2_motor, mg2_gen, mg2_mirror,
             mg1_speed_axis, mg1_torque_axis, mg1_eff, mg2_speed_axis, mg2_torque_axis, mg2_eff, mg1_max_speed, mg2_max_speed, accessory_w):
    """The feasible engine-off rows of one mode and step: (src, throttle −1, MG1 index, kind, next
    engine speed, battery power W, T_e, T_MG1, T_MG2, T_brake, mid-step ω_e, ω_MG1, ω_MG2).
    ``from_off``: the rows from the off state (numbered ``n_on``); ``stopping``: the rows from each of
    ``on_speeds`` (numbered by place) to off. ``M``/``ML``: rows 0-1 of the mode's Eq. (3.4) matrix
    and of its engine-locked one; ``N``: Eq. (4.8); ``t1_all``: the MG1 grid in ``mg1_order``."""
    G = t1_all.shape[0]
    E = on_speeds.shape[0] if stopping else 0
    cap = 2 * G + 1 + w_grid.shape[0] + 2 * E * G
    c = (np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int64),
         np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap))
    mg1_curves, mg2_curves = (mg1_axis, mg1_motor, mg1_gen, mg1_mirror), (mg2_axis, mg2_motor, mg2_gen, mg2_mirror)
    n = 0
    if from_off:
        n = _from_off(c, n, dt, M, ML, N, out_start, out_end, out_accel, out_torque, accel_limit, t1_all, mg1_order, n_on, w_grid, mirror_ok,
                      mg1_curves, mg2_curves)
    if stopping:
        n = _stopping(c, n, on_speeds, dt, M, out_accel, out_torque, accel_limit, t1_all, mg1_order, solvable_02)
    c_src, c_mg1, c_kind, c_w0, c_w1, c_te, c_t1, c_t2, c_tb = c
    # Eq. (5.12) on every candidate (limits_ok) and the battery power of those kept (Eq. 2.10)
    ix1, iy1, ix2, iy2 = inverse_step(mg1_speed_axis), inverse_step(mg1_torque_axis), inverse_step(mg2_speed_axis), inverse_step(mg2_torque_axis)
    keep = np.empty(n, np.int64)
    power, we_mid, w1_mid, w2_mid = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    m = 0
    for i in range(n):
        w1_0, w2_0 = N[0, 0] * c_w0[i] + N[0, 1] * out_start, N[1, 0] * c_w0[i] + N[1, 1] * out_start
        w1_1, w2_1 = N[0, 0] * c_w1[i] + N[0, 1] * out_end, N[1, 0] * c_w1[i] + N[1, 1] * out_end
        m1, m2 = 0.5 * (w1_0 + w1_1), 0.5 * (w2_0 + w2_1)
        lo1, hi1 = _lim(m1, mg1_curves)
        lo2, hi2 = _lim(m2, mg2_curves)
        t1, t2, tb = c_t1[i], c_t2[i], c_tb[i]
        braking = tb < 0
        if not ((max(abs(w1_0), abs(w1_1)) <= mg1_max_speed) and (max(abs(w2_0), abs(w2_1)) <= mg2_max_speed)
                and (t1 >= lo1 - TOL_NM) and (t1 <= hi1 + TOL_NM) and ((t2 >= lo2 - TOL_NM) or braking) and ((t2 <= hi2 + TOL_NM) or braking)
                and (tb <= TOL_NM)):
            continue
        p1 = electrical_power_at(mg1_speed_axis, mg1_torque_axis, mg1_eff, m1, t1, mg1_mirror, ix1, iy1)
        p2 = electrical_power_at(mg2_speed_axis, mg2_torque_axis, mg2_eff, m2, t2, mg2_mirror, ix2, iy2)
        keep[m], power[m] = i, p1 + p2 + accessory_w
        we_mid[m], w1_mid[m], w2_mid[m] = 0.5 * (c_w0[i] + c_w1[i]), m1, m2
        m += 1
    keep = keep[:m]
    return (c_src[keep], c_mg1[keep], c_kind[keep], c_w1[keep], power[:m].copy(), c_te[keep], c_t1[keep], c_t2[keep], c_tb[keep],
            we_mid[:m].copy(), w1_mid[:m].copy(), w2_mid[:m].copy())


def step_off_rows(problem, step, out, on_speeds, from_off: bool, stopping: bool) -> tuple:
    """:func:`off_rows` for one mode's :class:`StepModel` ``step`` and output motion ``out`` of a
    :class:`splitsearch.dp.problem.DPProblem` (``mg1_control = next_speed``)."""
    g, pt = problem.grids, problem.powertrain
    (c1, m1), (c2, m2) = _machine(pt.mg1), _machine(pt.mg2)
    f = lambda x: np.ascontiguousarray(np.asarray(x, dtype=float))  # noqa: E731
    ML = step.M_locked
    order = problem.mg1_order
    return off_rows(f(on_speeds), bool(from_off), bool(stopping), float(problem.dt_s), f(np.asarray(step.M, dtype=float)[:2]),
                    f(np.asarray(ML, dtype=float)[:2]), f(step.N), float(out.start_radps), float(out.end_radps), float(out.accel_radps2),
                    float(out.torque_nm), float(g.engine_accel_limit_radps2), f(g.mg1_torque_nm[order]), np.ascontiguousarray(order, dtype=np.int64),
                    int(g.n_on), f(g.engine_speed_radps), not (abs(ML[1, 2]) <= 1e-12 * abs(ML[1, 3])), bool(step.solvable(0, 2)),
                    *c1, *c2, *m1, *m2, float(step.mg_max_speed_radps[0]), float(step.mg_max_speed_radps[1]), float(step.accessory_power_w))
