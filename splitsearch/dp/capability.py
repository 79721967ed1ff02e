"""The physical proof at a blocked DP step: the wheel demand against what the powertrain can deliver.

At step k the cycle imposes the output node's motion (ω_out from v_k to v_k+1, its acceleration
and the road load at mid-step speed, :meth:`splitsearch.powertrain.step.StepModel.output_over_step`).
The **demand** is the torque the gear train must put on the output shaft (before the final drive)
for that motion: T_dem = J_out ω̇_out + T_road (J_out the vehicle's inertia at the output node,
Eq. 3.17); its power is T_dem ω̄_out.

The **maximum** is found by an exhaustive fine search, much finer than the DP's grids
(:class:`SearchResolution`), over every way a mode can run the step (two-DOF dynamics,
Eq. 3.4, both accelerations imposed):

* engine on -> on: start speed over the engine map's whole speed range (every 5 rpm and every DP
  grid speed), end speed within the engine-acceleration limit of it (every 100 rpm/s) — any
  start speed, since the previous step could have left the engine anywhere —, engine torque
  from closed throttle to full (1 % throttle steps and the DP's own throttles, the engine map at
  the start speed as the DP evaluates it), MG1 torque every 1 % of its peak, MG2 torque and the surplus solved;
* engine stopping (on -> off within the step) and cranking (off -> on, unfuelled) likewise;
* engine held at rest (with the DP's engine-off state): MG1 and MG2 torques every 1 % of their peaks.

Every candidate is checked against every limit the DP applies (Eq. 5.12): MG speeds at both ends
of the step, MG torques at mid-step speed, the engine's acceleration, and the battery power against
the battery's limits anywhere in the SOC grid's range (Eq. 2.10 for the MGs' electrical power). The
surplus X is the extra resisting torque the output could take (the friction brake would take it),
so the step is drivable where X ≥ 0 and the powertrain can deliver T_max = T_dem + X_max.

``max < demand``: **physical** (no operating point of the fine search, in any mode, delivers the
demand) with the limits binding at the best point. ``max ≥ demand``: **a grid or path effect**,
never physics; :func:`capability_at` then says which (the thesis mode rule, the DP's engine-speed
range, the reachable states and SOC at step k, or controls between the DP's grid points).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from splitsearch.dp.problem import DPProblem
from splitsearch.dp.reachability import Reachability, power_bounds, soc_window_power_bounds
from splitsearch.units import RADPS_PER_RPM, RPM_PER_RADPS

CHUNK_ELEMENTS = 400_000  # candidates per vectorised batch (memory: ~30 arrays of this size)
ACTIVE = 0.01  # a limit within 1 % of its range at the best point is named as binding
NEAR = 0.02  # a physical shortfall under 2 % of the demand is flagged as near the search's resolution


@dataclass(frozen=True)
class SearchResolution:
    """Lattice of the fine search (the DP's Table 5.2 grid: 50 rpm, 2.5 % throttle, 15 N·m MG1)."""

    engine_speed_rpm: float = 5.0
    engine_accel_rpm_per_s: float = 100.0
    throttle_step: float = 0.01
    mg_torque_fraction: float = 0.01  # of each MG's peak torque


@dataclass
class Candidates:
    """Engine-speed pairs of one mode and kind ('on', 'stop', 'crank', 'off') with their best surplus."""

    mode: int
    kind: str
    w0: np.ndarray
    w1: np.ndarray
    surplus_nm: np.ndarray  # best X per pair (−inf: no point within the limits)
    best: list  # per pair: (engine torque, MG1 torque, MG2 torque, battery power) at the best X, or None
    speed_ok: np.ndarray  # MG speed limits respected at both ends
    mg1_speed_ok: np.ndarray | None = None
    mg2_speed_ok: np.ndarray | None = None


@dataclass
class Capability:
    """The verdict at one step (module docstring); :meth:`to_dict` for JSON."""

    step: int
    time_s: float
    speed_mps: list
    demand_torque_nm: float
    demand_power_kw: float
    max_torque_nm: float
    max_power_kw: float
    physical: bool
    verdict: str  # "physical" or "grid or path effect"
    effect: str  # for a grid or path effect: which ("mode rule", "engine speed range", "grid", "path", "SOC")
    binding: list
    explanation: str
    best: dict = field(default_factory=dict)
    max_torque_nm_by_mode: dict = field(default_factory=dict)
    mode_notes: dict = field(default_factory=dict)  # per mode without any operating point: the limits that exclude them all

    def to_dict(self) -> dict:
        return asdict(self)

    def text(self) -> str:
        """One line: demand vs max in kW and N·m, the verdict and the binding limits."""
        return (f"wheel demand {self.demand_power_kw:.1f} kW ({self.demand_torque_nm:.0f} N·m at the output shaft) vs max "
                f"{_kw(self.max_power_kw)} ({_nm(self.max_torque_nm)}): {self.verdict}"
                + (f" ({self.effect})" if self.effect else "") + f"; binding: {', '.join(self.binding) or 'none'}; {self.explanation}")


def _kw(p):
    return f"{p:.1f} kW" if np.isfinite(p) else "none (no operating point within the limits)"


def _nm(t):
    return f"{t:.0f} N·m" if np.isfinite(t) else "-"


def demand(problem: DPProblem, k: int):
    """(output motion, T_dem in N·m, ω̄_out in rad/s) of step k: T_dem = J_out ω̇_out + T_road."""
    out = problem.steps[0].output_over_step(problem.speeds_mps[k], problem.speeds_mps[k + 1], problem.dt_s)
    return out, float(problem.powertrain.inertias[1] * out.accel_radps2 - out.torque_nm), out.mid_radps


# ------------------------------------------------------------------------------------ the search
def _lattice(lo, hi, step, extra=()):
    values = np.arange(lo, hi + 0.5 * step, step)
    values = np.concatenate([values[values <= hi + 1e-9], [hi], np.asarray(extra, dtype=float)])
    return np.unique(values[(values >= lo - 1e-9) & (values <= hi + 1e-9)])


def speed_lattice(problem: DPProblem, res: SearchResolution) -> np.ndarray:
    """The engine speeds the search starts from (rad/s): every ``res.engine_speed_rpm`` over the
    engine map's range, and the DP's grid speeds."""
    e = problem.powertrain.engine
    return _lattice(e.min_speed_radps, e.max_speed_radps, res.engine_speed_rpm * RADPS_PER_RPM, problem.grids.engine_speed_radps)


def engine_pairs(problem: DPProblem, res: SearchResolution):
    """(kind, w0, w1) arrays of every engine-speed pair the search tries (module docstring)."""
    pt, g, dt = problem.powertrain, problem.grids, problem.dt_s
    e_lo, e_hi = pt.engine.min_speed_radps, pt.engine.max_speed_radps
    lim = g.engine_accel_limit_radps2
    speeds = speed_lattice(problem, res)
    accels = _lattice(-lim, lim, res.engine_accel_rpm_per_s * RADPS_PER_RPM, [0.0])
    w0 = np.repeat(speeds, accels.size)
    w1 = w0 + dt * np.tile(accels, speeds.size)
    on = (w1 >= e_lo - 1e-9) & (w1 <= e_hi + 1e-9)
    pairs = [("on", w0[on], w1[on])]
    stop = speeds[speeds / dt <= lim + 1e-9]
    crank = speeds[speeds / dt <= lim + 1e-9]
    if g.engine_off:
        pairs += [("stop", stop, np.zeros_like(stop)), ("crank", np.zeros_like(crank), crank)]
    return pairs


def _mg_lattice(mg, res):
    peak = float(max(mg.max_torque_nm_vs_speed.max(), mg.max_gen_torque_nm_vs_speed.max()))
    return _lattice(-peak, peak, res.mg_torque_fraction * peak, [0.0])


def search_pairs(problem: DPProblem, mode: int, kind: str, w0, w1, p_bounds, res: SearchResolution, k: int) -> Candidates:
    """Best surplus X per engine-speed pair of one mode: engine torque scanned; for each, MG2's torque
    and X are affine in MG1's torque (rows 0-1 of Ω̇ = M T), so the MG torque limits give MG1's
    interval exactly and X is largest at one of its ends; where the battery power is out of its
    limits there, MG1's torque is scanned over the interval (1 % of its peak) instead.
    ``p_bounds``: (min, max) battery power, scalars or per pair."""
    pt, dt = problem.powertrain, problem.dt_s
    step = problem.steps[mode]
    out, _, _ = demand(problem, k)
    w1_0, w2_0 = step.mg_speeds(w0, out.start_radps)
    w1_1, w2_1 = step.mg_speeds(w1, out.end_radps)
    m1, m2 = step.mg_max_speed_radps
    ok1, ok2 = np.maximum(abs(w1_0), abs(w1_1)) <= m1, np.maximum(abs(w2_0), abs(w2_1)) <= m2
    speed_ok = ok1 & ok2
    thr = _lattice(0.0, 1.0, res.throttle_step, problem.grids.throttle)  # with the DP's own throttles
    if kind == "on":
        t_e = pt.engine.torque_from_throttle(thr[None, :], w0[:, None])
    elif kind == "stop":  # engine friction only: closed throttle to zero
        t_e = pt.engine.closed_throttle_torque(w0)[:, None] * np.linspace(1.0, 0.0, thr.size)[None, :]
    else:  # cranking, unfuelled
        t_e = np.zeros((w0.size, 1))
    p_lo, p_hi = (np.broadcast_to(np.asarray(b, dtype=float), w0.shape) for b in p_bounds)
    surplus = np.full(w0.size, -np.inf)
    best = [None] * w0.size
    r = np.flatnonzero(speed_ok)
    if not r.size:
        return Candidates(mode, kind, w0, w1, surplus, best, speed_ok, ok1, ok2)
    wm = (0.5 * (w1_0[r] + w1_1[r]), 0.5 * (w2_0[r] + w2_1[r]))
    free = 2 if step.solvable(3, 1) else 3  # the MG whose torque is scanned (node index); the other's and X are solved
    mgs = (pt.mg1, pt.mg2) if free == 2 else (pt.mg2, pt.mg1)
    wf, wo = (wm[0], wm[1]) if free == 2 else (wm[1], wm[0])
    lo_f, hi_f = (np.broadcast_to(v, r.shape)[:, None] for v in mgs[0].torque_limits(wf))
    lo_o, hi_o = (np.broadcast_to(v, r.shape)[:, None] for v in mgs[1].torque_limits(wo))
    line = _mg_line(step, out, ((w1 - w0) / dt)[r][:, None], t_e[r], free)
    tf_lo, tf_hi = _free_interval(line, lo_f, hi_f, lo_o, hi_o)
    pair, col = np.nonzero(tf_lo <= tf_hi)
    (a, b, ax, bx) = (v[pair, col] for v in line)
    tf = np.where(bx >= 0, tf_hi[pair, col], tf_lo[pair, col])  # the end of the interval with the largest X
    x, power = _at(mgs, step, wf[pair], wo[pair], tf, a, b, ax, bx, p_lo[r][pair], p_hi[r][pair])
    scan = np.flatnonzero(~np.isfinite(x))
    if scan.size:  # the battery binds at the best end: scan the free MG's torque over the interval
        x_s, t_s, p_s = _scan(mgs, step, res, wf[pair[scan]], wo[pair[scan]], tf_lo[pair[scan], col[scan]], tf_hi[pair[scan], col[scan]],
                              a[scan], b[scan], ax[scan], bx[scan], p_lo[r][pair[scan]], p_hi[r][pair[scan]])
        x[scan], tf[scan], power[scan] = x_s, t_s, p_s
    to = a + b * tf
    t1, t2 = (tf, to) if free == 2 else (to, tf)
    _keep_best(surplus, best, r, pair, x, t_e[r][pair, col], t1, t2, power)
    return Candidates(mode, kind, w0, w1, surplus, best, speed_ok, ok1, ok2)


def _mg_line(step, out, a_e, t_e, free: int):
    """(other MG's torque, X) = (a + b T_free, ax + bx T_free) from rows 0-1 of Ω̇ = M T (both
    accelerations imposed), ``free`` the node (2: MG1, 3: MG2) whose torque is scanned."""
    M = step.M
    other = 5 - free
    r0 = a_e - M[0, 0] * t_e - M[0, 1] * out.torque_nm
    r1 = out.accel_radps2 - M[1, 0] * t_e - M[1, 1] * out.torque_nm
    t_0, e_0 = step.solve_rows(other, 1, r0, r1)  # the other MG's torque and the extra torque on the output node (−X), T_free = 0
    t_1, e_1 = step.solve_rows(other, 1, r0 - M[0, free], r1 - M[1, free])  # ... at T_free = 1 N·m
    return t_0, t_1 - t_0, -e_0, -(e_1 - e_0)


def _free_interval(line, lo_f, hi_f, lo_o, hi_o):
    """Free-MG torques within its limits whose other-MG torque is within the other's (an interval, possibly empty)."""
    a, b = line[0], line[1]
    flat = np.abs(b) < 1e-12
    safe = np.where(flat, 1.0, b)
    u, v = (lo_o - a) / safe, (hi_o - a) / safe
    inside = (a >= lo_o - 1e-9) & (a <= hi_o + 1e-9)
    lo = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(u, v))
    hi = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(u, v))
    return np.maximum(lo_f, lo), np.minimum(hi_f, hi)


