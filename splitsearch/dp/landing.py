"""The DP's on -> on landing transitions from the grid's engine speeds, compiled (numba): the
step-model chain of :func:`splitsearch.dp.transitions._on_to_on_landing` element by element, with
the same arithmetic term by term, so the transitions are bit-identical to the numpy path, which
stays the reference (``tests/unit/test_ddp_landing.py``; ``all_transitions(..., compiled=False)``).

Per (source speed, throttle, next grid speed), thesis Eq. (3.4) rows 0-1 with both accelerations
imposed (:meth:`StepModel.landing_torques`: MG2 held at its regeneration limit with the brake
taking the rest while decelerating, then the least extra braking that brings both MGs within
their limits), the MG speeds of Eq. (4.8) at both ends, Eq. (5.12)'s limits
(:func:`splitsearch.dp.transitions.limits_ok` and the engine-acceleration limit), and for the rows
kept the battery power (Eq. 2.10 for each MG at its mid-step speed, plus the accessories).

Why compiled: through the step model's numpy calls these rows cost about 10 ms per mode and step
on the HMMWV at the Table 5.2 grid (41 × 41 × 41 candidates, some thirty whole-array passes and
two MG map evaluations), about a third of a default-control FTP75 solve. The speed-dependent terms
are computed once per (source, next speed) pair here, the torque terms once per candidate.
"""

from __future__ import annotations

import math

import numpy as np

from splitsearch.jit import njit_cached
from splitsearch.powertrain.interp import electrical_power_from_cell, interp_at, inverse_step, speed_cell

TORQUE_TOL_NM = 1e-9  # as limits_ok and StepModel._more_brake


@njit_cached(inline="always")
def _limits(speed, axis, motor, gen, mirror):
    """:meth:`MotorGenerator.torque_limits` at a speed: (min, max)."""
    x = abs(speed) if mirror else speed
    m, g = interp_at(x, axis, motor), interp_at(x, axis, gen)
    return (-g, m) if speed >= 0 else (-m, g)


@njit_cached(inline="always")
def _np_min(a, b):
    """np.minimum for scalars (NaN propagates)."""
    if a != a or b != b:
        return math.nan
    return a if a < b else b


@njit_cached(inline="always")
def _np_max(a, b):
    """np.maximum for scalars (NaN propagates)."""
    if a != a or b != b:
        return math.nan
    return a if a > b else b


@njit_cached(inline="always")
def _least_brake(t1_0, t2_0, c1, c2, lo1, hi1, lo2, hi2):
    """:meth:`StepModel.least_brake` for one candidate: the brake b ≤ 0 closest to 0 with
    T = T(0) + c b within [lo, hi] for both MGs, NaN where none is."""
    b_lo, b_hi = -math.inf, 0.0
    for k in range(2):
        t0, c, lo, hi = (t1_0, c1, lo1, hi1) if k == 0 else (t2_0, c2, lo2, hi2)
        if abs(c) < 1e-15:
            if not ((t0 >= lo) and (t0 <= hi)):
                b_hi = -math.inf
            continue
        u, v = (lo - t0) / c, (hi - t0) / c
        b_lo, b_hi = _np_max(b_lo, _np_min(u, v)), _np_min(b_hi, _np_max(u, v))
    return b_hi if b_lo <= b_hi else math.nan


