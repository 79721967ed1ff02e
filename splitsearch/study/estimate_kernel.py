"""The estimator's option table compiled (numba): the same arithmetic as the numpy step-model path
of :mod:`splitsearch.study.estimate_options`, which stays the reference it must match
(``tests/unit/test_estimate.py``, to 1e-9).

Why compiled: on FTP75 (996 distinct steps) with 21 engine speeds × 21 throttles + 21 engine-off
MG1 torques (two modes: 924 options a step) the numpy path took about 0.5 s, 45 % of it in the MG
efficiency maps' bilinear interpolation over every candidate, and the kernel about 0.03 s of CPU:
it evaluates the speed-dependent terms once per (step, engine speed), skips the battery terms of
mechanically infeasible options, walks the torque axis from the neighbouring throttle's cell and
needs no temporaries (``benchmarks/estimate_speed.py``); the mode matrices' entries are read into
locals before the loops (indexed inside the loops they cost about a third more time).

The chain per option (thesis Eq. 3.4 with ω̇_e = 0 imposed, Eq. 4.8, Eq. 5.12's limits, Eq. 2.10,
Eq. 2.13), as :meth:`StepModel.landing_torques` (with its :meth:`StepModel.least_brake` where an MG
leaves its limits while decelerating) / :meth:`StepModel.mg2_with_brake` / :meth:`StepModel.mg1_with_brake`,
:meth:`StepModel.evaluate`, :func:`splitsearch.dp.transitions.limits_ok`,
:meth:`MotorGenerator.electrical_power` and :meth:`Battery.current`.
"""

from __future__ import annotations

import numpy as np

from splitsearch.jit import njit_cached
from splitsearch.powertrain.interp import axis_cell, inverse_step

TORQUE_TOL_NM = 1e-9  # as limits_ok


def _njit(fn=None, **options):
    """:func:`splitsearch.jit.njit_cached`, usable bare (``@_njit``) or with options."""
    return njit_cached(**options)(fn) if fn is not None else njit_cached(**options)


@_njit(inline="always")
def _interp_pair(x, xp, fa, fb, inv):
    """np.interp of two curves ``fa``, ``fb`` on one increasing axis at a scalar (clamped at both ends;
    ``inv``: the axis's :func:`splitsearch.powertrain.interp.inverse_step`), the cell found once."""
    if x <= xp[0]:
        return fa[0], fb[0]
    if x >= xp[-1]:
        return fa[-1], fb[-1]
    i = axis_cell(xp, x, inv)  # np.searchsorted(xp, x, side="right") - 1 inside the axis
    w = (x - xp[i]) / (xp[i + 1] - xp[i])
    return fa[i] + (fa[i + 1] - fa[i]) * w, fb[i] + (fb[i + 1] - fb[i]) * w


@_njit(inline="always")
def _torque_limits(speed, axis, motor, gen, mirrored, inv):
    """:meth:`MotorGenerator.torque_limits`: (min, max) at a speed."""
    m, g = _interp_pair(abs(speed) if mirrored else speed, axis, motor, gen, inv)
    return (-g, m) if speed >= 0 else (-m, g)


@_njit(inline="always")
def _axis_cell(axis, x, inv):
    """Index and fraction on an axis, clamped (as :func:`components.bilinear`)."""
    xc = min(max(x, axis[0]), axis[-1])
    i = axis_cell(axis, xc, inv)
    return i, (xc - axis[i]) / (axis[i + 1] - axis[i])


@_njit(inline="always")
def _axis_cell_from(axis, x, i, inv):
    """:func:`_axis_cell` by walking from index ``i`` (the previous option's: torques move little between
    neighbouring throttles), the same cell as the bisection; on a nearly even axis (``inv`` < 0) the
    branch-free guess of :func:`splitsearch.powertrain.interp.axis_cell` instead."""
    if inv < 0.0:
        return _axis_cell(axis, x, inv)
    xc = min(max(x, axis[0]), axis[-1])
    n = axis.size
    i = min(max(i, 0), n - 2)
    while i > 0 and xc < axis[i]:
        i -= 1
    while i < n - 2 and xc >= axis[i + 1]:
        i += 1
    return i, (xc - axis[i]) / (axis[i + 1] - axis[i])


