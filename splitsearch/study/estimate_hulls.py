"""The estimator's choice (:mod:`splitsearch.study.estimate`, step 2): each step's options reduced to
the lower convex hull of their (current, fuel) points, the option each step takes at a price λ on
the current, and the charge-balancing bisection on λ; for a dual-mode design, the mode held between
the step boundaries where a synchronous shift is possible (:func:`shift_segments`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from splitsearch.jit import njit_cached

from splitsearch.study.estimate_options import OptionTable


@njit_cached(inline="always")  # a called helper that writes arrays it is given pays numba's reference counting per call
def _group_candidates(fuel_g, current_a, lo, hi, out, n_out, stack):
    """Append to ``out`` the options of group [lo, hi) of one row (one mode and engine speed across the
    throttles, or one mode's engine-off options of one kind) that can minimise fuel + λ·current for
    some λ ≥ 0: where the group's feasible currents are strictly monotone in option order, its lower
    convex hull from the least-fuel vertex towards lower currents (a monotone chain, no sort);
    otherwise every feasible one."""
    n, up, down, last = 0, True, True, np.nan
    for j in range(lo, hi):
        if fuel_g[j] < np.inf:
            x = current_a[j]
            if n:
                up &= x > last
                down &= x < last
            last = x
            n += 1
    if n <= 2 or not (up or down):
        for j in range(lo, hi):
            if fuel_g[j] < np.inf:
                out[n_out] = j
                n_out += 1
        return n_out
    top = 0
    for c in range(hi - lo):
        j = lo + c if up else hi - 1 - c  # by increasing current
        if fuel_g[j] == np.inf:
            continue
        x, y = current_a[j], fuel_g[j]
        while top >= 2:
            a, b = stack[top - 2], stack[top - 1]
            ax, ay = current_a[a], fuel_g[a]
            if (current_a[b] - ax) * (y - ay) - (fuel_g[b] - ay) * (x - ax) > 0:
                break
            top -= 1
        stack[top] = j
        top += 1
    best = 0
    for c in range(1, top):
        if fuel_g[stack[c]] < fuel_g[stack[best]]:
            best = c
    for c in range(best + 1):
        out[n_out] = stack[c]
        n_out += 1
    return n_out


@njit_cached(error_model="numpy")  # divisions only by positive current differences: no check needed
def lower_hulls(fuel_g, current_a, group_starts, extra_a, extra_key):
    """Per row (a step's options): the options that minimise fuel + λ·current for some λ ≥ 0 — the
    lower-left convex hull in the (current, fuel) plane, walked from the least-fuel option (ties: the
    least current) towards lower currents — and the λ from which each is chosen. The current priced
    is ``current_a[u, j] + extra_a[u, extra_key[j]]`` (a term shared by groups of options, e.g.
    :func:`inertia_current_a`; zeros for none). Each group of options (``group_starts``: their
    boundaries) is first reduced to its own hull (:func:`_group_candidates`), which loses no option
    the whole row's hull could hold.

    Returns (vertices, breaks, counts): ``vertices[u, i]`` is chosen for λ in
    [``breaks[u, i]``, ``breaks[u, i + 1]``) for i < ``counts[u]`` (entries beyond are not set); a
    row with no feasible option (fuel +inf everywhere) has count 0."""
    U, O = fuel_g.shape
    c_lo, c_hi = group_starts[0], group_starts[-1]  # the groups' options
    width = c_hi - c_lo
    vertices = np.empty((U, width), np.int64)  # only [u, :counts[u]] is written (Hulls.of pads the rest)
    breaks = np.empty((U, width))
    counts = np.zeros(U, np.int64)
    idx = np.empty(width, np.int64)  # the candidates still to the left of the walk (current below it)
    stack = np.empty(width, np.int64)
    cur_a = np.empty(O)  # the row's priced currents
    for u in range(U):
        fuel = fuel_g[u]
        for j in range(c_lo, c_hi):
            if fuel[j] < np.inf:
                cur_a[j] = current_a[u, j] + extra_a[u, extra_key[j]]
        n_c = 0
        for g in range(group_starts.size - 1):
            n_c = _group_candidates(fuel, cur_a, group_starts[g], group_starts[g + 1], idx, n_c, stack)
        cur = -1
        for c in range(n_c):
            j = idx[c]
            f = fuel[j]
            if cur < 0 or f < fuel[cur] or (f == fuel[cur] and cur_a[j] < cur_a[cur]):
                cur = j
        if cur < 0:
            continue
        n = 1
        vertices[u, 0] = cur
        breaks[u, 0] = 0.0
        while True:
            fc, ic = fuel[cur], cur_a[cur]
            nxt, slope, kept = -1, np.inf, 0
            for c in range(n_c):
                j = idx[c]
                di = ic - cur_a[j]
                if di > 0.0:
                    idx[kept] = j  # only options with less current than this vertex can follow it
                    kept += 1
                    s = (fuel[j] - fc) / di
                    if s < slope or (s == slope and cur_a[j] < cur_a[nxt]):
                        nxt, slope = j, s
            n_c = kept
            if nxt < 0:
                break
            vertices[u, n] = nxt
            breaks[u, n] = max(slope, breaks[u, n - 1])
            n += 1
            cur = nxt
        counts[u] = n
    return vertices, breaks, counts


@dataclass
class Hulls:
    """Each distinct step's hull (:func:`lower_hulls`), trimmed to the longest."""

    vertices: np.ndarray
    breaks: np.ndarray
    counts: np.ndarray

    @classmethod
    def of(cls, table: OptionTable, extra: tuple | None = None, group_starts: np.ndarray | None = None) -> "Hulls":
        """The hulls of ``table`` in the (current, fuel) plane; ``extra``: (extra_a, extra_key) added to
        the table's currents (:func:`lower_hulls`; e.g. ``estimate.inertia_current_a``), none by default;
        ``group_starts``: the groups of options to take (default all)."""
        extra_a, key = extra if extra is not None else (np.zeros((len(table.pairs_mps), 1)), np.zeros(table.n_options, np.int64))
        starts = table.group_starts if group_starts is None else np.ascontiguousarray(group_starts, dtype=np.int64)
        v, b, c = lower_hulls(table.fuel_g, table.current_a, starts, extra_a, key)  # reads feasible options only
        width = max(int(c.max()) if c.size else 1, 1)
        v, b = v[:, :width].copy(), b[:, :width].copy()
        pad = np.arange(width)[None, :] >= c[:, None]
        v[pad], b[pad] = -1, np.inf
        return cls(v, b, c)

    def choice(self, lam: float) -> np.ndarray:
        """The option of each distinct step at λ (right-continuous at a breakpoint)."""
        i = np.maximum((self.breaks <= lam).sum(axis=1) - 1, 0)
        return self.vertices[np.arange(len(i)), i]


def soc_change(table: OptionTable, choice: np.ndarray, weights: np.ndarray, dt_per_capacity: float, extra: tuple | None = None) -> float:
    """ΔSOC over the cycle for a choice per distinct step, by the Coulomb count at the start SOC (the
    priced current: ``extra`` as :meth:`Hulls.of`)."""
    rows = np.arange(len(choice))
    current = table.current_a[rows, choice] + (extra[0][rows, extra[1][choice]] if extra is not None else 0.0)
    return float(-dt_per_capacity * np.dot(weights, current))


@dataclass
class Balance:
    """The charge-balancing bisection: λ (g per A over a step), ΔSOC there, and every probe."""

    lam: float
    soc_change: float
    balanced: bool
    reason: str
    iterations: list = field(default_factory=list)


def balance(table: OptionTable, hulls: Hulls, dt_per_capacity: float, extra: tuple | None = None) -> Balance:
    """Bisection on λ over the sorted breakpoints of every hull, where the choices change:
    ΔSOC(λ) is non-decreasing and constant between breakpoints, so the result is the breakpoint
    pair around ΔSOC = 0, the side nearer zero kept."""
    weights = np.bincount(table.step_pair, minlength=len(table.pairs_mps)).astype(float)
    history = []

    def probe(lam):
        d = soc_change(table, hulls.choice(lam), weights, dt_per_capacity, extra)
        history.append((float(lam), d))
        return d

    bal, _ = _solve(probe, _cuts([hulls]), history)
    return bal


def _cuts(hulls_list) -> np.ndarray:
    return np.unique(np.concatenate([h.breaks[np.isfinite(h.breaks) & (h.breaks > 0)] for h in hulls_list]))


def _solve(probe, cuts, history, refine=None) -> tuple[Balance, float]:
    """The bisection of :func:`balance` for any ``probe`` (ΔSOC at λ, non-decreasing) over the sorted
    ``cuts``; ``refine(lam_lo, lam_hi)``: further λ values inside the final bracket where the choice
    changes (bisected in turn). Returns the balance and λ."""
    d0 = probe(0.0)
    if d0 >= 0:
        reason = "" if d0 == 0 else "ends above the start SOC even at the least fuel (the battery cannot be used more)"
        return Balance(0.0, d0, d0 == 0, reason, history), 0.0
    if not cuts.size or probe(cuts[-1]) < 0:
        top = history[-1][1]
        lam = float(cuts[-1]) if cuts.size else 0.0
        return Balance(lam, top, False, f"cannot sustain the charge: at most a SOC change of {top:+.4f} over the cycle", history), lam
    bracket = _bisect_between(probe, cuts, 0.0, d0, float(cuts[-1]), history[-1][1])
    if refine is not None:
        inner = refine(bracket[0], bracket[2])
        bracket = _bisect_between(probe, inner, *bracket) if inner.size else bracket
    lam_lo, d_lo, lam_hi, d_hi = bracket
    lam, d = (lam_hi, d_hi) if abs(d_hi) <= abs(d_lo) else (lam_lo, d_lo)
    return Balance(lam, d, True, "", history), lam


def _bisect_between(probe, xs, lam_lo, d_lo, lam_hi, d_hi):
    """(λ_lo, ΔSOC < 0 there, λ_hi, ΔSOC >= 0 there) narrowed to neighbours among the sorted ``xs``
    (all within [λ_lo, λ_hi]; ``xs[-1]`` may be λ_hi)."""
    lo, hi = -1, xs.size  # ΔSOC < 0 at lo (index -1: λ_lo), >= 0 at hi (index size: λ_hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        d = probe(xs[mid])
        if d < 0:
            lo, lam_lo, d_lo = mid, float(xs[mid]), d
        else:
            hi, lam_hi, d_hi = mid, float(xs[mid]), d
    return lam_lo, d_lo, lam_hi, d_hi


def shift_segments(powertrain, speeds_mps: np.ndarray, engine_speed_radps: np.ndarray, tolerance_radps: float) -> np.ndarray:
    """Starts of the runs of steps over which a dual-mode design holds one mode: step 0 and every step
    whose start admits a synchronous shift (section 4.3; the DDP's ``with_shifts``) — the joining MG
    (Eq. 4.8) within ``tolerance_radps`` of rest for the engine at rest or at some speed of the grid's
    range (the estimate's engine speed is free at a step boundary), in both modes (the DDP checks the
    mode being left; both, so that the runs do not depend on the direction of the shift)."""
    join = powertrain.join_mg
    w_out = np.asarray(powertrain.output_speed_radps(np.asarray(speeds_mps, dtype=float)[:-1]), dtype=float)
    lo, hi = float(engine_speed_radps[0]), float(engine_speed_radps[-1])
    ok = np.ones(w_out.size, bool)
    for mode in powertrain.modes:
        a, b = float(mode.N[join, 0]), float(mode.N[join, 1])  # joined speed a ω_e + b ω_out
        rest = np.abs(b * w_out) <= tolerance_radps
        reach_lo, reach_hi = np.minimum(a * lo, a * hi) + b * w_out, np.maximum(a * lo, a * hi) + b * w_out
        ok &= rest | ((reach_lo <= tolerance_radps) & (reach_hi >= -tolerance_radps))
    return np.r_[0, np.flatnonzero(ok[1:]) + 1].astype(np.int64)


def mode_hulls(table: OptionTable, extra: tuple | None) -> list:
    """:class:`Hulls` per mode: each from that mode's options only (its groups of ``table.group_starts``)."""
    starts = table.group_starts
    out = []
    for m in range(int(table.mode.max()) + 1):
        cols = np.flatnonzero(table.mode == m)
        out.append(Hulls.of(table, extra, starts[(starts >= cols[0]) & (starts <= cols[-1] + 1)]))
    return out


@dataclass
class SegmentChoice:
    """Per mode and step at one λ: the option each mode's hull picks, its fuel and priced current (inf
    fuel where the mode has no option); the segment starts; the mode each segment holds."""

    option: np.ndarray  # (M, N)
    fuel_g: np.ndarray
    current_a: np.ndarray
    starts: np.ndarray
    segment_mode: np.ndarray

    @property
    def step_mode(self) -> np.ndarray:
        return np.repeat(self.segment_mode, np.diff(np.r_[self.starts, self.option.shape[1]]))

    def per_step(self, values: np.ndarray) -> np.ndarray:
        return values[self.step_mode, np.arange(values.shape[1])]


@njit_cached()
def _segment_probe(lam, vertices, breaks, counts, fuel_g, current_a, extra_a, extra_key, step_pair, starts):
    """(mode per segment, option per mode and pair, the chosen steps' summed priced current) at λ: each
    mode's hull vertex at λ (as :meth:`Hulls.choice`), then per segment the mode of least summed
    fuel + λ·current (ties: the lower current, the choice for larger λ)."""
    M, U, _ = vertices.shape
    pick = np.empty((M, U), np.int64)
    cost = np.empty((M, U))
    cur = np.empty((M, U))
    for m in range(M):
        for u in range(U):
            if counts[m, u] == 0:
                pick[m, u], cost[m, u], cur[m, u] = 0, np.inf, 0.0
                continue
            i = 0
            while i + 1 < counts[m, u] and breaks[m, u, i + 1] <= lam:
                i += 1
            j = vertices[m, u, i]
            c = current_a[u, j] + extra_a[u, extra_key[j]]
            pick[m, u], cost[m, u], cur[m, u] = j, fuel_g[u, j] + lam * c, c
    S, N = starts.size, step_pair.size
    seg_mode = np.zeros(S, np.int64)
    total = 0.0
    for s in range(S):
        a, b = starts[s], (starts[s + 1] if s + 1 < S else N)
        best_cost, best_cur = np.inf, np.inf
        for m in range(M):
            sc, si = 0.0, 0.0
            for k in range(a, b):
                sc += cost[m, step_pair[k]]
                si += cur[m, step_pair[k]]
            if sc < best_cost or (sc == best_cost and si < best_cur):
                seg_mode[s], best_cost, best_cur = m, sc, si
        total += best_cur
    return seg_mode, pick, total


@dataclass
class SegmentHulls:
    """The per-mode hulls of a dual-mode design stacked for :func:`_segment_probe`, with the segments."""

    table: OptionTable
    extra: tuple
    starts: np.ndarray
    vertices: np.ndarray  # (M, U, W), padded with -1
    breaks: np.ndarray  # padded with +inf
    counts: np.ndarray  # (M, U)
    hulls: list

    @classmethod
    def of(cls, table: OptionTable, hulls_by_mode: list, starts: np.ndarray, extra: tuple | None) -> "SegmentHulls":
        extra = extra if extra is not None else (np.zeros((len(table.pairs_mps), 1)), np.zeros(table.n_options, np.int64))
        W = max(h.vertices.shape[1] for h in hulls_by_mode)
        pad = lambda a, v: np.pad(a, ((0, 0), (0, W - a.shape[1])), constant_values=v)  # noqa: E731
        return cls(table, extra, np.ascontiguousarray(starts, dtype=np.int64), np.stack([pad(h.vertices, -1) for h in hulls_by_mode]),
                   np.stack([pad(h.breaks, np.inf) for h in hulls_by_mode]), np.stack([h.counts for h in hulls_by_mode]), hulls_by_mode)

    def probe(self, lam: float):
        t = self.table
        return _segment_probe(float(lam), self.vertices, self.breaks, self.counts, t.fuel_g, t.current_a, self.extra[0], self.extra[1],
                              np.ascontiguousarray(t.step_pair, dtype=np.int64), self.starts)

    def choice(self, lam: float) -> SegmentChoice:
        seg_mode, pick, _ = self.probe(lam)
        t, rows = self.table, np.arange(len(self.table.pairs_mps))
        dead = self.counts == 0
        cur = t.current_a[rows, pick] + self.extra[0][rows, self.extra[1][pick]]
        fuel = np.where(dead, np.inf, t.fuel_g[rows, pick])
        sp = t.step_pair
        return SegmentChoice(pick[:, sp], fuel[:, sp], np.where(dead, 0.0, cur)[:, sp], self.starts, seg_mode)


def segment_choice(table: OptionTable, hulls_by_mode: list, starts: np.ndarray, lam: float, extra: tuple | None) -> SegmentChoice:
    """The least fuel + λ·current with one mode per segment (:func:`shift_segments`): each mode's
    hull choice per step, summed over each segment, the least sum's mode (ties: the lower current,
    the choice for larger λ)."""
    return SegmentHulls.of(table, hulls_by_mode, starts, extra).choice(lam)


def balance_segments(table: OptionTable, hulls_by_mode: list, starts: np.ndarray, dt_per_capacity: float,
                     extra: tuple | None) -> tuple[Balance, SegmentChoice]:
    """:func:`balance` with one mode per segment: ΔSOC(λ) stays non-decreasing (a Lagrangian over any
    set of choices), but a segment's mode also changes where two modes' segment sums cross, so the
    bracket between hull breakpoints is refined over those crossings."""
    sh = SegmentHulls.of(table, hulls_by_mode, starts, extra)
    history = []

    def probe(lam):
        d = float(-dt_per_capacity * sh.probe(lam)[2])
        history.append((float(lam), d))
        return d

    def crossings(lam_lo, lam_hi):
        c = sh.choice(lam_lo)  # the hull choices hold on [λ_lo, λ_hi)
        a = np.add.reduceat(c.fuel_g, starts, axis=1)
        b = np.add.reduceat(c.current_a, starts, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (a[0] - a[1]) / (b[1] - b[0])
        return np.unique(x[np.isfinite(x) & (x > lam_lo) & (x < lam_hi)])

    bal, lam = _solve(probe, _cuts(hulls_by_mode), history, crossings)
    return bal, sh.choice(lam)
