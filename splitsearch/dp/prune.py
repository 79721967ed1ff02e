"""Exact pruning for the DP kernel: which (transition, SOC) pairs can change a result.

Under ``mg1_control = next_speed`` every transition lands on a grid engine speed (or the off state),
so from grid SOC j its cost is exactly linear in how far its battery moves the SOC:
``fuel + J_d[j] − u·D_d[j]`` (Eqs. 2.12-2.13 and the linear interpolation of J_{k+1}; u: the SOC
shift in grid cells, D_d[j] the cost difference to the neighbour the SOC moves towards). Over the
SOC grid u only varies with the battery's open-circuit voltage and resistance, between bounds
found at the corners of their range (:func:`shift_bounds`), so a lower bound on the cost needs no
square root per pair. The rows are grouped by (source state, destination row, battery side)
(:func:`prune_groups`, once per evaluated step); a group's least lower bound is concave in D, which
gives a two-operation bound per group and SOC, and an exact upper bound per (state, SOC) comes
from evaluating the most promising groups (:func:`grouped_step`). A group whose lower bound is
above the upper bound at a SOC — and which can neither be less violating than a known violation
(the level-set V of :class:`splitsearch.dp.backward.Backward`) — can change no output there:
skipping it leaves the kernel's results bit-identical (``tests/unit/test_ddp.py``), while on the
HMMWV two-mode at the Table 5.2 grid about 95 % of the pairs are skipped at a typical step
(``benchmarks/ddp_ftp75.py``).
"""

from __future__ import annotations

import math

import numpy as np

from splitsearch.dp.kernel import (
    FEASIBLE_TOL, P_HI, P_LO, POWER_TOL_W, R_CHG, R_DIS, VOC, _njit, _pair_value, _whole_row, battery_current_a, empty_kept, finish_step, narrow_power_band,
    next_soc,
)

BLOCK = 16  # SOC points per block of the chord bound
MARGIN = 1e-9  # relative rounding margin of the lower bound


@_njit(inline="always")
def _corners(cols):
    """The (V_oc, R) range over the SOC grid: v_min, v_max, R_dis min and max, R_chg min and max."""
    return cols[VOC].min(), cols[VOC].max(), cols[R_DIS].min(), cols[R_DIS].max(), cols[R_CHG].min(), cols[R_CHG].max()


@_njit(inline="always")
def _shift_bound(p, corners, scale):
    """(lo, hi) of :func:`shift_bounds` for one battery power ``p``."""
    v_min, v_max, rd_min, rd_max, rc_min, rc_max = corners
    if p >= 0.0:
        a, b = battery_current_a(p, v_max, rd_min) * scale, battery_current_a(p, v_min, rd_max) * scale
    else:
        a, b = battery_current_a(p, v_min, rc_min) * scale, battery_current_a(p, v_max, rc_max) * scale
    widen = 1e-9 * (abs(a) + abs(b)) + 1e-12
    return a - widen, b + widen


@_njit()
def shift_bounds(power_w, cols, scale):
    """Bounds (lo, hi) per transition on u = (SOC_j − SOC'_j)/ΔSOC_grid over every grid SOC j. The
    current of Eq. (2.13), I = 2P / (V_oc + sqrt(V_oc² − 4PR)), is monotone in V_oc and in R on
    either side of P = 0, so its extremes over the SOCs are at the corners of the (V_oc, R) range.
    Widened by 1e-9 relative and 1e-12 absolute for rounding."""
    corners = _corners(cols)
    n = power_w.shape[0]
    lo, hi = np.empty(n), np.empty(n)
    for r in range(n):
        lo[r], hi[r] = _shift_bound(power_w[r], corners, scale)
    return lo, hi


