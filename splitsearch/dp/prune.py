"""Exact pruning for the DP kernel: which (transition, block of SOCs) pairs can change a result.

Under ``mg1_control = next_speed`` every transition lands on a grid engine speed (or the off state),
so from grid SOC j its cost is exactly linear in how far its battery moves the SOC:
``fuel + J_d[j] − u·D_d[j]`` (Eqs. 2.12-2.13 and the linear interpolation of J_{k+1}; u: the SOC
shift in grid cells, D_d[j] the cost difference to the neighbour the SOC moves towards). Over the
SOC grid u only varies with the battery's open-circuit voltage and resistance, between bounds
found at the corners of their range, so a lower bound on the cost needs no square root per pair.
An upper bound on every (state, SOC)'s optimum comes from a few candidate transitions evaluated
exactly. A pair whose lower bound is above the upper bound — and which can neither be less
violating than a known violation (the level-set V of :class:`splitsearch.dp.backward.Backward`) —
can change no output: skipping it leaves the kernel's results bit-identical
(``tests/unit/test_ddp.py``), while on the HMMWV two-mode at the Table 5.2 grid more than 99 % of the
pairs are skipped at a typical step (``benchmarks/ddp_ftp75.py``).
"""

from __future__ import annotations

import numpy as np

from splitsearch.dp.kernel import (
    FEASIBLE_TOL, P_HI, P_LO, POWER_TOL_W, R_CHG, R_DIS, VOC, _njit, battery_current_a, cell_interp, narrow_power_band, next_soc, soc_cell, soc_violation,
)

BLOCK = 16  # SOC points per block of the first, coarse cost test
MARGIN = 1e-9  # relative rounding margin of the lower bound
SAMPLE_STRIDE = 4  # candidate upper bounds are searched at every SAMPLE_STRIDE-th grid SOC


@_njit()
def shift_bounds(power_w, cols, scale):
    """Bounds (lo, hi) per transition on u = (SOC_j − SOC'_j)/ΔSOC_grid over every grid SOC j. The
    current of Eq. (2.13), I = 2P / (V_oc + sqrt(V_oc² − 4PR)), is monotone in V_oc and in R on
    either side of P = 0, so its extremes over the SOCs are at the corners of the (V_oc, R) range.
    Widened by 1e-9 relative and 1e-12 absolute for rounding."""
    v_min, v_max = cols[VOC].min(), cols[VOC].max()
    rd_min, rd_max, rc_min, rc_max = cols[R_DIS].min(), cols[R_DIS].max(), cols[R_CHG].min(), cols[R_CHG].max()
    n = power_w.shape[0]
    lo, hi = np.empty(n), np.empty(n)
    for r in range(n):
        p = power_w[r]
        if p >= 0.0:
            a, b = battery_current_a(p, v_max, rd_min) * scale, battery_current_a(p, v_min, rd_max) * scale
        else:
            a, b = battery_current_a(p, v_min, rc_min) * scale, battery_current_a(p, v_max, rc_max) * scale
        widen = 1e-9 * (abs(a) + abs(b)) + 1e-12
        lo[r], hi[r] = a - widen, b + widen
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


