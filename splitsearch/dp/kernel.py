"""The DP's SOC-dependent inner loop, compiled with numba: the unpruned kernel (every pair; the
reference of the backward pass's pruned one, :mod:`splitsearch.dp.prune`, and the forward pass's).

For one step, every mechanically feasible transition (rows, from :func:`splitsearch.dp.transitions.stage_transitions`)
is combined with every current SOC (columns): the battery gives the next SOC (Eqs. 2.12-2.13, the
physical root of the quadratic) and its power limits make the pair infeasible; the cost-to-go
J_{k+1} and the level-set violation V_{k+1} (see :class:`splitsearch.dp.backward.Backward`) are interpolated
bilinearly at (next engine speed, next SOC). The least ``fuel + J_{k+1}`` over the feasible pairs is
kept per (source state, SOC), ties to the first row (Eq. 5.8), with the least violation (ties to
the first row too, so that the pruned kernel, which takes rows in another order, can match it).

Why compiled: with numpy this is ~45 whole-array passes over (rows × SOC) temporaries per step, and
it was two thirds of the solve time (13.6 ms per step on the HMMWV two-mode at the Table 5.2 grid,
25.5 s for FTP75 against the 20 s goal). Fused, each (row, SOC) pair is visited once, and pairs whose
battery power is out of limits stop early: 10.0 s for the same solve. In the backward pass the
interior SOCs of a row whose SOC change stays under one grid cell are a branch-free loop that
compiles to vector instructions (:func:`_interior_row`): 16.6 → 4.6 ns per (row, SOC) pair,
bit-identical. ``benchmarks/ddp_ftp75.py``
gives the figures; the nested-loop twins in ``tests/unit/test_ddp.py`` are the reference.

Arithmetic is written once, in the scalar helpers :func:`next_soc`, :func:`soc_violation`,
:func:`soc_cell` and :func:`cell_interp`, and used by every array function here, so the backward pass, the forward pass
and the rule-based trajectory evaluate exactly the same expressions.
"""

from __future__ import annotations

import math

import numpy as np

from splitsearch.jit import njit_cached

# battery columns (rows of the (5, S) array from :func:`battery_columns`)
VOC, R_DIS, R_CHG, P_LO, P_HI = range(5)
POWER_TOL_W = 1e-9
FEASIBLE_TOL = 1e-12  # a violation (SOC units) up to this counts as feasible


_njit = njit_cached


def battery_columns(battery, soc) -> np.ndarray:
    """(5, S): open-circuit voltage, discharge and charge resistance, min and max power at each SOC."""
    soc = np.atleast_1d(np.asarray(soc, dtype=float))
    p_lo, p_hi = battery.power_limits(soc)
    return np.ascontiguousarray(np.vstack([
        battery.voc(soc), np.interp(soc, battery.soc, battery.r_dis_ohm), np.interp(soc, battery.soc, battery.r_chg_ohm),
        np.broadcast_to(p_lo, soc.shape), np.broadcast_to(p_hi, soc.shape),
    ]).astype(float))


@_njit(inline="always")
def battery_current_a(power_w, voc, r):
    """Battery current (A) of Eq. (2.13): I = (V_oc − sqrt(V_oc² − 4PR)) / 2R, the physical root
    (the discriminant clamped at 0)."""
    disc = voc * voc - 4.0 * power_w * r
    if disc < 0.0:
        disc = 0.0
    return (voc - math.sqrt(disc)) / (2.0 * r)


@_njit(inline="always")
def next_soc(power_w, soc, cols, j, dt_per_capacity):
    """(next SOC, power feasible) for battery power ``power_w`` (W, > 0 discharging) from SOC ``soc``
    (column ``j`` of ``cols``): I = (V_oc − sqrt(V_oc² − 4PR)) / 2R (Eq. 2.13), SOC' = SOC − I·Δt/Q
    (Eq. 2.12); infeasible outside the battery's power limits at this SOC."""
    if power_w < cols[P_LO, j] - POWER_TOL_W or power_w > cols[P_HI, j] + POWER_TOL_W:
        return soc, False
    r = cols[R_DIS, j] if power_w >= 0.0 else cols[R_CHG, j]
    return soc - battery_current_a(power_w, cols[VOC, j], r) * dt_per_capacity, True


@_njit(inline="always")
def soc_violation(soc_next, soc_lo, soc_hi):
    """How far a next SOC lies outside [soc_lo, soc_hi] (≤ 0 inside): the state constraint of Eq. (5.12)."""
    return max(soc_next - soc_hi, soc_lo - soc_next)