@_njit()
def bound_tables(J_next, V_next):
    """Per destination row d and grid SOC j: the cost differences of the linear form (``d_dis = J[j] −
    J[j−1]``, 0 at j = 0, used when discharging; ``d_chg = J[j+1] − J[j]``, 0 at the top), J less its
    rounding margin (``j_low``), and the least V_{k+1} over the cells a next SOC within one cell can
    read (``v_low``): a lower bound on any such transition's violation."""
    n_rows, n = J_next.shape
    d_dis, d_chg = np.zeros((n_rows, n)), np.zeros((n_rows, n))
    j_low, v_low = np.empty((n_rows, n)), np.empty((n_rows, n))
    for d in range(n_rows):
        for j in range(n):
            if j > 0:
                d_dis[d, j] = J_next[d, j] - J_next[d, j - 1]
            if j < n - 1:
                d_chg[d, j] = J_next[d, j + 1] - J_next[d, j]
            j_low[d, j] = J_next[d, j] - MARGIN * (abs(J_next[d, j]) + abs(d_dis[d, j]) + abs(d_chg[d, j]) + 1.0)
            v = V_next[d, j]
            if j > 0:
                v = min(v, V_next[d, j - 1])
            if j < n - 1:
                v = min(v, V_next[d, j + 1])
            v_low[d, j] = v
    return d_dis, d_chg, j_low, v_low


# ---------------------------------------------------------------------------------------------
# grouped pruning: rows of one (source state, destination row, battery side) share J, V and the
# linear form's slope table, so a group's least lower bound at a SOC decides for all its rows


@_njit()
def prune_groups(src, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity, n_states, n_dest):
    """The rows the linear bound covers (a grid destination row, f ∈ {0, 1}, a battery power whose
    SOC change is under a cell: :func:`splitsearch.dp.kernel.narrow_power_band`) grouped by (source
    state, destination row, side: charging or not), groups in that order and each group's rows in
    row order, with what the bound needs stored group by group (read from contiguous memory). SOC-
    and J-independent: computed once per cached step.

    Returns (g_src, g_dest, g_side, g_start, rows, base, u_lo, u_hi, power, fuel, s_start, full):
    ``rows`` and the figures by position in the grouped order (``base`` = fuel less its rounding
    margin, u's bounds from :func:`shift_bounds`), s_start each state's first group, ``full`` the
    rows left to be evaluated at every SOC."""
    n_rows = src.shape[0]
    p_lo, p_hi = narrow_power_band(cols, soc, dt_per_capacity)
    corners, scale = _corners(cols), dt_per_capacity / (soc[1] - soc[0])
    n_keys = n_states * n_dest * 2
    count = np.zeros(n_keys + 1, np.int64)
    key = np.empty(n_rows, np.int64)
    full = np.zeros(n_rows, dtype=np.bool_)
    for r in range(n_rows):
        p = power_w[r]
        if (p_lo < p < p_hi) and (f[r] == 0.0 or f[r] == 1.0):
            d = i1[r] if f[r] == 1.0 else i0[r]
            key[r] = (src[r] * n_dest + d) * 2 + (1 if p < 0.0 else 0)
            count[key[r] + 1] += 1
        else:
            key[r] = -1
            full[r] = True
    n_groups = 0
    for k in range(n_keys):
        n_groups += count[k + 1] > 0
    g_src, g_dest, g_side = np.empty(n_groups, np.int64), np.empty(n_groups, np.int64), np.empty(n_groups, np.int64)
    g_start = np.zeros(n_groups + 1, np.int64)
    fill = np.empty(n_keys, np.int64)
    g = 0
    for k in range(n_keys):
        c = count[k + 1]
        if c > 0:
            g_side[g], sd = k % 2, k // 2
            g_src[g], g_dest[g] = sd // n_dest, sd % n_dest
            fill[k] = g_start[g]
            g_start[g + 1] = g_start[g] + c
            g += 1
    n_el = g_start[n_groups]
    rows = np.empty(n_el, np.int64)
    base, lo, hi, gp, gf = np.empty(n_el), np.empty(n_el), np.empty(n_el), np.empty(n_el), np.empty(n_el)
    for r in range(n_rows):  # the rows in group order (scattered), then their figures read in that order
        if key[r] >= 0:
            rows[fill[key[r]]] = r
            fill[key[r]] += 1
    for i in range(n_el):
        r = rows[i]
        p = power_w[r]
        lo[i], hi[i] = _shift_bound(p, corners, scale)
        base[i], gp[i], gf[i] = fuel_g[r] * (1.0 - MARGIN), p, fuel_g[r]
    s_start = np.zeros(n_states + 1, np.int64)
    for gg in range(n_groups):
        s_start[g_src[gg] + 1] += 1
    for s in range(n_states):
        s_start[s + 1] += s_start[s]
    return g_src, g_dest, g_side, g_start, rows, base, lo, hi, gp, gf, s_start, full