@_njit(inline="always")
def _speed_cell(speed, speed_axis, mirrored, inv):
    """The speed half of :func:`_electrical` (shared by every torque at one speed): the flip sign, index, fraction."""
    sign = -1.0 if (mirrored and speed < 0) else 1.0
    ix, fx = _axis_cell(speed_axis, sign * speed, inv)
    return sign, ix, fx


@_njit(inline="always")
def _electrical(speed, torque, cell, torque_axis, eff, hint, inv):
    """Eq. (2.10): electrical power (W, > 0 drawn) at a speed (its :func:`_speed_cell`) and torque,
    the efficiency bilinear on the map (mirrored, η(ω, T) = η(−ω, −T), for maps of speeds ≥ 0)."""
    sign, ix, fx = cell
    iy, fy = _axis_cell_from(torque_axis, sign * torque, hint, inv)
    eta = (1 - fx) * ((1 - fy) * eff[ix, iy] + fy * eff[ix, iy + 1]) + fx * ((1 - fy) * eff[ix + 1, iy] + fy * eff[ix + 1, iy + 1])
    mech = torque * speed
    return (mech / eta if mech > 0 else mech * eta), iy


@_njit(inline="always")
def _battery(p, battery):
    """(within the power limits, current at the start SOC): Eq. (2.13)'s physical root."""
    p_lo, p_hi, voc, r_dis, r_chg = battery[0], battery[1], battery[2], battery[3], battery[4]
    r = r_dis if p >= 0 else r_chg
    disc = max(voc * voc - 4.0 * p * r, 0.0)
    return (p >= p_lo) and (p <= p_hi), (voc - np.sqrt(disc)) / (2.0 * r)


@_njit(inline="always")
def _brake_interval(b_lo, b_hi, t0, c, lo, hi):
    """One MG's part of :meth:`StepModel.least_brake`: the interval of brakes b (T = t0 + c b within [lo, hi]) narrowed."""
    if abs(c) < 1e-15:
        return b_lo, (b_hi if (t0 >= lo and t0 <= hi) else -np.inf)
    u, v = (lo - t0) / c, (hi - t0) / c
    return max(b_lo, min(u, v)), min(b_hi, max(u, v))


@_njit(inline="always")
def _least_brake(t1_0, t2_0, c1, c2, lo1, hi1, lo2, hi2):
    """:meth:`StepModel.least_brake` for one option: the brake b <= 0 closest to 0 with both MG torques
    T = T(0) + c b within their limits (``t*_0``: the torques without the brake, ``c*``: their slopes
    in b); NaN where none is."""
    b_lo, b_hi = _brake_interval(-np.inf, 0.0, t1_0, c1, lo1, hi1)
    b_lo, b_hi = _brake_interval(b_lo, b_hi, t2_0, c2, lo2, hi2)
    return b_hi if b_lo <= b_hi else np.nan


@_njit(inline="always")
def _needs_more_brake(t1, t2, lo1, hi1, lo2, hi2, brake):
    """The ``bad`` test of :meth:`StepModel._more_brake` (decelerating): an MG torque out of its limits
    at the brake rule's speeds, MG2 below its regeneration limit without braking, or a pushing brake."""
    return (t1 < lo1 - TORQUE_TOL_NM or t1 > hi1 + TORQUE_TOL_NM or t2 > hi2 + TORQUE_TOL_NM
            or (t2 < lo2 - TORQUE_TOL_NM and not brake < 0) or brake > TORQUE_TOL_NM)


@_njit(inline="always")
def _limits_ok(t1, t2, lo1, hi1, lo2, hi2, brake):
    """:func:`splitsearch.dp.transitions.limits_ok`'s torque terms: MG1 within its limits, MG2 within
    its own unless braking (then the brake rule judged it), a brake that only brakes."""
    braking = brake < 0
    return (lo1 - TORQUE_TOL_NM <= t1 <= hi1 + TORQUE_TOL_NM and (t2 >= lo2 - TORQUE_TOL_NM or braking)
            and (t2 <= hi2 + TORQUE_TOL_NM or braking) and brake <= TORQUE_TOL_NM)