def _at(mgs, step, wf, wo, tf, a, b, ax, bx, p_lo, p_hi):
    """X (−inf where the battery power is out of [p_lo, p_hi]) and the battery power at free-MG torque ``tf``."""
    power = mgs[0].electrical_power(wf, tf) + mgs[1].electrical_power(wo, a + b * tf) + step.accessory_power_w
    ok = (power >= p_lo - 1e-9) & (power <= p_hi + 1e-9)
    return np.where(ok, ax + bx * tf, -np.inf), power


def _scan(mgs, step, res, wf, wo, lo, hi, a, b, ax, bx, p_lo, p_hi):
    """The best X over free-MG torques every ``mg_torque_fraction`` of its peak within [lo, hi] (and both ends)."""
    lattice = _mg_lattice(mgs[0], res)
    n = lattice.size + 2
    best_x, best_t, best_p = np.full(lo.size, -np.inf), lo.copy(), np.zeros(lo.size)
    per = max(1, CHUNK_ELEMENTS // n)
    for s in range(0, lo.size, per):
        sl = slice(s, s + per)
        t1 = np.concatenate([lo[sl, None], hi[sl, None], np.clip(lattice[None, :], lo[sl, None], hi[sl, None])], axis=1)
        x, p = _at(mgs, step, wf[sl, None], wo[sl, None], t1, a[sl, None], b[sl, None], ax[sl, None], bx[sl, None],
                   p_lo[sl, None], p_hi[sl, None])
        j = np.argmax(x, axis=1)
        rows = np.arange(t1.shape[0])
        best_x[sl], best_t[sl], best_p[sl] = x[rows, j], t1[rows, j], p[rows, j]
    return best_x, best_t, best_p


def search_locked(problem: DPProblem, mode: int, p_bounds, res: SearchResolution, k: int) -> Candidates:
    """Engine held at rest (one DOF, :attr:`ModeMatrices.M_locked`): MG1 and MG2 torques scanned, X solved."""
    pt = problem.powertrain
    step = problem.steps[mode]
    out, _, _ = demand(problem, k)
    ML = step.M_locked
    zero = np.zeros(1)
    w1_0, w2_0 = step.mg_speeds(0.0, out.start_radps)
    w1_1, w2_1 = step.mg_speeds(0.0, out.end_radps)
    m1, m2 = step.mg_max_speed_radps
    ok1, ok2 = np.array([max(abs(w1_0), abs(w1_1)) <= m1]), np.array([max(abs(w2_0), abs(w2_1)) <= m2])
    speed_ok = ok1 & ok2
    surplus, best = np.full(1, -np.inf), [None]
    if speed_ok[0]:
        wm1, wm2 = 0.5 * (w1_0 + w1_1), 0.5 * (w2_0 + w2_1)
        lo1, hi1 = pt.mg1.torque_limits(wm1)
        lo2, hi2 = pt.mg2.torque_limits(wm2)
        t1, t2 = np.meshgrid(_mg_lattice(pt.mg1, res), _mg_lattice(pt.mg2, res), indexing="ij")
        t1, t2 = t1.ravel(), t2.ravel()
        ok = (t1 >= lo1 - 1e-9) & (t1 <= hi1 + 1e-9) & (t2 >= lo2 - 1e-9) & (t2 <= hi2 + 1e-9)
        t1, t2 = t1[ok], t2[ok]
        extra = (out.accel_radps2 - ML[1, 1] * out.torque_nm - ML[1, 2] * t1 - ML[1, 3] * t2) / ML[1, 1]
        power = pt.mg1.electrical_power(wm1, t1) + pt.mg2.electrical_power(wm2, t2) + step.accessory_power_w
        p_lo, p_hi = (float(np.min(b)) if np.ndim(b) else float(b) for b in p_bounds)
        x = np.where((power >= p_lo - 1e-9) & (power <= p_hi + 1e-9), -extra, -np.inf)
        _keep_best(surplus, best, np.zeros(1, dtype=int), np.zeros(x.size, dtype=int), x, np.zeros(x.size), t1, t2, power)
    return Candidates(mode, "off", zero, zero, surplus, best, speed_ok, ok1, ok2)


def _keep_best(surplus, best, rows, which, x, t_e, t1, t2, power):
    """Per pair ``rows[which]``, keep the largest ``x`` and its torques and battery power."""
    if not x.size:
        return
    order = np.lexsort((-x, which))  # per pair, the largest x first
    first = order[np.r_[True, which[order][1:] != which[order][:-1]]]
    first = first[np.isfinite(x[first])]
    for i in first:
        row = rows[which[i]]
        if x[i] > surplus[row]:
            surplus[row] = x[i]
            best[row] = (float(t_e[i]), float(t1[i]), float(t2[i]), float(power[i]))


# ------------------------------------------------------------------------------------ the verdict
def search_all(problem: DPProblem, k: int, res: SearchResolution, p_bounds) -> list[Candidates]:
    """Every mode, every engine kind (the off state only where the DP has it)."""
    found = []
    for mode in range(problem.n_modes):
        for kind, w0, w1 in engine_pairs(problem, res):
            found.append(search_pairs(problem, mode, kind, w0, w1, p_bounds, res, k))
        if problem.grids.engine_off:
            found.append(search_locked(problem, mode, p_bounds, res, k))
    return found


def _best(cands: list[Candidates], keep=None):
    """(surplus, candidate set, pair index) of the largest surplus over ``cands`` (pairs where ``keep``)."""
    top = (-np.inf, None, -1)
    for c in cands:
        x = c.surplus_nm if keep is None else np.where(keep(c), c.surplus_nm, -np.inf)
        if x.size and x.max() > top[0]:
            i = int(np.argmax(x))
            top = (float(x[i]), c, i)
    return top


def _point(problem: DPProblem, c: Candidates, i: int, k: int) -> dict:
    if c is None:
        return {}
    t_e, t1, t2, p = c.best[i]
    on0, on1 = c.kind in ("on", "stop"), c.kind in ("on", "crank")
    return {"mode": c.mode + 1, "engine": c.kind, "engine_speed_start_rpm": float(c.w0[i] * RPM_PER_RADPS) if on0 else None,
            "engine_speed_end_rpm": float(c.w1[i] * RPM_PER_RADPS) if on1 else None, "engine_torque_nm": t_e,
            "mg1_torque_nm": t1, "mg2_torque_nm": t2, "battery_power_kw": p / 1e3}


def binding_limits(problem: DPProblem, c: Candidates | None, i: int, k: int, p_hi_w: float, cands: list[Candidates]) -> list[str]:
    """The limits active (within :data:`ACTIVE`) at the best point, or, where no point respects the
    limits at all, the MG speed limits when they exclude every engine speed."""
    pt, g = problem.powertrain, problem.grids
    if c is None:
        if not any(x.speed_ok.any() for x in cands):
            return [f"{name}_speed (over its top speed at every engine speed)" for name, attr in
                    (("mg1", "mg1_speed_ok"), ("mg2", "mg2_speed_ok")) if not any(getattr(x, attr).any() for x in cands)] or [
                "mg1_speed and mg2_speed (no engine speed keeps both MGs within their top speeds)"]
        return ["MG torque and battery power limits (no operating point within them at any engine speed)"]
    t_e, t1, t2, p = c.best[i]
    step = problem.steps[c.mode]
    out, _, _ = demand(problem, k)
    w0, w1 = c.w0[i], c.w1[i]
    (m1_0, m2_0), (m1_1, m2_1) = step.mg_speeds(w0, out.start_radps), step.mg_speeds(w1, out.end_radps)
    lo1, hi1 = pt.mg1.torque_limits(0.5 * (m1_0 + m1_1))
    lo2, hi2 = pt.mg2.torque_limits(0.5 * (m2_0 + m2_1))
    peak1, peak2 = float(pt.mg1.max_torque_nm_vs_speed.max()), float(pt.mg2.max_torque_nm_vs_speed.max())
    found = []
    if c.kind == "on" and t_e >= pt.engine.max_torque(w0) * (1 - ACTIVE):
        found.append(f"engine torque (full throttle, {t_e:.0f} N·m at {w0 * RPM_PER_RADPS:.0f} rpm)")
    for name, t, lo, hi, peak in (("MG1", t1, lo1, hi1, peak1), ("MG2", t2, lo2, hi2, peak2)):
        if min(hi - t, t - lo) <= ACTIVE * peak:
            found.append(f"{name} torque ({t:.0f} N·m, limit {hi if hi - t < t - lo else lo:.0f})")
    if p >= p_hi_w - ACTIVE * abs(p_hi_w):
        found.append(f"battery discharge power ({p / 1e3:.1f} kW)")
    for name, a, b, top in (("MG1", m1_0, m1_1, step.mg_max_speed_radps[0]), ("MG2", m2_0, m2_1, step.mg_max_speed_radps[1])):
        if max(abs(a), abs(b)) >= top * (1 - ACTIVE):
            found.append(f"{name} speed ({max(abs(a), abs(b)) * RPM_PER_RADPS:.0f} rpm)")
    if c.kind == "on" and abs(w1 - w0) / problem.dt_s >= g.engine_accel_limit_radps2 * (1 - ACTIVE):
        found.append("engine acceleration")
    if c.kind == "on" and max(w0, w1) >= pt.engine.max_speed_radps * (1 - ACTIVE / 10):
        found.append(f"engine top speed ({pt.engine.max_speed_radps * RPM_PER_RADPS:.0f} rpm)")
    return found


def capability_at(problem: DPProblem, k: int, reach: Reachability | None = None, res: SearchResolution | None = None) -> Capability:
    """The verdict at step k (module docstring): demand vs the fine search's maximum; where the
    maximum meets the demand, which grid or path effect blocked the DP (``reach``: the reachable
    states at k, from :func:`splitsearch.dp.reachability.reachability_pass`)."""
    res = res or SearchResolution()
    out, t_dem, w_out = demand(problem, k)
    p_lo, p_hi = soc_window_power_bounds(problem)
    cands = search_all(problem, k, res, (p_lo, p_hi))
    x, c, i = _best(cands)
    t_max = t_dem + x
    physical = not x >= 0.0
    by_mode = {str(m + 1): t_dem + _best([c_ for c_ in cands if c_.mode == m])[0] for m in range(problem.n_modes)}
    notes = {m: "; ".join(binding_limits(problem, None, -1, k, p_hi, [c_ for c_ in cands if c_.mode == int(m) - 1]))
             for m, t in by_mode.items() if not np.isfinite(t)}
    effect, why = "", ""
    if physical:
        why = ("no operating point of the fine search within every limit, in any mode" if c is None else
               f"the best operating point of the fine search (mode {c.mode + 1}, engine {c.kind}) falls short by {-x:.0f} N·m")
        if c is not None and -x < NEAR * abs(t_dem):
            why += f" (within {NEAR:.0%} of the demand: near the search's resolution, a finer search could still meet it)"
    else:
        effect, why = classify(problem, k, cands, reach, res, (p_lo, p_hi))
    return Capability(
        step=k, time_s=float(k * problem.dt_s), speed_mps=[float(problem.speeds_mps[k]), float(problem.speeds_mps[k + 1])],
        demand_torque_nm=t_dem, demand_power_kw=t_dem * w_out / 1e3, max_torque_nm=float(t_max),
        max_power_kw=float(t_max * w_out / 1e3) if np.isfinite(t_max) else float("-inf"),
        physical=physical, verdict="physical" if physical else "grid or path effect", effect=effect,
        binding=binding_limits(problem, c, i, k, p_hi, cands), explanation=why, best=_point(problem, c, i, k),
        max_torque_nm_by_mode=by_mode, mode_notes=notes,
    )


def _in_grid_range(problem: DPProblem):
    w = problem.grids.engine_speed_radps
    inside = lambda s: (s >= w[0] - 1e-9) & (s <= w[-1] + 1e-9)  # noqa: E731
    return lambda c: ((c.kind in ("crank", "off")) | inside(c.w0)) & ((c.kind in ("stop", "off")) | inside(c.w1))


def _on_grid(problem: DPProblem, speeds):
    w = problem.grids.engine_speed_radps
    return np.abs(np.asarray(speeds)[:, None] - w[None, :]).min(axis=1) <= 1e-9 if np.size(speeds) else np.zeros(0, bool)


def classify(problem: DPProblem, k: int, cands: list[Candidates], reach: Reachability | None, res, p_bounds) -> tuple[str, str]:
    """Which grid or path effect blocks step k when the fine search meets the demand."""
    g = problem.grids
    if problem.rule_modes is not None:
        prescribed = int(problem.rule_modes[k])
        x, c, _ = _best([c_ for c_ in cands if c_.mode == prescribed])
        if x < 0:
            return "mode rule", (f"the thesis mode rule prescribes mode {prescribed + 1} at this step, which cannot deliver the demand; "
                                 "another mode can")
        cands = [c_ for c_ in cands if c_.mode == prescribed]
    in_range = _in_grid_range(problem)
    x, c, i = _best(cands, in_range)
    if x < 0:
        x_all, c_all, i_all = _best(cands)
        speeds = [s * RPM_PER_RADPS for s in (c_all.w0[i_all], c_all.w1[i_all]) if s > 0]
        return "engine speed range", (f"only engine speeds outside the DP grid's {g.engine_speed_radps[0] * RPM_PER_RADPS:.0f}-"
                                      f"{g.engine_speed_radps[-1] * RPM_PER_RADPS:.0f} rpm deliver the demand "
                                      f"(e.g. {', '.join(f'{s:.0f}' for s in speeds)} rpm in mode {c_all.mode + 1}; the engine runs "
                                      f"{problem.powertrain.engine.min_speed_radps * RPM_PER_RADPS:.0f}-{problem.powertrain.engine.max_speed_radps * RPM_PER_RADPS:.0f} "
                                      "rpm: widen the vehicle file's [ddp] engine_speed_rpm to let the DP use them)")
    grid_start = lambda c_: in_range(c_) & ((c_.kind in ("crank", "off")) | _on_grid(problem, c_.w0))  # noqa: E731
    x_grid, c_grid, i_grid = _best(cands, grid_start)
    if x_grid < 0:
        return "grid", (f"only from engine speeds the DP grid does not hold (e.g. {c.w0[i] * RPM_PER_RADPS:.1f} rpm in mode "
                        f"{c.mode + 1}); from every grid speed the fine search falls short by {-x_grid:.0f} N·m or more")
    if reach is None:
        return "grid or path", "the fine search meets the demand from a grid state; the reachable states were not computed"
    return _reachable_effect(problem, k, cands, reach, res, grid_start, p_bounds)


def _state_of(problem: DPProblem, c: Candidates) -> np.ndarray:
    """The DP state row (mode·n_states + engine state) each pair starts from (−1: not a grid state)."""
    g = problem.grids
    if c.kind in ("crank", "off"):
        return np.full(c.w0.size, c.mode * g.n_states + g.n_on if g.engine_off else -1)
    d = np.abs(c.w0[:, None] - g.engine_speed_radps[None, :])
    e = d.argmin(axis=1)
    return np.where(d.min(axis=1) <= 1e-9, c.mode * g.n_states + e, -1)


def _reachable_effect(problem: DPProblem, k: int, cands, reach: Reachability, res, grid_start, p_bounds) -> tuple[str, str]:
    """Grid effect (a reachable state can deliver with controls between the DP's grid points), SOC
    (the reachable engine states could, at a SOC the path did not keep) or path (only unreachable states can)."""
    pt = problem.powertrain
    g = problem.grids
    reachable = reach.reachable(k) if k < len(reach.soc_lo) else np.zeros(g.n_states * problem.n_modes, bool)
    best_full, best_soc = (-np.inf, None, -1), (-np.inf, None, -1)
    for c in cands:
        rows = _state_of(problem, c)
        mine = np.flatnonzero(grid_start(c) & (rows >= 0) & np.isin(rows, np.flatnonzero(reachable)))
        if not mine.size:
            continue
        sub = c.surplus_nm[mine]
        if sub.max() > best_full[0]:
            best_full = (float(sub.max()), c, int(mine[np.argmax(sub)]))
        lo, hi = power_bounds(pt.battery, reach.soc_lo[k][rows[mine]], reach.soc_hi[k][rows[mine]], (g.soc[0], g.soc[-1]))
        again = (search_locked(problem, c.mode, (lo, hi), res, k) if c.kind == "off"
                 else search_pairs(problem, c.mode, c.kind, c.w0[mine], c.w1[mine], (lo, hi), res, k))
        if again.surplus_nm.max() > best_soc[0]:
            j = int(np.argmax(again.surplus_nm))
            best_soc = (float(again.surplus_nm[j]), again, j)
    if best_soc[0] >= 0:
        p = _point(problem, best_soc[1], best_soc[2], k)
        return "grid", (f"from a reachable state the fine search delivers the demand with controls between the DP's grid points "
                        f"(mode {p['mode']}, engine {p['engine']} {_rpm(p['engine_speed_start_rpm'])} -> {_rpm(p['engine_speed_end_rpm'])}, "
                        f"engine {p['engine_torque_nm']:.0f} N·m, MG1 {p['mg1_torque_nm']:.0f} N·m, MG2 {p['mg2_torque_nm']:.0f} N·m)")
    if best_full[0] >= 0:
        return "SOC", ("the reachable engine states could deliver the demand at another SOC, but the SOC reachable by this step "
                       "limits the battery power (the SOC was exhausted earlier on every path)")
    x, c, i = _best(cands, grid_start)
    p = _point(problem, c, i, k)
    row = int(_state_of(problem, c)[i])
    ever = np.flatnonzero(reach.soc_lo[: k + 1, row] <= reach.soc_hi[: k + 1, row])
    in_mode = (reach.soc_lo[: k + 1, c.mode * g.n_states:(c.mode + 1) * g.n_states]
               <= reach.soc_hi[: k + 1, c.mode * g.n_states:(c.mode + 1) * g.n_states]).any(axis=1)
    history = (f"that state was last reachable at step {int(ever[-1])}" if ever.size else
               f"mode {c.mode + 1} was last reachable at step {int(np.flatnonzero(in_mode)[-1])}" if in_mode.any() else
               f"no path reaches mode {c.mode + 1} by this step (no synchronous shift on any path)")
    if in_mode.any() and not in_mode[k]:  # why the paths left the mode: could it drive the step where they did?
        j = int(np.flatnonzero(in_mode)[-1])
        _, t_dem_j, _ = demand(problem, j)
        x_j = _best([search_pairs(problem, c.mode, kind, w0, w1, p_bounds, res, j) for kind, w0, w1 in engine_pairs(problem, res)]
                    + ([search_locked(problem, c.mode, p_bounds, res, j)] if g.engine_off else []))[0]
        history += (f"; mode {c.mode + 1} was left at step {j} ({problem.speeds_mps[j]:.2f} -> {problem.speeds_mps[j + 1]:.2f} m/s), whose "
                    f"demand of {t_dem_j:.0f} N·m it cannot deliver (max {t_dem_j + x_j:.0f} N·m: physical there), and no path shifted back")
        if not x_j < 0:
            history = history.replace(f"it cannot deliver (max {t_dem_j + x_j:.0f} N·m: physical there)", f"it could deliver (max {t_dem_j + x_j:.0f} N·m)")
    return "path", (f"only states not reachable by this step deliver the demand (e.g. mode {p['mode']}, engine {p['engine']} at "
                    f"{_rpm(p['engine_speed_start_rpm'])}): {history}")


def _rpm(v):
    return "off" if v is None else f"{v:.0f} rpm"