@njit_cached(error_model="numpy")
def _pair_terms(w_grid, sources, dt, N, out_start, out_end, mid_out, decel, dt_brake, accel_limit, mg1_axis, mg1_motor, mg1_gen, mg1_mirror,
                mg2_axis, mg2_motor, mg2_gen, mg2_mirror, mg1_max_speed, mg2_max_speed):
    """Per (source, next grid speed) of :func:`landing_rows`: the engine acceleration, whether the MG
    speeds (both ends) and the engine acceleration are within their limits, the MG mid-step speeds,
    the torque limits there and at the brake rule's speeds, and per source MG2's regeneration limit."""
    E, n = sources.shape[0], w_grid.shape[0]
    N00, N01, N10, N11 = N[0, 0], N[0, 1], N[1, 0], N[1, 1]
    # per (source, next speed): the engine acceleration, whether the speeds and acceleration are within
    # their limits, the MG mid-step speeds and the torque limits there and at the brake rule's speeds
    dw = np.empty((E, n))
    pair_ok = np.zeros((E, n), dtype=np.bool_)
    mid1, mid2 = np.empty((E, n)), np.empty((E, n))
    lim = np.empty((E, n, 7))  # lo1, hi1, lo2, hi2 at mid-step speeds; lo1, hi1, hi2 of _more_brake
    regen = np.empty(E)
    for e in range(E):
        w0 = w_grid[sources[e]]
        regen[e] = _limits(N10 * w0 + N11 * mid_out, mg2_axis, mg2_motor, mg2_gen, mg2_mirror)[0]
        w1_0, w2_0 = N00 * w0 + N01 * out_start, N10 * w0 + N11 * out_start
        for k in range(n):
            w1 = w_grid[k]
            d = (w1 - w0) / dt
            dw[e, k] = d
            w1_1, w2_1 = N00 * w1 + N01 * out_end, N10 * w1 + N11 * out_end
            pair_ok[e, k] = ((max(abs(w1_0), abs(w1_1)) <= mg1_max_speed) and (max(abs(w2_0), abs(w2_1)) <= mg2_max_speed)
                             and abs(d) <= accel_limit)
            m1, m2 = 0.5 * (w1_0 + w1_1), 0.5 * (w2_0 + w2_1)
            mid1[e, k], mid2[e, k] = m1, m2
            lim[e, k, 0], lim[e, k, 1] = _limits(m1, mg1_axis, mg1_motor, mg1_gen, mg1_mirror)
            lim[e, k, 2], lim[e, k, 3] = _limits(m2, mg2_axis, mg2_motor, mg2_gen, mg2_mirror)
            if decel:
                w_end = w0 + d * dt_brake
                x = 0.5 * (w0 + w_end)
                lim[e, k, 4], lim[e, k, 5] = _limits(N00 * x + N01 * mid_out, mg1_axis, mg1_motor, mg1_gen, mg1_mirror)
                lim[e, k, 6] = _limits(N10 * x + N11 * mid_out, mg2_axis, mg2_motor, mg2_gen, mg2_mirror)[1]
    return dw, pair_ok, mid1, mid2, lim, regen