@_njit(inline="always")
def _engine_off(h, G, grid, acc, tout, l10, l11, l12, l13, mg2_given, lo2, hi2, lo1, hi1):
    """Engine-off option ``h`` (the locked model's output row ``l1*``; the MG limits at the brake rule's
    speeds): (usable, T_MG1, T_MG2, T_brake), as ``estimate_options.off_given_mg1`` (h < G),
    ``off_given_mg2`` (G <= h < 2G) and ``off_brake_only`` (h = 2G)."""
    if h < G:  # MG1 given, MG2 from the output row (StepModel.mg2_with_brake: held at either limit while decelerating)
        if l13 == 0.0:
            return False, 0.0, 0.0, 0.0  # engine held: MG2 does not reach the output
        t1 = grid[h]
        t2 = (acc - l10 * 0.0 - l11 * tout - l12 * t1) / l13
        if acc < 0 and (t2 < lo2 or t2 > hi2):
            t2 = lo2 if t2 < lo2 else hi2
            return True, t1, t2, (acc - l10 * 0.0 - l11 * tout - l12 * t1 - l13 * t2) / l11
        return True, t1, t2, 0.0
    if h < 2 * G:  # MG2 given within its limits, MG1 from the output row (StepModel.mg1_with_brake)
        t2 = grid[h - G]
        if not (mg2_given and lo2 - TORQUE_TOL_NM <= t2 <= hi2 + TORQUE_TOL_NM):
            return False, 0.0, 0.0, 0.0
        t1 = (acc - l10 * 0.0 - l11 * tout - l13 * t2) / l12
        if acc < 0 and (t1 < lo1 or t1 > hi1):
            t1 = lo1 if t1 < lo1 else hi1
            return True, t1, t2, (acc - l10 * 0.0 - l11 * tout - l12 * t1 - l13 * t2) / l11
        return True, t1, t2, 0.0
    if not acc < 0:  # the brake alone, decelerating only
        return False, 0.0, 0.0, 0.0
    return True, 0.0, 0.0, (acc - l11 * tout) / l11