@_njit(inline="always")
def soc_cell(soc_next, soc0, inv_dsoc, n_soc):
    """The SOC grid cell (lower index j0, weight h on j0 + 1) holding ``soc_next``, clamped to the grid."""
    b = (soc_next - soc0) * inv_dsoc
    if b < 0.0:
        b = 0.0
    elif b > n_soc - 1.0:
        b = n_soc - 1.0
    j0 = int(b)  # b ≥ 0: truncation is the floor
    if j0 > n_soc - 2:
        j0 = n_soc - 2
    return j0, b - j0


@_njit(inline="always")
def cell_interp(table, i0, i1, f, j0, h):
    """``table`` (J_{k+1} or the violation V_{k+1}) linearly interpolated between rows ``i0`` and
    ``i1`` (weight ``f`` on ``i1``) and between SOC grid points ``j0`` and ``j0 + 1`` (weight ``h``)."""
    if f == 0.0:  # on a grid speed (the engine-off row, or mg1_control next_speed): the same value, fewer loads
        return (1.0 - h) * table[i0, j0] + h * table[i0, j0 + 1]
    lo = (1.0 - f) * table[i0, j0] + f * table[i1, j0]
    hi = (1.0 - f) * table[i0, j0 + 1] + f * table[i1, j0 + 1]
    return (1.0 - h) * lo + h * hi


@_njit(inline="always")
def _pair_value(nxt, a0, a1, w, soc_grid, inv_dsoc, J_next, V_next):
    """One (transition, SOC) pair of :func:`best_transitions` at its next SOC ``nxt``: its violation
    max(SOC violation, V_{k+1}) and its cost fuel-free part J_{k+1}, both interpolated at the next
    state. A value function, no stores: numba keeps a function that writes several arrays it is
    given from being cheap inside a loop (reference counting on every call: ~100 ns per pair
    instead of ~10 ns), so the callers keep the least (:func:`_keep`)."""
    j0, h = soc_cell(nxt, soc_grid[0], inv_dsoc, soc_grid.shape[0])
    v = max(soc_violation(nxt, soc_grid[0], soc_grid[-1]), cell_interp(V_next, a0, a1, w, j0, h))
    return v, cell_interp(J_next, a0, a1, w, j0, h)


@_njit(inline="always")
def _improves(v, c, r, lv, lvr, bc, br):
    """Whether a pair of violation ``v``, cost ``c`` and row ``r`` changes what :func:`_keep` keeps
    (so that the callers store only then)."""
    return v < lv or (v == lv and r < lvr) or (v <= FEASIBLE_TOL and (c < bc or (c == bc and r < br)))


@_njit(inline="always")
def _keep(v, c, r, nxt, lv, lvc, lvr, bc, br, bn):
    """The (least violation, its cost, its row, best cost, its row, its next SOC) of a (state, SOC)
    after one more pair of violation ``v``, cost ``c`` and row ``r``: the least violation and the
    cheapest feasible pair, ties to the lower row. Rows taken in ascending order give the first
    row of a tie; taken in any order (the pruned kernel, :mod:`splitsearch.dp.prune`) the same."""
    if v < lv or (v == lv and r < lvr):
        lv, lvc, lvr = v, c, r
    if v <= FEASIBLE_TOL and (c < bc or (c == bc and r < br)):
        bc, br, bn = c, r, nxt
    return lv, lvc, lvr, bc, br, bn


@_njit(inline="always")
def narrow_power_band(cols, soc_grid, dt_per_capacity):
    """Battery powers (lo, hi) whose SOC change in one step is under one SOC cell at every interior
    grid SOC (I* = 0.999 ΔSOC_grid / (Δt/Q), P = V_oc I* − I*² R on either side): for them the next
    SOC of grid point j lies between grid points j − 1 and j + 1."""
    i_star = 0.999 * (soc_grid[1] - soc_grid[0]) / dt_per_capacity
    lo, hi = -np.inf, np.inf
    for j in range(1, soc_grid.shape[0] - 1):
        hi = min(hi, cols[VOC, j] * i_star - i_star * i_star * cols[R_DIS, j])
        lo = max(lo, -(cols[VOC, j] * i_star + i_star * i_star * cols[R_CHG, j]))
    return lo, hi


