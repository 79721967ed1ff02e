"""Forward reachability: the first step of a cycle that no input sequence of the DP can get past.

The backward pass (:mod:`splitsearch.dp.backward`) names the *latest* step from which no state can
finish the cycle; the step that actually blocks is the *first* one whose reachable states have no
feasible transition. This pass finds it: from the forward pass's initial state (engine off with the
engine-off state, else every grid engine speed, since the forward pass is free to pick one; the
initial mode; the initial SOC), the set of reachable (mode, engine state, SOC) is propagated step by
step through every transition of :func:`splitsearch.dp.transitions.all_transitions` (the DP's own,
checked against Eq. 5.12) whose battery power is within the battery's limits and whose next SOC
stays in the SOC grid's range, with the kernel's SOC arithmetic (Eqs. 2.12-2.13,
:func:`splitsearch.dp.kernel.soc_steps`).

**SOC as an interval per (mode, engine state).** Each (mode, engine state) carries the hull
[SOC_lo, SOC_hi] of the SOCs it can be reached with. A transition of battery power P is taken from
the interval if P lies within the battery's power limits at *some* SOC of it (the largest discharge
and charge limits over the interval, bounded on a fine SOC sample), and it reaches the interval
spanned by the next SOCs of the two ends (the next SOC is monotone in the SOC: SOC' = SOC − I·Δt/Q
with dI/dSOC·Δt/Q ≪ 1), clipped to the grid's range. Every step of that is an over-approximation
(the hull of a union; a power feasible somewhere in the interval; the whole image of the interval),
so the reachable set is never smaller than the true one: a step that some input sequence gets
past is never reported as blocked. It may be larger, so a step reported as passable could still
block a particular path: the verdict of :mod:`splitsearch.dp.capability` says whether a block is physics.

**Engine states.** With ``mg1_control = "next_speed"`` every on -> on transition lands on a grid
speed, so the engine states are exactly the DP's. With ``torque_grid`` a transition lands between
grid speeds and the DP's cost-to-go interpolates between the two around it: the landing marks
both grid speeds of its cell reachable (the backward pass's view of the state; the forward pass's
own off-grid speeds are not propagated).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splitsearch.dp.backward import speed_weights
from splitsearch.dp.kernel import FEASIBLE_TOL, P_HI, P_LO, POWER_TOL_W, battery_columns, next_soc
from splitsearch.dp.problem import DPProblem
from splitsearch.dp.transitions import all_transitions, backward_transitions
from splitsearch.jit import njit_cached
from splitsearch.units import RPM_PER_RADPS

HELD_STEPS = 8  # steps' rows kept for reuse by the pass (about 7 MB each on the HMMWV two-mode)
SOC_SAMPLE_STEP = 5e-4  # the fine SOC sample on which the battery's power limits are bounded over an interval


@dataclass
class Reachability:
    """The reachable (mode, engine state) and their SOC intervals at each step boundary, up to the
    first blocked step (``blocked_step``: the first step k whose reachable states have no feasible
    transition; None: every step can be passed)."""

    soc_lo: np.ndarray  # (K + 1, n_modes·n_states): lower end of the reachable SOC interval, +inf where unreachable
    soc_hi: np.ndarray  # (K + 1, n_modes·n_states): upper end, −inf where unreachable
    blocked_step: int | None
    n_states: int  # engine states per mode (grid speeds, plus the off state)
    transitions_from_reachable: int  # at the blocked step: mechanically feasible transitions from reachable states (all fail the battery)

    def reachable(self, k: int) -> np.ndarray:
        """Boolean (n_modes·n_states): the (mode, engine state) reachable at step boundary k."""
        return self.soc_lo[k] <= self.soc_hi[k]

    def states(self, problem: DPProblem, k: int) -> list[dict]:
        """The reachable states at step boundary k: mode (1, 2), engine speed in rpm (None: off), SOC interval."""
        g = problem.grids
        out = []
        for s in np.flatnonzero(self.reachable(k)):
            mode, e = divmod(int(s), self.n_states)
            rpm = None if e >= g.n_on else float(g.engine_speed_radps[e] * RPM_PER_RADPS)
            out.append({"mode": mode + 1, "engine_speed_rpm": rpm, "soc": [float(self.soc_lo[k, s]), float(self.soc_hi[k, s])]})
        return out


def initial_states(problem: DPProblem, engine_on0: bool = False) -> np.ndarray:
    """The forward pass's initial (mode, engine state) rows: engine off (with the engine-off state and
    ``engine_on0`` False), else every grid speed (the forward pass picks its initial speed freely)."""
    g = problem.grids
    mode = int(problem.rule_modes[0]) if problem.rule_modes is not None else 0
    base = mode * g.n_states
    if g.engine_off and not engine_on0:
        return np.array([base + g.n_on])
    return base + np.arange(g.n_on)


def power_bounds(battery, soc_lo: np.ndarray, soc_hi: np.ndarray, soc_range) -> tuple[np.ndarray, np.ndarray]:
    """The least charge and the largest discharge power limits (W) over each SOC interval [lo, hi]:
    the limits at both ends and at every point of a fine SOC sample inside (step :data:`SOC_SAMPLE_STEP`)."""
    sample = np.arange(soc_range[0], soc_range[1] + SOC_SAMPLE_STEP, SOC_SAMPLE_STEP)
    s_lo, s_hi = battery.power_limits(sample)
    e_lo, e_hi = battery.power_limits(np.concatenate([soc_lo, soc_hi]))
    n = len(soc_lo)
    inside = (sample[None, :] >= soc_lo[:, None]) & (sample[None, :] <= soc_hi[:, None])
    p_lo = np.minimum(np.minimum(e_lo[:n], e_lo[n:]), np.where(inside, s_lo[None, :], np.inf).min(axis=1))
    p_hi = np.maximum(np.maximum(e_hi[:n], e_hi[n:]), np.where(inside, s_hi[None, :], -np.inf).max(axis=1))
    return p_lo, p_hi


def soc_window_power_bounds(problem: DPProblem) -> tuple[float, float]:
    """(min, max) battery power (W) anywhere in the SOC grid's range: the limits every search checks against."""
    g = problem.grids
    return tuple(float(v[0]) for v in power_bounds(problem.powertrain.battery, np.array([g.soc[0]]), np.array([g.soc[-1]]), (g.soc[0], g.soc[-1])))