@_njit()
def _block_ranges(d_dis, d_chg):
    """D's least and greatest value per (side: 0 d_dis, 1 d_chg; destination row; block of SOCs)."""
    n_dest, n = d_dis.shape
    n_blocks = (n + BLOCK - 1) // BLOCK
    D_lo, D_hi = np.full((2, n_dest, n_blocks), np.inf), np.full((2, n_dest, n_blocks), -np.inf)
    for d in range(n_dest):
        for j in range(n):
            b = j // BLOCK
            D_lo[0, d, b], D_hi[0, d, b] = min(D_lo[0, d, b], d_dis[d, j]), max(D_hi[0, d, b], d_dis[d, j])
            D_lo[1, d, b], D_hi[1, d, b] = min(D_lo[1, d, b], d_chg[d, j]), max(D_hi[1, d, b], d_chg[d, j])
    return D_lo, D_hi


@_njit()
def _chord_bounds(g0, g1, groups, D_lo, D_hi, d_dis, d_chg, j_low, E, EX, EY):
    """E[g − g0, j]: a lower bound on the cost of every row of group g (of one state) at SOC j. A
    row's bound base + J_low − max(u_lo·D, u_hi·D) is concave in D, and so is the group's least,
    which over a block of SOCs is therefore at least the chord between its values at the ends of
    the block's D range."""
    g_src, g_dest, g_side, g_start, rows, base, u_lo, u_hi, gp, gf, s_start, full = groups
    n, n_blocks = E.shape[1], EX.shape[1]
    for g in range(g0, g1):
        d, side, Xg, Yg = g_dest[g], g_side[g], EX[g - g0], EY[g - g0]
        lo_b, hi_b = D_lo[side, d], D_hi[side, d]
        for b in range(n_blocks):
            Xg[b], Yg[b] = np.inf, np.inf
        for i in range(g_start[g], g_start[g + 1]):
            bi, li, hi = base[i], u_lo[i], u_hi[i]
            for b in range(n_blocks):
                x, y = lo_b[b], hi_b[b]
                ex, ey = bi - max(li * x, hi * x), bi - max(li * y, hi * y)
                Xg[b] = ex if ex < Xg[b] else Xg[b]
                Yg[b] = ey if ey < Yg[b] else Yg[b]
        Dd, Eg = (d_dis[d] if side == 0 else d_chg[d]), E[g - g0]
        for b in range(n_blocks):
            x, y = lo_b[b], hi_b[b]
            wide = y - x > 1e-12 * (abs(x) + abs(y))
            slope = (Yg[b] - Xg[b]) / (y - x) if wide else 0.0
            e0 = Xg[b] if wide else min(Xg[b], Yg[b])
            for j in range(b * BLOCK, min((b + 1) * BLOCK, n)):
                Eg[j] = e0 + slope * (Dd[j] - x) + j_low[d, j]


@_njit()
def _candidates(g0, g1, groups, E, v_low, cand):
    """Per SOC the groups (of one state) to evaluate first: on each side the one of least bound among
    those that can be feasible there (rows 0, 1 of ``cand``), and the one of least V_{k+1} in reach
    (row 2); −1 where there is none."""
    g_dest, g_side = groups[1], groups[2]
    n = E.shape[1]
    lb, vb = np.full((2, n), np.inf), np.full(n, np.inf)
    cand[:] = -1
    for g in range(g0, g1):
        d, side = g_dest[g], g_side[g]
        Eg, vl, lbs, cs = E[g - g0], v_low[d], lb[side], cand[side]
        for j in range(n):
            x = Eg[j] if vl[j] <= FEASIBLE_TOL else np.inf
            take = x < lbs[j]
            lbs[j] = x if take else lbs[j]
            cs[j] = g if take else cs[j]
            take_v = vl[j] < vb[j]
            vb[j] = vl[j] if take_v else vb[j]
            cand[2, j] = g if take_v else cand[2, j]