@_njit()
def upper_bounds(src, fuel_g, power_w, dest, eligible, u_lo, u_hi, soc, cols, dt_per_capacity, J_next, V_next,
                 d_dis, d_chg, j_low, v_low, n_states):
    """Exact upper bounds on each (state, SOC)'s optimum and least violation, from two candidate
    transitions per (state, SOC), evaluated exactly as the kernel does: the one with the least lower
    bound among those that can be feasible there (battery power within its limits, V_{k+1} ≤ 0 in
    reach, a next SOC that can stay on the grid), and the one with the least violation bound.
    Returns (ub, ub_v): the least feasible candidate cost (``inf``: none feasible) and the least
    candidate violation (``inf``: no candidate within the power limits)."""
    n_rows, n = src.shape[0], soc.shape[0]
    # candidates are searched at every other SOC (and the top one); each SOC then evaluates those of
    # its sampled neighbours: half the search, and neighbouring SOCs share their best transitions
    js = np.unique(np.append(np.arange(0, n, SAMPLE_STRIDE), n - 1))
    m = js.shape[0]
    dd_s, dc_s, jl_s, vl_s = d_dis[:, js].copy(), d_chg[:, js].copy(), j_low[:, js].copy(), v_low[:, js].copy()
    jm_s = np.where(vl_s <= FEASIBLE_TOL, jl_s, np.inf)  # a cost candidate needs V_{k+1} ≤ 0 in reach
    p_lo_s, p_hi_s = cols[P_LO][js] - POWER_TOL_W, cols[P_HI][js] + POWER_TOL_W
    cand_lb, cand = np.full((n_states, m), np.inf), np.full((n_states, m), -1, dtype=np.int64)
    cand_vl, cand_v = np.full((n_states, m), np.inf), np.full((n_states, m), -1, dtype=np.int64)
    for r in range(n_rows):
        if not eligible[r]:
            continue
        s, d, p = src[r], dest[r], power_w[r]
        base = fuel_g[r] * (1.0 - MARGIN)
        Dd = dd_s[d] if p >= 0.0 else dc_s[d]
        Jd, Vd = jm_s[d], vl_s[d]
        cl, cr, vl, vr = cand_lb[s], cand[s], cand_vl[s], cand_v[s]
        ul, uh = u_lo[r], u_hi[r]
        # discharging from the lowest SOC (charging from the highest) leaves the grid: no cost candidate there
        q_lo, q_hi = (1 if p > 0.0 else 0), (m - 1 if p < 0.0 else m)
        for q in range(m):
            a, b = ul * Dd[q], uh * Dd[q]
            lb = base + Jd[q] - (a if a > b else b)
            power_ok = (p >= p_lo_s[q]) & (p <= p_hi_s[q])
            take = power_ok & (lb < cl[q]) & (q >= q_lo) & (q < q_hi)
            cl[q] = lb if take else cl[q]
            cr[q] = r if take else cr[q]
            take_v = power_ok & (Vd[q] < vl[q])
            vl[q] = Vd[q] if take_v else vl[q]
            vr[q] = r if take_v else vr[q]
    ub, ub_v = np.full((n_states, n), np.inf), np.full((n_states, n), np.inf)
    inv_dsoc = 1.0 / (soc[1] - soc[0])
    for s in range(n_states):
        q = 0
        for j in range(n):
            while js[q] < j:
                q += 1
            # the sampled SOCs around j: j itself, else its two neighbours
            for qq in (q, q - 1) if js[q] > j else (q, q):
                for r in (cand[s, qq], cand_v[s, qq]):
                    if r < 0:
                        continue
                    nxt, ok = next_soc(power_w[r], soc[j], cols, j, dt_per_capacity)
                    if not ok:
                        continue
                    j0, h = soc_cell(nxt, soc[0], inv_dsoc, n)
                    v = max(soc_violation(nxt, soc[0], soc[-1]), cell_interp(V_next, dest[r], dest[r], 0.0, j0, h))
                    ub_v[s, j] = min(ub_v[s, j], v)
                    if v <= FEASIBLE_TOL:
                        ub[s, j] = min(ub[s, j], fuel_g[r] + cell_interp(J_next, dest[r], dest[r], 0.0, j0, h))
    return ub, ub_v


@_njit()
def _grown(buf):
    """``buf`` with twice the room (its contents kept)."""
    bigger = np.empty(2 * buf.shape[0], dtype=buf.dtype)
    bigger[: buf.shape[0]] = buf
    return bigger


@_njit()
def pair_tables(pair, n_pairs, ub, ub_v, j_low, v_low, n_blocks):
    """Per (state, destination) pair q of :func:`needed_pairs` and grid SOC: W = ub − J_low where the
    pair can be feasible (else −inf) and whether a violation can matter (``v_need``), with their
    maximum and any over each block of :data:`BLOCK` SOCs."""
    n_states, n_dest = pair.shape
    n = ub.shape[1]
    W = np.empty((n_pairs, n))
    W_max = np.full((n_pairs, n_blocks), -np.inf)
    v_need = np.zeros((n_pairs, n), dtype=np.bool_)
    v_any = np.zeros((n_pairs, n_blocks), dtype=np.bool_)
    for s in range(n_states):
        for d in range(n_dest):
            q = pair[s, d]
            if q < 0:
                continue
            Wq, vq, ubs, ubvs, jl, vl = W[q], v_need[q], ub[s], ub_v[s], j_low[d], v_low[d]
            for j in range(n):  # branch-free: vector instructions
                Wq[j] = ubs[j] - jl[j] if vl[j] <= FEASIBLE_TOL else -np.inf
                # the kernel records a least violation in (0, FEASIBLE_TOL] as 0: where a candidate is
                # feasible only a pair below min(ub_v, 0) can change V
                thr = min(ubvs[j], 0.0) if ubvs[j] <= FEASIBLE_TOL else ubvs[j]
                vq[j] = (vl[j] < thr) | ((vl[j] <= ubvs[j]) & (ubs[j] == np.inf))
            for b in range(n_blocks):
                for j in range(b * BLOCK, min((b + 1) * BLOCK, n)):
                    W_max[q, b] = max(W_max[q, b], Wq[j])
                    v_any[q, b] |= vq[j]
    return W, W_max, v_need, v_any