@_njit(error_model="numpy")
def option_kernel(out, M, M_locked, N, engine_speed, engine_torque, fuel_g, mg1_off_torque, engine_off,
                  mg1_axes, mg1_eff, mg1_curves, mg2_axes, mg2_eff, mg2_curves, mirrored, mg_max_speed, battery, accessory_w,
                  fuel_out, current_out, feasible_out):
    """Fill (pair, option) rows of ``fuel_out`` (+inf infeasible), ``current_out`` (0 infeasible) and
    ``feasible_out`` for every mode: per mode E × H engine-on options, then (``engine_off``) G with
    MG1's torque given, G with MG2's given and the brake alone (as ``estimate_options.engine_off_options``). ``out``: (U, 4) output start/end speed, acceleration, external
    torque; ``M``/``M_locked``: (modes, 2, 4) rows 0-1 of Eq. 3.4; ``N``: (modes, 2, 2) of Eq. 4.8;
    ``*_axes``: (speed axis, torque axis) and ``*_curves``: (motor, generator) limit curves;
    ``battery``: p_lo, p_hi, V_oc, R_dis, R_chg at the start SOC."""
    U = out.shape[0]
    E, H = engine_torque.shape
    G = mg1_off_torque.size if engine_off else 0
    per_mode = E * H + (2 * G + 1 if engine_off else 0)
    a1, t1ax = mg1_axes[0], mg1_axes[1]
    a2, t2ax = mg2_axes[0], mg2_axes[1]
    ia1, it1, ia2, it2 = inverse_step(a1), inverse_step(t1ax), inverse_step(a2), inverse_step(t2ax)
    for u in range(U):
        w0, w1, acc, tout = out[u, 0], out[u, 1], out[u, 2], out[u, 3]
        mid = 0.5 * (w0 + w1)
        for m in range(M.shape[0]):
            base = m * per_mode
            n00, n01, n10, n11 = N[m, 0, 0], N[m, 0, 1], N[m, 1, 0], N[m, 1, 1]
            r00, r01, r02, r03 = M[m, 0, 0], M[m, 0, 1], M[m, 0, 2], M[m, 0, 3]
            r10, r11, r12, r13 = M[m, 1, 0], M[m, 1, 1], M[m, 1, 2], M[m, 1, 3]
            l10, l11, l12, l13 = M_locked[m, 1, 0], M_locked[m, 1, 1], M_locked[m, 1, 2], M_locked[m, 1, 3]
            det = r02 * r13 - r03 * r12
            det_b = r02 * r11 - r01 * r12
            mg2_given = abs(l12) > 1e-12 * abs(l13)  # engine held: MG1 can move the output (else no option gives MG2's torque)
            slope1, slope2 = ((-r01) * r13 - r03 * (-r11)) / det, (r02 * (-r11) - r12 * (-r01)) / det  # the MG torques per N·m of brake
            for e in range(E + (1 if engine_off else 0)):
                on = e < E
                w = engine_speed[e] if on else 0.0
                s1a, s1b = n00 * w + n01 * w0, n00 * w + n01 * w1
                s2a, s2b = n10 * w + n11 * w0, n10 * w + n11 * w1
                m1, m2 = 0.5 * (s1a + s1b), 0.5 * (s2a + s2b)
                if max(abs(s1a), abs(s1b)) > mg_max_speed[0] or max(abs(s2a), abs(s2b)) > mg_max_speed[1]:
                    continue  # every option at this engine speed breaks an MG speed limit (fuel stays +inf)
                lo1, hi1 = _torque_limits(m1, a1, mg1_curves[0], mg1_curves[1], mirrored[0], ia1)
                lo2, hi2 = _torque_limits(m2, a2, mg2_curves[0], mg2_curves[1], mirrored[1], ia2)
                c1, c2 = _speed_cell(m1, a1, mirrored[0], ia1), _speed_cell(m2, a2, mirrored[1], ia2)
                hint1, hint2 = t1ax.size // 2, t2ax.size // 2
                # the brake rule's limits (StepModel._brake_rule_limits, _more_brake): at the start engine speed and mid output speed
                regen, top2 = _torque_limits(n10 * w + n11 * mid, a2, mg2_curves[0], mg2_curves[1], mirrored[1], ia2)
                blo1, bhi1 = _torque_limits(n00 * w + n01 * mid, a1, mg1_curves[0], mg1_curves[1], mirrored[0], ia1)
                for h in range(H if on else 2 * G + 1):
                    if on:
                        te = engine_torque[e, h]
                        r0 = 0.0 - r00 * te - r01 * tout
                        r1 = acc - r10 * te - r11 * tout
                        t1 = (r0 * r13 - r03 * r1) / det
                        t2 = (r02 * r1 - r12 * r0) / det
                        brake = 0.0
                        if t2 < regen and acc < 0:
                            if det_b == 0.0:
                                continue  # MG1 and the brake cannot share the rest: MG2 beyond its limit, infeasible
                            t2 = regen
                            r0b, r1b = r0 - r03 * t2, r1 - r13 * t2
                            t1 = (r0b * r11 - r01 * r1b) / det_b
                            brake = (r02 * r1b - r12 * r0b) / det_b
                        if acc < 0 and _needs_more_brake(t1, t2, blo1, bhi1, regen, top2, brake):
                            # StepModel._more_brake: the least braking that brings both MGs within their limits
                            b = _least_brake((r0 * r13 - r03 * r1) / det, (r02 * r1 - r12 * r0) / det, slope1, slope2, blo1, bhi1, regen, top2)
                            if np.isfinite(b):
                                r0b, r1b = r0 - r01 * b, r1 - r11 * b
                                t1 = (r0b * r13 - r03 * r1b) / det
                                t2 = (r02 * r1b - r12 * r0b) / det
                                brake = b
                        j = base + e * H + h
                    else:
                        usable, t1, t2, brake = _engine_off(h, G, mg1_off_torque, acc, tout, l10, l11, l12, l13, mg2_given, regen, top2, blo1, bhi1)
                        if not usable:
                            continue
                        j = base + E * H + h
                    if not _limits_ok(t1, t2, lo1, hi1, lo2, hi2, brake):
                        continue
                    p1, hint1 = _electrical(m1, t1, c1, t1ax, mg1_eff, hint1, it1)
                    p2, hint2 = _electrical(m2, t2, c2, t2ax, mg2_eff, hint2, it2)
                    p = (p1 + p2) + accessory_w
                    ok, current = _battery(p, battery)
                    if ok:
                        feasible_out[u, j] = True
                        fuel_out[u, j] = fuel_g[e, h] if on else 0.0
                        current_out[u, j] = current