@_njit()
def _needed_items(g0, g1, groups, E, j_low, v_low, cand, ub, ub_v, items_g, items_j, items_w):
    """The (group, SOC) items of one state that can change a result, besides the candidates already
    evaluated: every group whose bound is within the upper bound ``ub``, or whose violation could
    be below the known least ``ub_v`` (the kernel records a least violation in (0, FEASIBLE_TOL] as
    0, so where a candidate is feasible only a pair below min(ub_v, 0) can change V; where none is,
    a tie changes the cost kept); and the least-V group where no candidate is feasible. ``items_w``:
    the bound W = ub − J_low a row's cost bound must be within to matter (inf: every row can, by
    its violation). Returns their number."""
    g_dest = groups[1]
    n = E.shape[1]
    n_items = 0
    thr = np.empty(n)
    for j in range(n):
        if ub_v[j] > FEASIBLE_TOL and cand[2, j] >= 0 and cand[2, j] != cand[0, j] and cand[2, j] != cand[1, j]:
            items_g[n_items], items_j[n_items], items_w[n_items] = cand[2, j], j, np.inf
            n_items += 1
        thr[j] = min(ub_v[j], 0.0) if ub_v[j] <= FEASIBLE_TOL else ub_v[j]
    need, by_v = np.empty(n, np.uint8), np.empty(n, np.uint8)
    for g in range(g0, g1):
        d = g_dest[g]
        Eg, vl = E[g - g0], v_low[d]
        any_need = np.uint8(0)
        for j in range(n):  # branch-free (vector instructions), then the few needed listed
            evaluated = (g == cand[0, j]) | (g == cand[1, j]) | ((g == cand[2, j]) & (ub_v[j] > FEASIBLE_TOL))
            cost = (vl[j] <= FEASIBLE_TOL) & (Eg[j] <= ub[j] + 1e-10 * (abs(ub[j]) + abs(Eg[j]) + 1.0))
            nv = (vl[j] < thr[j]) | ((vl[j] <= ub_v[j]) & (ub[j] == np.inf))
            need[j] = np.uint8(nv | cost) & np.uint8(not evaluated)
            by_v[j] = np.uint8(nv)
            any_need |= need[j]
        if any_need:
            for j in range(n):
                if need[j]:
                    items_g[n_items], items_j[n_items] = g, j
                    items_w[n_items] = np.inf if by_v[j] else ub[j] - j_low[d, j]
                    n_items += 1
    return n_items