@njit_cached(error_model="numpy")
def landing_rows(w_grid, sources, dt, t_e_grid, fuel_gps, M, N, out_start, out_end, out_accel, out_torque, accel_limit,
                 mg1_axis, mg1_motor, mg1_gen, mg1_mirror, mg2_axis, mg2_motor, mg2_gen, mg2_mirror,
                 mg1_speed_axis, mg1_torque_axis, mg1_eff, mg2_speed_axis, mg2_torque_axis, mg2_eff,
                 mg1_max_speed, mg2_max_speed, accessory_w):
    """The feasible on -> on landing rows from the grid speeds ``sources`` (their indices; source,
    throttle, next speed, in that row-major order, the source numbered by its place in ``sources``):
    (source, throttle, next, T_MG1, T_MG2, T_brake, fuel rate g/s, battery power W). ``t_e_grid``,
    ``fuel_gps``: the sources' rows of :attr:`DPProblem.grid_engine_torque_nm` and
    :attr:`DPProblem.landing_fuel_gps`; ``M``, ``N``: the mode's Eq. (3.4) and (4.8)
    matrices; the output's motion over the step (:meth:`StepModel.output_over_step`); the MGs'
    torque curves (on ``mg*_axis``) and efficiency maps."""
    E, H = t_e_grid.shape  # E = the sources
    n = w_grid.shape[0]
    M00, M01, M02, M03 = M[0, 0], M[0, 1], M[0, 2], M[0, 3]
    M10, M11, M12, M13 = M[1, 0], M[1, 1], M[1, 2], M[1, 3]
    mid_out = 0.5 * (out_start + out_end)
    decel = out_accel < 0
    dt_brake = (out_end - out_start) / out_accel if decel else 0.0  # StepModel._more_brake's step length
    det = M02 * M13 - M03 * M12
    det_b = M02 * M11 - M01 * M12
    c1, c2 = ((-M01) * M13 - M03 * (-M11)) / det, (M02 * (-M11) - M12 * (-M01)) / det
    ix1, ix2 = inverse_step(mg1_speed_axis), inverse_step(mg2_speed_axis)
    dw, pair_ok, mid1, mid2, lim, regen = _pair_terms(w_grid, sources, dt, N, out_start, out_end, mid_out, decel, dt_brake, accel_limit, mg1_axis, mg1_motor,
                                                     mg1_gen, mg1_mirror, mg2_axis, mg2_motor, mg2_gen, mg2_mirror, mg1_max_speed, mg2_max_speed)
    # each pair's MG speed cells found once; the candidates in row-major (source, throttle, next speed)
    # order, written compact as they are kept, each pair's torque cells walking from the previous throttle's
    size = 0
    for e in range(E):
        for k in range(n):
            size += H * pair_ok[e, k]
    src, thr, nxt = np.empty(size, np.int64), np.empty(size, np.int64), np.empty(size, np.int64)
    t1_out, t2_out, tb_out, fuel_out, power_out = np.empty(size), np.empty(size), np.empty(size), np.empty(size), np.empty(size)
    sg1, ix1_, fx1, sg2, ix2_, fx2 = np.empty(n), np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n)
    hints1, hints2 = np.empty(n, np.int64), np.empty(n, np.int64)
    i = 0
    for e in range(E):
        lo2r = regen[e]
        for k in range(n):
            if pair_ok[e, k]:
                sg1[k], ix1_[k], fx1[k] = speed_cell(mg1_speed_axis, mid1[e, k], mg1_mirror, ix1)
                sg2[k], ix2_[k], fx2[k] = speed_cell(mg2_speed_axis, mid2[e, k], mg2_mirror, ix2)
                hints1[k], hints2[k] = mg1_torque_axis.shape[0] // 2, mg2_torque_axis.shape[0] // 2
        for h in range(H):
            te = t_e_grid[e, h]
            for k in range(n):
                if not pair_ok[e, k]:
                    continue
                lo1, hi1, lo2, hi2 = lim[e, k, 0], lim[e, k, 1], lim[e, k, 2], lim[e, k, 3]
                r0 = dw[e, k] - M00 * te - M01 * out_torque
                r1 = out_accel - M10 * te - M11 * out_torque
                t1 = (r0 * M13 - M03 * r1) / det
                t2 = (M02 * r1 - M12 * r0) / det
                t1_0, t2_0 = t1, t2
                tb = 0.0
                if t2 < lo2r and decel:  # MG2 at its regeneration limit, MG1 and the brake solved
                    t2 = lo2r
                    a, b = r0 - M03 * t2, r1 - M13 * t2
                    t1 = (a * M11 - M01 * b) / det_b
                    tb = (M02 * b - M12 * a) / det_b
                if decel:
                    blo1, bhi1, bhi2 = lim[e, k, 4], lim[e, k, 5], lim[e, k, 6]
                    bad = ((t1 < blo1 - TORQUE_TOL_NM) or (t1 > bhi1 + TORQUE_TOL_NM) or (t2 > bhi2 + TORQUE_TOL_NM)
                           or ((t2 < lo2r - TORQUE_TOL_NM) and not (tb < 0)) or (tb > TORQUE_TOL_NM))
                    if bad:
                        brake = _least_brake(t1_0, t2_0, c1, c2, blo1, bhi1, lo2r, bhi2)
                        if math.isfinite(brake):
                            a, b = r0 - M01 * brake, r1 - M11 * brake
                            t1 = (a * M13 - M03 * b) / det
                            t2 = (M02 * b - M12 * a) / det
                            tb = brake
                braking = tb < 0
                if not ((t1 >= lo1 - TORQUE_TOL_NM) and (t1 <= hi1 + TORQUE_TOL_NM) and ((t2 >= lo2 - TORQUE_TOL_NM) or braking)
                        and ((t2 <= hi2 + TORQUE_TOL_NM) or braking) and (tb <= TORQUE_TOL_NM)):
                    continue
                p1, hints1[k] = electrical_power_from_cell(mg1_torque_axis, mg1_eff, mid1[e, k], t1, (sg1[k], ix1_[k], fx1[k]), hints1[k])
                p2, hints2[k] = electrical_power_from_cell(mg2_torque_axis, mg2_eff, mid2[e, k], t2, (sg2[k], ix2_[k], fx2[k]), hints2[k])
                src[i], thr[i], nxt[i] = e, h, k
                t1_out[i], t2_out[i], tb_out[i] = t1, t2, tb
                fuel_out[i], power_out[i] = fuel_gps[e, h, k], p1 + p2 + accessory_w
                i += 1
    return src[:i], thr[:i], nxt[:i], t1_out[:i], t2_out[:i], tb_out[:i], fuel_out[:i], power_out[:i]

def _machine(mg) -> tuple:
    """A machine's torque curves (axis, motor, generator, mirrored) and efficiency map (speed axis, torque axis, map)."""
    f = lambda x: np.ascontiguousarray(x, dtype=float)  # noqa: E731
    return (f(mg.speed_radps), f(mg.max_torque_nm_vs_speed), f(mg.max_gen_torque_nm_vs_speed), bool(mg.speed_radps[0] >= 0)), \
        (f(mg.speed_radps), f(mg.torque_nm), f(mg.efficiency_map))