@_njit(inline="always")
def _interior_row(r, p, fuel, J0, J1, V0, V1, w, soc, cols, dt_per_capacity, soc_grid, inv_dsoc, bc, br, bn, lv, lvc, lvr, j_lo, j_hi):
    """:func:`_pair_value` for one transition of narrow battery power (:func:`narrow_power_band`) at
    every interior grid SOC, written branch-free so that it compiles to vector instructions: the
    next SOC's cell is j − 1 or j, so J and V are read at j − 1, j, j + 1 and selected. The
    arithmetic is that of :func:`next_soc`, :func:`soc_cell` and :func:`cell_interp` term by term,
    so the results are bit-identical (``tests/unit/test_ddp_kernel.py``)."""
    rr = cols[R_DIS] if p >= 0.0 else cols[R_CHG]
    voc_a, plo, phi = cols[VOC], cols[P_LO], cols[P_HI]
    soc0, soc_lo, soc_hi = soc_grid[0], soc_grid[0], soc_grid[-1]
    wf = 1.0 - w
    for j in range(max(j_lo, 1), min(j_hi, soc.shape[0] - 1)):
        voc, rj = voc_a[j], rr[j]
        disc = voc * voc - 4.0 * p * rj
        disc = disc if disc >= 0.0 else 0.0
        nxt = soc[j] - (voc - math.sqrt(disc)) / (2.0 * rj) * dt_per_capacity
        ok = (p >= plo[j] - POWER_TOL_W) & (p <= phi[j] + POWER_TOL_W)
        b = (nxt - soc0) * inv_dsoc
        up = b >= j
        h = b - (j if up else j - 1)
        ja, jb, jc = wf * J0[j - 1] + w * J1[j - 1], wf * J0[j] + w * J1[j], wf * J0[j + 1] + w * J1[j + 1]
        va, vb, vc = wf * V0[j - 1] + w * V1[j - 1], wf * V0[j] + w * V1[j], wf * V0[j + 1] + w * V1[j + 1]
        vi = (1.0 - h) * (vb if up else va) + h * (vc if up else vb)
        sa, sb = nxt - soc_hi, soc_lo - nxt
        sv = sb if sb > sa else sa
        v = vi if vi > sv else sv
        c = fuel + ((1.0 - h) * (jb if up else ja) + h * (jc if up else jb))
        better_v = ok & ((v < lv[j]) | ((v == lv[j]) & (r < lvr[j])))
        lvc[j] = c if better_v else lvc[j]
        lv[j] = v if better_v else lv[j]
        lvr[j] = r if better_v else lvr[j]
        take = ok & (v <= FEASIBLE_TOL) & ((c < bc[j]) | ((c == bc[j]) & (r < br[j])))
        bc[j] = c if take else bc[j]
        br[j] = r if take else br[j]
        bn[j] = nxt if take else bn[j]


@_njit(inline="always")
def _whole_row(r, src, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity, soc_grid, inv_dsoc, J_next, V_next,
               p_lo, p_hi, best_cost, best_row, best_next, least_v, least_v_cost, least_v_row):
    """Transition ``r`` at every current SOC for :func:`best_transitions`: the
    vectorised :func:`_interior_row` where its battery power is narrow, :func:`_pair_value` elsewhere."""
    n_soc = soc.shape[0]
    s, a0, a1, w, p, fuel = src[r], i0[r], i1[r], f[r], power_w[r], fuel_g[r]
    fast = p_lo < p < p_hi
    if fast:
        _interior_row(r, p, fuel, J_next[a0], J_next[a1], V_next[a0], V_next[a1], w, soc, cols, dt_per_capacity, soc_grid,
                      inv_dsoc, best_cost[s], best_row[s], best_next[s], least_v[s], least_v_cost[s], least_v_row[s], 0, n_soc)
    for j in range(n_soc):
        if fast and 0 < j < n_soc - 1:
            continue
        nxt, ok = next_soc(p, soc[j], cols, j, dt_per_capacity)
        if ok:
            v, c = _pair_value(nxt, a0, a1, w, soc_grid, inv_dsoc, J_next, V_next)
            c += fuel
            if _improves(v, c, r, least_v[s, j], least_v_row[s, j], best_cost[s, j], best_row[s, j]):
                least_v[s, j], least_v_cost[s, j], least_v_row[s, j], best_cost[s, j], best_row[s, j], best_next[s, j] = _keep(
                    v, c, r, nxt, least_v[s, j], least_v_cost[s, j], least_v_row[s, j], best_cost[s, j], best_row[s, j], best_next[s, j])


@_njit()
def empty_kept(n_states, n_soc, n_rows, dead_cost):
    """What a step keeps per (state, SOC) before any pair: (least violation, its cost, its row, best
    cost, its row, its next SOC) — none yet (inf; ``dead_cost``; past the last row; inf; −1; 0)."""
    return (np.full((n_states, n_soc), np.inf), np.full((n_states, n_soc), dead_cost), np.full((n_states, n_soc), n_rows, dtype=np.int64),
            np.full((n_states, n_soc), np.inf), np.full((n_states, n_soc), -1, dtype=np.int64), np.zeros((n_states, n_soc)))