@_njit(error_model="numpy")
def _evaluate_items(s, n_items, items_g, items_j, items_w, groups, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity, J_next, V_next,
                    d_dis, d_chg, kept, ub, ub_v, bound):
    """Every row of each (group, SOC) item of state ``s``, exactly; the group's first least violation
    and first cheapest feasible pair (rows ascend within a group) merged into ``kept`` (least_v, its
    cost, its row, best cost, its row, its next SOC) with ties to the lower row; with ``bound``,
    also into the upper bounds (ub, ub_v). At an interior SOC all the group's rows at once,
    branch-free, the arithmetic of :func:`splitsearch.dp.kernel._interior_row` (the next SOC of
    a row the bound covers is within a cell of j); at the grid's ends the scalar path. An item
    none of whose rows has its own bound within ``items_w`` is passed over (it changes nothing).
    Returns the pairs evaluated."""
    g_src, g_dest, g_side, g_start, rows, base, u_lo, u_hi, gp, gf, s_start, full = groups
    least_v, least_v_cost, least_v_row, best_cost, best_row, best_next = kept
    n = soc.shape[0]
    inv_dsoc = 1.0 / (soc[1] - soc[0])
    soc0, soc_hi = soc[0], soc[-1]
    max_rows = 1
    for it in range(n_items):
        max_rows = max(max_rows, g_start[items_g[it] + 1] - g_start[items_g[it]])
    sc_c, sc_v, sc_n = np.empty(max_rows), np.empty(max_rows), np.empty(max_rows)
    sc_ok = np.empty(max_rows, dtype=np.bool_)
    pairs = 0
    for it in range(n_items):
        g, j = items_g[it], items_j[it]
        d, side = g_dest[g], g_side[g]
        a, m = g_start[g], g_start[g + 1] - g_start[g]
        w = items_w[it]
        if w < np.inf:  # the rows' own bounds first: the group's may be within W where none of its rows' is
            D = d_dis[d, j] if side == 0 else d_chg[d, j]
            passes = False
            for k in range(a, a + m):
                x, y = u_lo[k] * D, u_hi[k] * D
                passes |= base[k] <= w + (x if x > y else y)
            if not passes:
                continue
        if 0 < j < n - 1:
            voc, rj = cols[VOC, j], (cols[R_DIS, j] if side == 0 else cols[R_CHG, j])
            plo, phi = cols[P_LO, j] - POWER_TOL_W, cols[P_HI, j] + POWER_TOL_W
            Ja, Jb, Jc = J_next[d, j - 1], J_next[d, j], J_next[d, j + 1]
            Va, Vb, Vc = V_next[d, j - 1], V_next[d, j], V_next[d, j + 1]
            sj = soc[j]
            for k in range(m):
                p = gp[a + k]
                disc = voc * voc - 4.0 * p * rj
                disc = disc if disc >= 0.0 else 0.0
                nxt = sj - (voc - math.sqrt(disc)) / (2.0 * rj) * dt_per_capacity
                bb = (nxt - soc0) * inv_dsoc
                up = bb >= j
                h = bb - (j if up else j - 1)
                vi = (1.0 - h) * (Vb if up else Va) + h * (Vc if up else Vb)
                sa, sb = nxt - soc_hi, soc0 - nxt
                sv = sb if sb > sa else sa
                sc_v[k] = vi if vi > sv else sv
                sc_c[k] = gf[a + k] + ((1.0 - h) * (Jb if up else Ja) + h * (Jc if up else Jb))
                sc_n[k] = nxt
                sc_ok[k] = (p >= plo) & (p <= phi)
        else:
            for k in range(m):
                r = rows[a + k]
                nxt, ok = next_soc(power_w[r], soc[j], cols, j, dt_per_capacity)
                sc_ok[k], sc_n[k] = ok, nxt
                if ok:
                    sc_v[k], sc_c[k] = _pair_value(nxt, i0[r], i1[r], f[r], soc, inv_dsoc, J_next, V_next)
                    sc_c[k] += fuel_g[r]
        gv, gvc, gvr, gc, gr, gn = np.inf, 0.0, -1, np.inf, -1, 0.0
        for k in range(m):
            if not sc_ok[k]:
                continue
            v, c = sc_v[k], sc_c[k]
            if v < gv:
                gv, gvc, gvr = v, c, rows[a + k]
            if v <= FEASIBLE_TOL and c < gc:
                gc, gr, gn = c, rows[a + k], sc_n[k]
        pairs += m
        if bound:
            ub_v[j] = min(ub_v[j], gv)
            ub[j] = min(ub[j], gc)
        if gvr >= 0 and (gv < least_v[s, j] or (gv == least_v[s, j] and gvr < least_v_row[s, j])):
            least_v[s, j], least_v_cost[s, j], least_v_row[s, j] = gv, gvc, gvr
        if gr >= 0 and (gc < best_cost[s, j] or (gc == best_cost[s, j] and gr < best_row[s, j])):
            best_cost[s, j], best_row[s, j], best_next[s, j] = gc, gr, gn
    return pairs