def grid_landing(problem, step, out, sources=None) -> tuple:
    """:func:`landing_rows` for one mode's :class:`StepModel` ``step`` and output motion ``out`` of a
    :class:`splitsearch.dp.problem.DPProblem`, from the grid speeds ``sources`` (indices; None: every
    grid speed)."""
    g, pt = problem.grids, problem.powertrain
    (c1, m1), (c2, m2) = _machine(pt.mg1), _machine(pt.mg2)
    M = np.ascontiguousarray(np.asarray(step.M, dtype=float)[:2])
    N = np.ascontiguousarray(np.asarray(step.N, dtype=float))
    t_e, fuel = problem.grid_engine_torque_nm, problem.landing_fuel_gps
    if sources is None:
        sources = np.arange(g.n_on)
    else:
        t_e, fuel = t_e[sources], fuel[sources]
    return landing_rows(np.ascontiguousarray(g.engine_speed_radps, dtype=float), np.ascontiguousarray(sources, dtype=np.int64), float(problem.dt_s),
                        np.ascontiguousarray(t_e, dtype=float), np.ascontiguousarray(fuel, dtype=float),
                        M, N, float(out.start_radps), float(out.end_radps), float(out.accel_radps2), float(out.torque_nm),
                        float(g.engine_accel_limit_radps2), *c1, *c2, *m1, *m2, float(step.mg_max_speed_radps[0]), float(step.mg_max_speed_radps[1]),
                        float(step.accessory_power_w))


@njit_cached()
def assemble_mode(out, at, l_src, l_thr, l_nxt, l_fuel_gps, l_power, w_grid, dt, s_src, s_thr, s_mg1, s_kind, s_speed, s_fuel_g, s_power,
                  s_shift, shift_at, mode, dest_mode, src_offset, n_states, n_on):
    """One mode's rows of :func:`splitsearch.dp.transitions.all_transitions` (``detail=False``,
    ``mg1_control = next_speed``) written into the backward pass's arrays ``out`` from row ``at``:
    the compiled landing rows, then the other rows (``s_*``: from off, stopping), then, for a
    dual-mode design without the thesis's rule, a copy in the other mode of each row that ends
    synchronous for the shift (``shift_at`` per landing speed index, ``s_shift`` per other row) —
    the order and values of the numpy assembly; with each row's kernel inputs of
    :func:`splitsearch.dp.backward.speed_weights`. ``dest_mode`` < 0: the row's own mode and the
    shift copies; else every row ends in that mode (the rule). Returns the next free row."""
    src, thr, mg1, kind, speed, fuel, power, dmode, i0, i1, f = out
    n_land, n_small = l_src.shape[0], s_src.shape[0]
    for copy in range(2):
        if copy == 1 and dest_mode >= 0:
            break
        d_mode = (mode if copy == 0 else 1 - mode) if dest_mode < 0 else dest_mode
        base = d_mode * n_states
        for r in range(n_land):
            if copy == 1 and not shift_at[l_nxt[r]]:
                continue
            k = l_nxt[r]
            src[at], thr[at], mg1[at], kind[at] = l_src[r] + src_offset, l_thr[r], k, 0
            speed[at], fuel[at], power[at], dmode[at] = w_grid[k], l_fuel_gps[r] * dt, l_power[r], d_mode
            top = k == n_on - 1
            i0[at] = (k - 1 if top else k) + base
            i1[at] = i0[at] + 1
            f[at] = 1.0 if top else 0.0
            at += 1
        for r in range(n_small):
            if copy == 1 and not s_shift[r]:
                continue
            src[at], thr[at], mg1[at], kind[at] = s_src[r] + src_offset, s_thr[r], s_mg1[r], s_kind[r]
            speed[at], fuel[at], power[at], dmode[at] = s_speed[r], s_fuel_g[r], s_power[r], d_mode
            if s_kind[r] == 0 or s_kind[r] == 2:  # ends on: a grid speed (next_speed control), its index the MG1 index
                k = s_mg1[r]
                top = k == n_on - 1
                i0[at] = (k - 1 if top else k) + base
                i1[at] = i0[at] + 1
                f[at] = 1.0 if top else 0.0
            else:
                i0[at], i1[at], f[at] = n_on + base, n_on + base, 0.0
            at += 1
    return at