@_njit()
def needed_pairs(src, fuel_g, power_w, i0, i1, f, soc, cols, dt_per_capacity, J_next, V_next, n_states):
    """The (transition, grid SOC) pairs the kernel must evaluate: (pairs, full) with ``pairs`` the flat
    indices row × n_SOC + SOC in row order, and ``full`` the rows to evaluate at every SOC (those the
    bound does not cover, listed by row rather than pair by pair). A pair is left out only where it
    provably changes no output: the transition lands on
    a grid row of J_{k+1} (f ∈ {0, 1}) with a narrow battery power (its next SOC within a cell), and
    at that SOC it is either sure to be infeasible (V bound > 0) or its cost lower bound is above the
    feasible upper bound (never tied), and its violation bound is not below the violation upper
    bound (nor tied where nothing is feasible there, where the least violation's cost is the
    result). Leaving out such a pair changes no minimum, no first-of-ties row, and no least violation.

    The cost test runs per block of :data:`BLOCK` SOCs first: W is at most its block maximum and u·D
    at most the largest product of u's and D's bounds over the block, so a transition failing that
    fails at every SOC of the block; only the blocks that pass it are tested SOC by SOC. Before the
    blocks, the same test over all of them at once (their largest W, D's range over every SOC) passes
    over a row that would fail every block's (HMMWV two-mode FTP75 steps: 13.3 -> 12.3 ms a step)."""
    n_rows, n = src.shape[0], soc.shape[0]
    n_blocks = (n + BLOCK - 1) // BLOCK
    p_lo, p_hi = narrow_power_band(cols, soc, dt_per_capacity)
    eligible = np.empty(n_rows, dtype=np.bool_)
    dest = i0.copy()
    for r in range(n_rows):
        eligible[r] = (p_lo < power_w[r] < p_hi) & ((f[r] == 0.0) | (f[r] == 1.0))
        if f[r] == 1.0:
            dest[r] = i1[r]
    u_lo, u_hi = shift_bounds(power_w, cols, dt_per_capacity / (soc[1] - soc[0]))
    d_dis, d_chg, j_low, v_low = bound_tables(J_next, V_next)
    ub, ub_v = upper_bounds(src, fuel_g, power_w, dest, eligible, u_lo, u_hi, soc, cols, dt_per_capacity, J_next, V_next,
                            d_dis, d_chg, j_low, v_low, n_states)
    # per (state, destination) pair: W = ub − J_low where the pair can be feasible (else −inf), so that
    # the cost test of a transition is base ≤ W + max(u_lo·D, u_hi·D); and the violation test per SOC
    n_dest = J_next.shape[0]
    pair = np.full((n_states, n_dest), -1, dtype=np.int64)
    n_pairs = 0
    for r in range(n_rows):
        if eligible[r] and pair[src[r], dest[r]] < 0:
            pair[src[r], dest[r]] = n_pairs
            n_pairs += 1
    W, W_max, v_need, v_any = pair_tables(pair, n_pairs, ub, ub_v, j_low, v_low, n_blocks)
    D_lo, D_hi = np.full((2, n_dest, n_blocks), np.inf), np.full((2, n_dest, n_blocks), -np.inf)
    for d in range(n_dest):
        for j in range(n):
            b = j // BLOCK
            D_lo[0, d, b], D_hi[0, d, b] = min(D_lo[0, d, b], d_dis[d, j]), max(D_hi[0, d, b], d_dis[d, j])
            D_lo[1, d, b], D_hi[1, d, b] = min(D_lo[1, d, b], d_chg[d, j]), max(D_hi[1, d, b], d_chg[d, j])
    # the same test over every block at once (the blocks' largest W, D's range over every SOC): a row
    # failing it fails every block's test and is passed over without them
    W_all, v_all = np.full(n_pairs, -np.inf), np.zeros(n_pairs, dtype=np.bool_)
    for q in range(n_pairs):
        for b in range(n_blocks):
            W_all[q] = max(W_all[q], W_max[q, b])
            v_all[q] |= v_any[q, b]
    D_lo_all, D_hi_all = np.full((2, n_dest), np.inf), np.full((2, n_dest), -np.inf)
    for side in range(2):
        for d in range(n_dest):
            for b in range(n_blocks):
                D_lo_all[side, d] = min(D_lo_all[side, d], D_lo[side, d, b])
                D_hi_all[side, d] = max(D_hi_all[side, d], D_hi[side, d, b])
    out = np.empty(max(4 * n_rows, 1024), dtype=np.int64)
    n_out = 0
    full = np.zeros(n_rows, dtype=np.bool_)
    for r in range(n_rows):
        if not eligible[r]:
            full[r] = True
            continue
        q, p = pair[src[r], dest[r]], power_w[r]
        side = 0 if p >= 0.0 else 1
        base = fuel_g[r] * (1.0 - MARGIN)
        ul, uh = u_lo[r], u_hi[r]
        lo, hi = D_lo_all[side, dest[r]], D_hi_all[side, dest[r]]
        if not (v_all[q] or base <= W_all[q] + max(max(ul * lo, ul * hi), max(uh * lo, uh * hi))):
            continue
        Dd = d_dis[dest[r]] if p >= 0.0 else d_chg[dest[r]]
        Wq, vq = W[q], v_need[q]
        for b in range(n_blocks):
            lo, hi = D_lo[side, dest[r], b], D_hi[side, dest[r], b]
            reach = max(max(ul * lo, ul * hi), max(uh * lo, uh * hi))
            if not (v_any[q, b] or base <= W_max[q, b] + reach):
                continue
            if n_out + BLOCK > out.shape[0]:
                out = _grown(out)
            for j in range(b * BLOCK, min((b + 1) * BLOCK, n)):
                a, c = ul * Dd[j], uh * Dd[j]
                out[n_out] = r * n + j
                n_out += np.int64(vq[j] or base <= Wq[j] + (a if a > c else c))  # branch-free: kept where needed
    return out[:n_out].copy(), full
