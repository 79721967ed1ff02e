"""The DP's SOC-dependent inner loop, compiled with numba (the one compiled kernel of the package).

For one step, every mechanically feasible transition (rows, from :func:`splitsearch.ddp.stage_transitions`)
is combined with every current SOC (columns): the battery gives the next SOC (Eqs. 2.12-2.13, the
physical root of the quadratic), the battery power limits and the SOC grid bounds make the pair
infeasible, and the cost-to-go J_{k+1} is interpolated bilinearly at (next engine speed, next SOC).
The least ``fuel + J_{k+1}`` per (source state, SOC) is kept, ties to the first row (Eq. 5.8).

Why compiled: with numpy this is ~45 whole-array passes over (rows × SOC) temporaries per step, and
it was two thirds of the solve time (13.6 ms per step on the HMMWV two-mode at the Table 5.2 grid,
25.5 s for FTP75 against the 20 s goal). Fused, each (row, SOC) pair is visited once, and pairs whose
battery power is out of limits stop early. ``benchmarks/ddp_ftp75.py`` gives the figures; the
nested-loop twin in ``tests/unit/test_ddp.py`` is the reference it must match.

Arithmetic is written once, in the scalar helpers :func:`next_soc` and :func:`cost_to_go_at`, and
used by every array function here, so the backward pass, the forward pass and the rule-based
trajectory evaluate exactly the same expressions.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# battery columns (rows of the (5, S) array from :func:`battery_columns`)
VOC, R_DIS, R_CHG, P_LO, P_HI = range(5)
POWER_TOL_W = 1e-9
SOC_TOL = 1e-12


def battery_columns(battery, soc) -> np.ndarray:
    """(5, S): open-circuit voltage, discharge and charge resistance, min and max power at each SOC."""
    soc = np.atleast_1d(np.asarray(soc, dtype=float))
    p_lo, p_hi = battery.power_limits(soc)
    return np.ascontiguousarray(np.vstack([
        battery.voc(soc), np.interp(soc, battery.soc, battery.r_dis_ohm), np.interp(soc, battery.soc, battery.r_chg_ohm),
        np.broadcast_to(p_lo, soc.shape), np.broadcast_to(p_hi, soc.shape),
    ]).astype(float))


@njit(cache=True, inline="always")
def next_soc(power_w, soc, cols, j, dt_per_capacity, soc_lo, soc_hi):
    """(next SOC, feasible) for battery power ``power_w`` (W, > 0 discharging) from SOC ``soc``
    (column ``j`` of ``cols``): I = (V_oc − sqrt(V_oc² − 4PR)) / 2R (Eq. 2.13), SOC' = SOC − I·Δt/Q
    (Eq. 2.12); infeasible outside the power limits or outside [soc_lo, soc_hi]."""
    if power_w < cols[P_LO, j] - POWER_TOL_W or power_w > cols[P_HI, j] + POWER_TOL_W:
        return soc, False
    voc = cols[VOC, j]
    r = cols[R_DIS, j] if power_w >= 0.0 else cols[R_CHG, j]
    disc = voc * voc - 4.0 * power_w * r
    if disc < 0.0:
        disc = 0.0
    nxt = soc - (voc - math.sqrt(disc)) / (2.0 * r) * dt_per_capacity
    if nxt < soc_lo - SOC_TOL or nxt > soc_hi + SOC_TOL:
        return nxt, False
    return nxt, True


@njit(cache=True, inline="always")
def cost_to_go_at(J_next, i0, i1, f, soc_next, soc0, dsoc, n_soc):
    """J_{k+1} linearly interpolated between rows ``i0`` and ``i1`` (weight ``f`` on ``i1``) and
    between the two SOC grid points around ``soc_next`` (clamped to the grid)."""
    b = (soc_next - soc0) / dsoc
    if b < 0.0:
        b = 0.0
    elif b > n_soc - 1.0:
        b = n_soc - 1.0
    j0 = int(math.floor(b))
    if j0 > n_soc - 2:
        j0 = n_soc - 2
    h = b - j0
    lo = (1.0 - f) * J_next[i0, j0] + f * J_next[i1, j0]
    hi = (1.0 - f) * J_next[i0, j0 + 1] + f * J_next[i1, j0 + 1]
    return (1.0 - h) * lo + h * hi


@njit(cache=True)
def best_transitions(src, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity, soc_grid, J_next, n_states,
                     feasible_below, big):
    """Per (source state, current SOC): the least fuel + J_{k+1} over the rows, the first row that
    attains it (−1 where none is feasible, cost ``big``) and its next SOC.

    ``soc`` are the current SOC values (the grid in the backward pass, the actual SOC in the
    forward pass); ``cols`` their battery columns; ``soc_grid`` the grid J_{k+1} lives on.
    """
    n_rows, n_soc = src.shape[0], soc.shape[0]
    best_cost = np.full((n_states, n_soc), big)
    best_row = np.full((n_states, n_soc), -1, dtype=np.int64)
    best_next = np.zeros((n_states, n_soc))
    soc_lo, soc_hi = soc_grid[0], soc_grid[-1]
    soc0, dsoc, n_grid = soc_grid[0], soc_grid[1] - soc_grid[0], soc_grid.shape[0]
    for r in range(n_rows):
        s = src[r]
        for j in range(n_soc):
            nxt, ok = next_soc(power_w[r], soc[j], cols, j, dt_per_capacity, soc_lo, soc_hi)
            if not ok:
                continue
            c = fuel_g[r] + cost_to_go_at(J_next, i0[r], i1[r], f[r], nxt, soc0, dsoc, n_grid)
            if c < feasible_below and c < best_cost[s, j]:
                best_cost[s, j] = c
                best_row[s, j] = r
                best_next[s, j] = nxt
    return best_cost, best_row, best_next


@njit(cache=True)
def soc_steps(power_w, soc, cols, dt_per_capacity, soc_lo, soc_hi):
    """Next SOC and feasibility (rows × SOC) of :func:`next_soc` for every power and SOC."""
    n_rows, n_soc = power_w.shape[0], soc.shape[0]
    out = np.empty((n_rows, n_soc))
    ok = np.empty((n_rows, n_soc), dtype=np.bool_)
    for r in range(n_rows):
        for j in range(n_soc):
            out[r, j], ok[r, j] = next_soc(power_w[r], soc[j], cols, j, dt_per_capacity, soc_lo, soc_hi)
    return out, ok


@njit(cache=True)
def cost_to_go_rows(J_next, i0, i1, f, soc_next, soc_grid):
    """:func:`cost_to_go_at` for each row at its own next SOC."""
    n = i0.shape[0]
    out = np.empty(n)
    for r in range(n):
        out[r] = cost_to_go_at(J_next, i0[r], i1[r], f[r], soc_next[r], soc_grid[0], soc_grid[1] - soc_grid[0], soc_grid.shape[0])
    return out