@_njit(error_model="numpy")
def grouped_step(groups, src, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity, J_next, V_next, n_states,
                 dead_cost, dead_violation, violation_cost, stats):
    """:func:`splitsearch.dp.kernel.best_transitions` on the grid SOCs (the backward pass), with the
    (transition, SOC) pairs that provably change no output left out: bit-identical results
    (``tests/unit/test_ddp.py``).

    The rows of :func:`prune_groups` are taken a group at a time, state by state: a lower bound
    per group and SOC (:func:`_chord_bounds`); an exact upper bound per SOC from evaluating the
    most promising groups (:func:`_candidates`); then every group that can change a result there
    (:func:`_needed_items`), all its rows at once (:func:`_evaluate_items`). The rows outside the
    bound (``full``) are evaluated at every SOC as the unpruned kernel does. Ties go to the lower
    row whatever order the pairs come in (the first row in the unpruned kernel). ``stats[0]``
    counts the pairs evaluated."""
    g_src, g_dest, g_side, g_start, rows, base, u_lo, u_hi, gp, gf, s_start, full = groups
    n_rows, n = src.shape[0], soc.shape[0]
    inv_dsoc = 1.0 / (soc[1] - soc[0])
    kept = empty_kept(n_states, n, n_rows, dead_cost)
    least_v, least_v_cost, least_v_row, best_cost, best_row, best_next = kept
    p_lo, p_hi = narrow_power_band(cols, soc, dt_per_capacity)
    for r in range(n_rows):
        if full[r]:
            _whole_row(r, src, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity, soc, inv_dsoc, J_next, V_next,
                       p_lo, p_hi, best_cost, best_row, best_next, least_v, least_v_cost, least_v_row)
            stats[0] += n
    d_dis, d_chg, j_low, v_low = bound_tables(J_next, V_next)
    D_lo, D_hi = _block_ranges(d_dis, d_chg)
    max_groups = 1
    for s in range(n_states):
        max_groups = max(max_groups, s_start[s + 1] - s_start[s])
    n_blocks = D_lo.shape[2]
    E, EX, EY = np.empty((max_groups, n)), np.empty((max_groups, n_blocks)), np.empty((max_groups, n_blocks))
    cand = np.empty((3, n), np.int64)
    ub, ub_v = np.empty(n), np.empty(n)
    items_g, items_j = np.empty((max_groups + 1) * n, np.int64), np.empty((max_groups + 1) * n, np.int64)
    items_w = np.empty((max_groups + 1) * n)
    for s in range(n_states):
        g0, g1 = s_start[s], s_start[s + 1]
        if g0 == g1:
            continue
        _chord_bounds(g0, g1, groups, D_lo, D_hi, d_dis, d_chg, j_low, E, EX, EY)
        _candidates(g0, g1, groups, E, v_low, cand)
        n_items = 0
        for t in range(2):
            for j in range(n):
                if cand[t, j] >= 0:
                    items_g[n_items], items_j[n_items], items_w[n_items] = cand[t, j], j, np.inf
                    n_items += 1
        ub[:] = np.inf
        ub_v[:] = np.inf
        stats[0] += _evaluate_items(s, n_items, items_g, items_j, items_w, groups, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity,
                                    J_next, V_next, d_dis, d_chg, kept, ub, ub_v, True)
        n_items = _needed_items(g0, g1, groups, E, j_low, v_low, cand, ub, ub_v, items_g, items_j, items_w)
        stats[0] += _evaluate_items(s, n_items, items_g, items_j, items_w, groups, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity,
                                    J_next, V_next, d_dis, d_chg, kept, ub, ub_v, False)
    finish_step(best_cost, best_row, least_v, least_v_cost, dead_violation, violation_cost)
    return best_cost, best_row, best_next, least_v


def kernels_cached() -> bool:
    """Whether this kernel (the package's heaviest, compiled with the others) has a copy in numba's
    on-disk cache that is current for its source; else the first DDP compiles every kernel, a minute
    or two before its first step, worth saying as nothing else moves meanwhile. True where it cannot tell."""
    try:
        return bool(grouped_step._cache._cache_file._load_index())  # numba's index: empty when stale or absent
    except Exception:  # a numba without these internals, or no cache (a read-only install): say nothing
        return True