@njit_cached()
def interval_images(power_w, col, n_sources, soc, cols, dt_per_capacity):
    """Per row: the least and the largest of :func:`splitsearch.dp.kernel.next_soc` at its source's
    two interval ends (``soc[col]`` and ``soc[col + n_sources]``, columns of ``cols`` whose power limits
    are open), the kernel's SOC arithmetic (Eqs. 2.12-2.13) row by row."""
    n = power_w.shape[0]
    a = np.empty(n)
    b = np.empty(n)
    for r in range(n):
        j = col[r]
        x, _ = next_soc(power_w[r], soc[j], cols, j, dt_per_capacity)
        y, _ = next_soc(power_w[r], soc[j + n_sources], cols, j + n_sources, dt_per_capacity)
        a[r], b[r] = min(x, y), max(x, y)
    return a, b


def step_images(problem: DPProblem, tr, soc_lo: np.ndarray, soc_hi: np.ndarray):
    """For each transition of ``tr`` from a reachable source: (row, next SOC interval) where it is
    feasible from some SOC of its source's interval (battery power limits and the SOC grid's range)."""
    g = problem.grids.soc
    reach = soc_lo <= soc_hi
    rows = np.flatnonzero(reach[tr.src])
    if rows.size == 0:
        return rows, rows.astype(float), rows.astype(float), 0
    src = tr.src[rows]
    power = np.ascontiguousarray(tr.battery_power_w[rows], dtype=float)
    sources = np.unique(src)
    p_lo, p_hi = power_bounds(problem.powertrain.battery, soc_lo[sources], soc_hi[sources], (g[0], g[-1]))
    where = np.searchsorted(sources, src)
    ok = (power >= p_lo[where] - POWER_TOL_W) & (power <= p_hi[where] + POWER_TOL_W)
    ends = np.concatenate([soc_lo[sources], soc_hi[sources]])
    cols = battery_columns(problem.powertrain.battery, ends)
    cols[P_LO], cols[P_HI] = -np.inf, np.inf
    a, b = interval_images(power, where.astype(np.int64), sources.size, ends, cols, problem.dt_per_capacity)
    ok &= (b >= g[0] - FEASIBLE_TOL) & (a <= g[-1] + FEASIBLE_TOL)
    keep = np.flatnonzero(ok)
    return rows[keep], np.maximum(a[keep], g[0]), np.minimum(b[keep], g[-1]), rows.size


def step_rows(problem: DPProblem, k: int):
    """Step k's transitions (:func:`splitsearch.dp.transitions.all_transitions`, no detail) and
    their destination rows and weights (:func:`splitsearch.dp.backward.speed_weights`); under
    ``next_speed`` the same rows and values assembled compiled
    (:func:`splitsearch.dp.transitions.backward_transitions`)."""
    if problem.grids.mg1_control == "next_speed":
        tr, (i0, i1, f, *_) = backward_transitions(problem, k)
        return tr, i0, i1, f
    tr = all_transitions(problem, k, detail=False)
    return (tr, *speed_weights(problem, tr))


def reachability_pass(problem: DPProblem, soc0: float, engine_on0: bool = False, progress=None) -> Reachability:
    """Propagate the reachable set forward from the initial state (module docstring) until a step has
    no feasible transition from it (``blocked_step``) or the cycle ends."""
    g = problem.grids
    n_rows = g.n_states * problem.n_modes
    n = problem.n_steps
    lo = np.full((n + 1, n_rows), np.inf)
    hi = np.full((n + 1, n_rows), -np.inf)
    start = initial_states(problem, engine_on0)
    lo[0, start] = hi[0, start] = float(soc0)
    blocked, n_from = None, 0
    v, rule = problem.speeds_mps, problem.rule_modes
    held: dict = {}  # a step's rows depend only on the cycle speeds at its ends (and the rule's modes): FTP75's stops repeat them
    for k in range(n):
        key = (v[k], v[k + 1]) + ((int(rule[k]), int(rule[k + 1])) if rule is not None else ())
        if key not in held:
            if len(held) >= HELD_STEPS:
                del held[next(iter(held))]  # the oldest
            held[key] = step_rows(problem, k)
        tr, i0, i1, f = held[key]
        rows, a, b, n_from = step_images(problem, tr, lo[k], hi[k])
        if rows.size == 0:
            blocked = k
            break
        dest = np.concatenate([i0[rows][f[rows] < 1.0], i1[rows][f[rows] > 0.0]])
        a2 = np.concatenate([a[f[rows] < 1.0], a[f[rows] > 0.0]])
        b2 = np.concatenate([b[f[rows] < 1.0], b[f[rows] > 0.0]])
        np.minimum.at(lo[k + 1], dest, a2)
        np.maximum.at(hi[k + 1], dest, b2)
        if progress and k % 50 == 0:
            progress(k / n)
    last = n if blocked is None else blocked
    return Reachability(lo[: last + 1], hi[: last + 1], blocked, g.n_states, n_from if blocked is not None else 0)