@_njit()
def finish_step(best_cost, best_row, least_v, least_v_cost, dead_violation, violation_cost):
    """The outputs of :func:`best_transitions` from what it kept: where no transition is feasible
    the least-violating one's cost plus ``violation_cost`` per unit violation, ``dead_violation``
    where none exists, and a least violation in (0, FEASIBLE_TOL] recorded as 0 (in place)."""
    n_states, n_soc = best_cost.shape
    for s in range(n_states):
        for j in range(n_soc):
            if best_row[s, j] < 0:
                best_cost[s, j] = least_v_cost[s, j]
                if least_v[s, j] < np.inf:
                    best_cost[s, j] += violation_cost * least_v[s, j]
            if least_v[s, j] == np.inf:
                least_v[s, j] = dead_violation
            elif 0.0 < least_v[s, j] <= FEASIBLE_TOL:
                least_v[s, j] = 0.0  # feasible by the tolerance: recorded as on the boundary, not as rounding noise


@_njit(error_model="numpy")
def best_transitions(src, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity, soc_grid, J_next, V_next, n_states,
                     dead_cost, dead_violation, violation_cost, vector=True):
    """One step of the DP (Eq. 5.8) with a level-set feasibility test, for every (source state, SOC).

    A transition is feasible where its next SOC is within the grid's range and the interpolated
    violation V_{k+1} at its next state is ≤ 0 (``FEASIBLE_TOL``). Returns, per (state, SOC):

    * the least fuel + J_{k+1} over the feasible transitions, else the cost of the least-violating
      one plus ``violation_cost`` per unit of its violation (a finite extension of J that rises
      away from the feasible set, so that interpolating J across the boundary never makes the
      boundary look cheap); ``dead_cost`` where no transition exists;
    * the row that attains it among the feasible (−1: none; ties to the first row);
    * its next SOC;
    * V_k = the least violation max(SOC violation, V_{k+1}) over the transitions (``dead_violation``
      where none exists); the state is feasible where V_k ≤ ``FEASIBLE_TOL``, and a least violation
      in (0, ``FEASIBLE_TOL``] (interpolation rounding at the boundary) is recorded as 0, so that a
      state inside the feasible set has V = 0 exactly (with the penalty terminal, V ≥ 0 everywhere).

    ``soc`` are the current SOC values (the grid in the backward pass, the actual SOC in the
    forward pass); ``cols`` their battery columns; ``soc_grid`` the grid J and V live on. In the
    backward pass, a transition whose battery power moves the SOC by less than a grid cell
    (almost all) takes the vectorised :func:`_interior_row` at the interior SOCs (4x faster on the
    HMMWV, bit-identical); every other pair goes through :func:`_pair_value` (``vector=False``: all
    of them, the twin the tests compare against). This is the unpruned kernel; the backward pass
    runs :func:`splitsearch.dp.prune.grouped_step`, which leaves out the pairs that provably change
    no output and must match this bit for bit.
    """
    n_rows, n_soc = src.shape[0], soc.shape[0]
    least_v, least_v_cost, least_v_row, best_cost, best_row, best_next = empty_kept(n_states, n_soc, n_rows, dead_cost)
    inv_dsoc = 1.0 / (soc_grid[1] - soc_grid[0])
    on_grid = vector and n_soc == soc_grid.shape[0] and n_soc >= 3
    for j in range(n_soc):
        if on_grid and soc[j] != soc_grid[j]:
            on_grid = False
    p_lo, p_hi = narrow_power_band(cols, soc_grid, dt_per_capacity) if on_grid else (np.inf, -np.inf)
    for r in range(n_rows):
        _whole_row(r, src, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity, soc_grid, inv_dsoc, J_next, V_next,
                   p_lo, p_hi, best_cost, best_row, best_next, least_v, least_v_cost, least_v_row)
    finish_step(best_cost, best_row, least_v, least_v_cost, dead_violation, violation_cost)
    return best_cost, best_row, best_next, least_v


@_njit()
def soc_steps(power_w, soc, cols, dt_per_capacity):
    """Next SOC and battery-power feasibility (rows × SOC) of :func:`next_soc` for every power and SOC."""
    n_rows, n_soc = power_w.shape[0], soc.shape[0]
    out = np.empty((n_rows, n_soc))
    ok = np.empty((n_rows, n_soc), dtype=np.bool_)
    for r in range(n_rows):
        for j in range(n_soc):
            out[r, j], ok[r, j] = next_soc(power_w[r], soc[j], cols, j, dt_per_capacity)
    return out, ok


@_njit()
def violation_rows(V_next, i0, i1, f, soc_next, soc_grid):
    """max(SOC violation, interpolated V_{k+1}) for each row at its own next SOC (≤ ``FEASIBLE_TOL``: feasible)."""
    n = i0.shape[0]
    out = np.empty(n)
    inv_dsoc = 1.0 / (soc_grid[1] - soc_grid[0])
    for r in range(n):
        j0, h = soc_cell(soc_next[r], soc_grid[0], inv_dsoc, soc_grid.shape[0])
        out[r] = max(soc_violation(soc_next[r], soc_grid[0], soc_grid[-1]), cell_interp(V_next, i0[r], i1[r], f[r], j0, h))
    return out
