"""The SOC-independent transitions of one DP step (thesis section 5.1, Eqs. 5.10 and 5.12).

For a step from t_k to t_k+1 the cycle gives the output motion; for every engine-speed state and
control the step model (:class:`splitsearch.powertrain.step.StepModel`) gives the MG2 torque and
the engine acceleration from the two-DOF dynamics, every speed at both ends and mid-step, the
limits and the power terms. Engine-off transitions: off → off holds the engine at rest (a one-way
clutch: the engine shaft is an extra constraint, one DOF left); off → on cranks the unfuelled
engine with MG1 and lands on the speed grid; on → off stops the engine within the step, its
torque (≤ 0, friction and clutch) found from the dynamics with ω̇_e = −ω_e/Δt.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from splitsearch.dp.engine_off import step_off_rows
from splitsearch.dp.landing import assemble_mode, grid_landing
from splitsearch.dp.problem import DPProblem


_ROW_FIELDS = ("src", "throttle_idx", "mg1_idx", "kind", "dest_speed", "fuel_g", "battery_power_w")
DETAIL = ("t_e", "t1", "t2", "t_brake", "w_e_mid", "w1_mid", "w2_mid")  # a transition's torques and mid-step speeds (``detail``)


class TransitionKind(IntEnum):
    """What a transition does to the engine."""

    ON_ON = 0  # running -> running (fuelled)
    OFF_OFF = 1  # held at rest by the one-way clutch
    CRANK = 2  # off -> on, cranked unfuelled by MG1
    STOP = 3  # on -> off within the step

    @staticmethod
    def ends_on(kind):
        """Whether the engine runs at the end of the step (elementwise)."""
        return (kind == TransitionKind.ON_ON) | (kind == TransitionKind.CRANK)


@dataclass
class StepTransitions:
    """All mechanically feasible transitions of one step, independent of SOC (flat arrays)."""

    src: np.ndarray  # source engine-speed state (0..n_on-1 on, n_on = off)
    throttle_idx: np.ndarray  # -1 where the throttle is not used (engine off / cranking / stopping)
    mg1_idx: np.ndarray  # MG1 grid index (engine off or stopping: G + i where MG2 takes grid value i and MG1 is solved; 2G: brake only);
    # with mg1_control next_speed, on->on and cranking: the next engine-speed index
    kind: np.ndarray  # TransitionKind values
    dest_speed: np.ndarray  # next engine speed (rad/s), 0 for off
    fuel_g: np.ndarray
    battery_power_w: np.ndarray  # MG electrical power + accessories (W, > 0 discharging)
    detail: dict = field(default_factory=dict)  # torques and speeds, for trajectories and audits
    dest_mode: np.ndarray | None = None  # mode after the step (dual-mode designs); None: all 0
    prepared: tuple | None = None  # the backward pass's (kernel inputs, pruning groups), kept with a cached step (dp.backward.StepCache)


class _Batches:
    """Candidate transitions queued batch by batch, then checked and costed together by the step model."""

    def __init__(self, step, out):
        self.step, self.out, self.parts = step, out, []

    def add(self, src, thr, mg1i, kind, w_e0, w_e1, t_e, t1, t2, t_brake, fuel_on, fuel_gps=None, power_w=None):
        """Queue candidates; ``fuel_gps`` (their fuel rates, when known) marks them as already checked
        against every limit (:func:`limits_ok`), so :meth:`check` only costs them; ``power_w`` (with
        ``fuel_gps``: their battery power, when known) leaves the step model nothing to evaluate for them."""
        self.parts.append((src, thr, mg1i, int(kind), w_e0, w_e1, t_e, t1, t2, t_brake, bool(fuel_on), fuel_gps, power_w))

    def check(self, dt: float, detail: bool = True) -> StepTransitions:
        """Eq. (5.12) on every candidate not checked yet (:func:`limits_ok`); fuel and battery power
        of those kept (and, with ``detail``, their torques and mid-step speeds). The batches the step
        model must evaluate are evaluated together, as one array (every figure is elementwise, so
        the values are those of one evaluation per batch; a step's six or so small batches cost a
        sixth of the whole-array operations), and the rows keep the batches' order."""
        parts = [(src, thr, mg1i, kind, [_full(x, np.shape(src)) for x in (src, thr, mg1i, w_e0, w_e1, t_e, t1, t2, t_brake)],
                  fuel_on, fuel, power)
                 for src, thr, mg1i, kind, w_e0, w_e1, t_e, t1, t2, t_brake, fuel_on, fuel, power in self.parts]
        # one evaluation of everything the step model must give: the unchecked batches, and the checked
        # ones whose battery power or (with detail) torques are not known
        todo = [i for i, p in enumerate(parts) if p[6] is None or p[7] is None or detail]
        state, kept = None, {}
        if todo:
            cols = [np.concatenate([parts[i][4][c] for i in todo]) for c in range(9)]
            state = self.step.evaluate(self.out, *cols[3:])
            unchecked = np.concatenate([np.full(parts[i][4][0].size, parts[i][6] is None) for i in todo])
            ok = np.flatnonzero(~unchecked | limits_ok(state))
            state = state.subset(ok)
            at = np.cumsum([0] + [parts[i][4][0].size for i in todo])
            cut = np.searchsorted(ok, at)  # each batch's kept rows: ok[cut[n]:cut[n + 1]] - at[n]
            fuelled = np.concatenate([np.full(cut[n + 1] - cut[n], parts[i][5] and parts[i][6] is None) for n, i in enumerate(todo)])
            rate = np.zeros(ok.size)
            if fuelled.any():
                pick = np.flatnonzero(fuelled)
                rate[pick] = state.subset(pick).fuel_rate_gps()
            power = state.battery_power_w()
            figures = [power, rate] + ([state.engine_torque_nm, state.mg1_torque_nm, state.mg2_torque_nm, state.brake_torque_nm,
                                        state.engine_mid_radps, state.mg1_mid_radps, state.mg2_mid_radps] if detail else [])
            figures = [_full(x, ok.shape) for x in figures]
            for n, i in enumerate(todo):
                a, b = cut[n], cut[n + 1]
                kept[i] = (ok[a:b] - at[n], [x[a:b] for x in figures])
        out = []
        for i, (src, thr, mg1i, kind, arrays, fuel_on, fuel, power) in enumerate(parts):
            if i in kept:
                rows, figures = kept[i]
                if fuel is None:
                    arrays = [x[rows] for x in arrays]
                    fuel = figures[1] if fuel_on else np.zeros(rows.size)
                power = figures[0] if power is None else power
                extra = figures[2:]
            else:
                extra = []
            n = arrays[0].size
            out.append([arrays[0], arrays[1], arrays[2], np.full(n, kind), arrays[4], np.where(fuel_on, fuel, 0.0), power] + list(extra))
        cat = [np.concatenate(c) for c in zip(*out)]
        src, thr, mg1i, kinds, w_e1, fuel, power = cat[:7]
        return StepTransitions(
            src=src, throttle_idx=thr, mg1_idx=mg1i, kind=kinds, dest_speed=w_e1, fuel_g=fuel * dt, battery_power_w=power,
            detail=dict(zip(DETAIL, cat[7:])) if detail else {},
        )


def _full(x, shape):
    """``x`` as an array of ``shape`` (np.broadcast_to, skipped where it already is one: a step
    checks some fifty arrays, most of them already whole)."""
    return x if isinstance(x, np.ndarray) and x.shape == shape else np.broadcast_to(x, shape)


def limits_ok(s) -> np.ndarray:
    """Eq. (5.12) for a step state (any shape): MG speeds at both ends and MG torques at mid-step speed
    within their limits, and a friction brake that only brakes."""
    w1_max, w2_max = s.model.mg_max_speed_radps
    lo1, hi1 = s.mg1_limits_nm
    lo2, hi2 = s.mg2_limits_nm
    braking = s.brake_torque_nm < 0  # MG2 at its regeneration limit: judged at the speed mg2_with_brake used
    t1, t2 = s.mg1_torque_nm, s.mg2_torque_nm
    return (
        (s.mg1_peak_speed_radps <= w1_max)
        & (s.mg2_peak_speed_radps <= w2_max)
        & (t1 >= lo1 - 1e-9) & (t1 <= hi1 + 1e-9)
        & ((t2 >= lo2 - 1e-9) | braking) & ((t2 <= hi2 + 1e-9) | braking)  # braking: judged by the brake rule (either sign of MG2)
        & (s.brake_torque_nm <= 1e-9)
    )


def stage_transitions(problem: DPProblem, k: int, source_speeds=None, from_off: bool | None = None, mode: int = 0,
                      detail: bool = True, compiled: bool = True, on_on: bool = True) -> StepTransitions:
    """The SOC-independent part of step k for every engine-speed state and control (vectorised).

    Each transition is checked against Eq. (5.12): engine speed within its grid, |ω̇_e| within
    the limit, MG speeds at both ends of the step and MG torques (at mid-step speed) within
    their limits, and a friction-brake torque that only brakes. ``compiled``: the on -> on landing
    rows from the grid's speeds by :mod:`splitsearch.dp.landing` (bit-identical; False: the step
    model's numpy path, the reference). ``on_on=False``: without the on -> on rows.
    """
    g, dt = problem.grids, problem.dt_s
    step = problem.steps[mode]
    out = step.output_over_step(problem.speeds_mps[k], problem.speeds_mps[k + 1], dt)
    on_speeds = g.engine_speed_radps if source_speeds is None else np.atleast_1d(np.asarray(source_speeds, dtype=float))
    from_off = g.engine_off if from_off is None else (from_off and g.engine_off)
    # engine torque at each (source speed, throttle): the grid's is computed once per problem
    t_e_grid = (problem.grid_engine_torque_nm if source_speeds is None
                else problem.powertrain.engine.torque_from_throttle(g.throttle[None, :], on_speeds[:, None]))
    batches = _Batches(step, out)
    if on_on and g.mg1_control == "next_speed":
        _on_to_on_landing(problem, step, out, on_speeds, t_e_grid, batches, source_speeds is None, compiled)
    elif on_on:
        _on_to_on_torque_grid(problem, step, out, on_speeds, t_e_grid, batches)
    stopping = g.engine_off and len(on_speeds) > 0
    if compiled and g.mg1_control == "next_speed" and (from_off or stopping):
        # the engine-off rows by one compiled pass (dp.engine_off), after the on -> on rows
        rows = step_off_rows(problem, step, out, on_speeds, from_off, stopping)
        off = StepTransitions(src=rows[0], throttle_idx=np.full(rows[0].size, -1), mg1_idx=rows[1], kind=rows[2], dest_speed=rows[3],
                              fuel_g=np.zeros(rows[0].size), battery_power_w=rows[4],
                              detail=dict(zip(DETAIL, rows[5:])) if detail else {})
        if not batches.parts:
            return off
        on = batches.check(dt, detail)
        return StepTransitions(*(np.concatenate([getattr(on, f), getattr(off, f)]) for f in _ROW_FIELDS),
                               detail={k: np.concatenate([on.detail[k], off.detail[k]]) for k in on.detail})
    if from_off:
        _from_off(problem, step, out, batches)
    if stopping:
        _stopping(problem, step, out, on_speeds, batches)
    return batches.check(dt, detail)


def _on_to_on_landing(problem, step, out, on_speeds, t_e_grid, batches, grid_sources: bool, compiled: bool = True):
    """On -> on, throttle x next grid engine speed from every on state; MG1 and MG2 torques from
    rows 0 and 1 of Ω̇ = M T (engine and output accelerations imposed), so the engine lands exactly
    on the grid; MG1's torque is checked against its limits like any other.

    The candidates are (source, throttle, next speed) with the speeds depending only on the
    (source, next speed) pair: speeds, speed limits and torque limits are evaluated per pair and
    broadcast over the throttle, and the fuel of grid sources comes from the problem's step-independent
    table (:attr:`DPProblem.landing_fuel_gps`). Same arithmetic elementwise as one flat evaluation,
    rows in the same (source, throttle, next speed) order."""
    g, dt = problem.grids, problem.dt_s
    w = g.engine_speed_radps
    on_grid = grid_sources or bool(np.isin(on_speeds, w).all())  # a forward trace's engine speed is a grid speed
    if on_grid and compiled:  # the same rows, bit for bit, from the compiled chain (dp.landing)
        sources = None if grid_sources else np.searchsorted(w, on_speeds)
        src, thr_i, nxt, t1, t2, t_brake, fuel, power = grid_landing(problem, step, out, sources)
        H = t_e_grid.shape[1]
        batches.add(src, thr_i, nxt, TransitionKind.ON_ON, on_speeds[src], w[nxt], t_e_grid.reshape(-1)[src * H + thr_i], t1, t2, t_brake,
                    True, fuel, power)
        return
    w0 = on_speeds[:, None, None]
    w1 = g.engine_speed_radps[None, None, :]
    dw_e = (w1 - w0) / dt  # (E, 1, n)
    t_e = t_e_grid[:, :, None]  # (E, H, 1)
    t1, t2, t_brake = step.landing_torques(out, dw_e, t_e, w0)  # (E, H, n)
    state = step.evaluate(out, w0, w1, t_e, t1, t2, t_brake)
    ok = limits_ok(state) & (np.abs(dw_e) <= g.engine_accel_limit_radps2)
    E, H, n = ok.shape
    at = np.flatnonzero(ok)  # row-major: the (source, throttle, next speed) order
    src, rest = np.divmod(at, H * n)
    thr_i, nxt = np.divmod(rest, n)
    fuel = problem.landing_fuel_gps.reshape(-1)[at] if grid_sources else None
    w0f, w1f = on_speeds[src], g.engine_speed_radps[nxt]
    t_ef = t_e_grid.reshape(-1)[src * H + thr_i]
    pick = lambda x: np.broadcast_to(x, ok.shape).reshape(-1)[at]  # noqa: E731
    batches.add(src, thr_i, nxt, TransitionKind.ON_ON, w0f, w1f, t_ef, pick(t1), pick(t2), pick(t_brake), True, fuel)


def _on_to_on_torque_grid(problem, step, out, on_speeds, t_e_grid, batches):
    """On -> on transitions with the MG1 torque from its grid (Table 5.2).

    A cheap first pass on the full (state, throttle, MG1) grid without braking keeps the candidates
    whose next engine speed can be in range; braking only raises MG2's torque, so it is re-solved on
    those alone. Without braking, ω̇_e = A(state, throttle) + B·T_MG1 (MG2's torque eliminated with
    the output row), so "next speed in range" is a bound on B·T_MG1 per (state, throttle): one
    comparison per candidate instead of solving each."""
    g, dt, M = problem.grids, problem.dt_s, step.M
    w_lo, w_hi = g.engine_speed_radps[0], g.engine_speed_radps[-1]
    acc_lim = g.engine_accel_limit_radps2
    t1_all, mg1_order = g.mg1_torque_nm[problem.mg1_order], problem.mg1_order
    E, H, G = len(on_speeds), len(g.throttle), len(t1_all)
    r = M[0, 3] / M[1, 3]
    A = (M[0, 0] - r * M[1, 0]) * t_e_grid + (M[0, 1] - r * M[1, 1]) * out.torque_nm + r * out.accel_radps2
    B = M[0, 2] - r * M[1, 2]
    # braking can move ω̇_e by any amount (a backwards-turning MG2 at its regeneration limit plus the brake), so
    # while decelerating every candidate is solved; otherwise there is no braking (1e-6: rounding slack)
    band = np.inf if out.accel_radps2 < 0 else 1e-6
    lo = ((w_lo - band - on_speeds[:, None]) / dt - A)[:, :, None]
    hi = ((w_hi + band - on_speeds[:, None]) / dt - A)[:, :, None]
    x = (B * t1_all)[None, None, :]
    cand = np.flatnonzero(((x >= lo) & (x <= hi)).ravel())
    src, thr_i, mg1_pos = np.unravel_index(cand, (E, H, G))
    w0 = on_speeds[src]
    t_e = t_e_grid[src, thr_i]
    t1 = t1_all[mg1_pos]
    t2, t_brake = step.mg2_with_brake(out, t_e, t1, w0)
    dw_e = step.engine_accel(t_e, out.torque_nm + t_brake, t1, t2)
    w1 = w0 + dt * dw_e
    sel = np.flatnonzero((w1 >= w_lo - 1e-9) & (w1 <= w_hi + 1e-9) & (np.abs(dw_e) <= acc_lim))
    batches.add(src[sel], thr_i[sel], mg1_order[mg1_pos][sel], TransitionKind.ON_ON, w0[sel], w1[sel], t_e[sel], t1[sel], t2[sel], t_brake[sel], True)


def _from_off(problem, step, out, batches):
    """Off -> off (engine held at rest, one DOF, MG1 torque the control) and off -> on (cranking)."""
    g, dt = problem.grids, problem.dt_s
    acc_lim = g.engine_accel_limit_radps2
    mg1_order = problem.mg1_order
    t1_all = g.mg1_torque_nm[mg1_order]
    G, OFF = len(t1_all), g.n_on
    zeros = np.zeros(G)
    t2, t_brake = step.mg2_with_brake(out, zeros, t1_all, zeros, M=step.M_locked)
    batches.add(np.full(G, OFF), np.full(G, -1), mg1_order, TransitionKind.OFF_OFF, zeros, zeros, zeros, t1_all, t2, t_brake, False)
    # the same one DOF parametrised by MG2's torque on the grid (MG1 solved), so that the engine-off
    # decisions do not depend on which machine is called MG1 (MG-relabelled twins agree)
    w2_mid = step.mg_speeds(0.0, out.mid_radps)[1]
    lo2, hi2 = problem.powertrain.mg2.torque_limits(w2_mid)
    mine = np.flatnonzero((t1_all >= lo2 - 1e-9) & (t1_all <= hi2 + 1e-9))  # MG2 within its limits (limits_ok skips it when braking)
    if abs(step.M_locked[1, 2]) <= 1e-12 * abs(step.M_locked[1, 3]):  # MG1 cannot move the output with the engine held
        mine = mine[:0]
    t1m, brake_m = step.mg1_with_brake(out, zeros[mine], t1_all[mine], zeros[mine], M=step.M_locked)
    batches.add(np.full(mine.size, OFF), np.full(mine.size, -1), G + mg1_order[mine], TransitionKind.OFF_OFF, zeros[mine], zeros[mine],
                zeros[mine], t1m, t1_all[mine], brake_m, False)
    if out.accel_radps2 < 0:  # braking on the friction brake alone, both machines idle (MG1 index 2G): drivable whatever the SOC
        M = step.M_locked
        brake = np.array([(out.accel_radps2 - M[1, 1] * out.torque_nm) / M[1, 1]])
        z = np.zeros(1)
        batches.add(np.full(1, OFF), np.full(1, -1), np.full(1, 2 * G), TransitionKind.OFF_OFF, z, z, z, z, z, brake, False)
    if g.mg1_control == "next_speed":
        # crank the unfuelled engine onto each grid speed (MG1 torque solved)
        w1 = g.engine_speed_radps
        dw_e = w1 / dt
        ok = np.flatnonzero(np.abs(dw_e) <= acc_lim)
        z = np.zeros(ok.size)
        t1, t2, t_brake = step.landing_torques(out, dw_e[ok], z, z)
        batches.add(np.full(ok.size, OFF), np.full(ok.size, -1), ok, TransitionKind.CRANK, z, w1[ok], z, t1, t2, t_brake, False)
        return
    # crank the unfuelled engine with MG1, land on the speed grid
    t2, t_brake = step.mg2_with_brake(out, zeros, t1_all, zeros)
    dw_e = step.engine_accel(zeros, out.torque_nm + t_brake, t1_all, t2)
    w1 = dt * dw_e
    sel = np.flatnonzero((w1 >= g.engine_speed_radps[0] - 1e-9) & (w1 <= g.engine_speed_radps[-1] + 1e-9) & (np.abs(dw_e) <= acc_lim))
    batches.add(np.full(sel.size, OFF), np.full(sel.size, -1), mg1_order[sel], TransitionKind.CRANK, zeros[sel], w1[sel], zeros[sel],
                t1_all[sel], t2[sel], t_brake[sel], False)


def _stopping(problem, step, out, on_speeds, batches):
    """On -> off: stop the engine within the step; engine torque (≤ 0) and MG2 from the dynamics."""
    g, dt = problem.grids, problem.dt_s
    mg1_order = problem.mg1_order
    t1_all = g.mg1_torque_nm[mg1_order]
    E, G = len(on_speeds), len(t1_all)
    w0 = np.repeat(on_speeds, G)
    src = np.repeat(np.arange(E), G)
    mg1_pos = np.tile(np.arange(G), E)
    t1 = t1_all[mg1_pos]
    dw_e = -w0 / dt
    t_e, t2 = step.stopping_torques(out, dw_e, t1)
    sel = np.flatnonzero((t_e <= 1e-9) & (np.abs(dw_e) <= g.engine_accel_limit_radps2))
    n = sel.size
    batches.add(src[sel], np.full(n, -1), mg1_order[mg1_pos][sel], TransitionKind.STOP, w0[sel], np.zeros(n), t_e[sel], t1[sel], t2[sel], np.zeros(n), False)
    # mirrored: MG2's torque on the grid, the engine torque and MG1 solved (MG1 index G + grid index)
    if not step.solvable(0, 2):
        return
    t_e, t1m = step.stopping_torques_given_mg2(out, dw_e, t1)
    sel = np.flatnonzero((t_e <= 1e-9) & (np.abs(dw_e) <= g.engine_accel_limit_radps2))
    n = sel.size
    batches.add(src[sel], np.full(n, -1), G + mg1_order[mg1_pos][sel], TransitionKind.STOP, w0[sel], np.zeros(n), t_e[sel], t1m[sel], t1[sel],
                np.zeros(n), False)


def with_shifts(problem: DPProblem, k: int, tr: StepTransitions, mode: int, src_offset: int = 0) -> StepTransitions:
    """Tag ``tr`` (mode ``mode``) with its destination mode and, for a dual-mode design, add a copy
    of every transition that ends with the joining MG's shaft at rest (within the shift tolerance):
    there the clutches can swap synchronously and the next step runs in the other mode."""
    n = tr.src.size
    tr.src = tr.src + src_offset
    tr.dest_mode = np.full(n, mode)
    if problem.rule_modes is not None:  # the thesis's rule prescribes the next mode
        tr.dest_mode = np.full(n, int(problem.rule_modes[k + 1]))
        return tr
    if problem.join_mg is None or n == 0:
        return tr
    w_out1 = problem.powertrain.output_speed_radps(problem.speeds_mps[k + 1])
    joined = problem.modes[mode].joined_mg_speed(problem.join_mg, tr.dest_speed, w_out1)
    rows = np.flatnonzero(np.abs(joined) <= problem.shift_tolerance_radps)
    if rows.size == 0:
        return tr
    shifted = subset(tr, rows)
    shifted.dest_mode = np.full(rows.size, 1 - mode)
    return concat([tr, shifted])


def concat(parts: list[StepTransitions]) -> StepTransitions:
    parts = [p for p in parts if p.src.size] or parts[:1]
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    return StepTransitions(
        cat("src"), cat("throttle_idx"), cat("mg1_idx"), cat("kind"), cat("dest_speed"), cat("fuel_g"), cat("battery_power_w"),
        {k: np.concatenate([p.detail[k] for p in parts]) for k in parts[0].detail},
        np.concatenate([p.dest_mode if p.dest_mode is not None else np.zeros(p.src.size, dtype=int) for p in parts]),
    )


def subset(tr: StepTransitions, rows: np.ndarray) -> StepTransitions:
    return StepTransitions(
        tr.src[rows], tr.throttle_idx[rows], tr.mg1_idx[rows], tr.kind[rows], tr.dest_speed[rows],
        tr.fuel_g[rows], tr.battery_power_w[rows], {k: v[rows] for k, v in tr.detail.items()},
        None if tr.dest_mode is None else tr.dest_mode[rows],
    )


def all_transitions(problem: DPProblem, k: int, detail: bool = True, compiled: bool = True) -> StepTransitions:
    """Step k for every mode, source states numbered mode × n_states + state, with shifts
    (``detail``: with the torques and mid-step speeds, which the backward pass does not need)."""
    n_states = problem.grids.n_states
    modes = [int(problem.rule_modes[k])] if problem.rule_modes is not None else range(problem.n_modes)
    return concat([with_shifts(problem, k, stage_transitions(problem, k, mode=m, detail=detail, compiled=compiled), m, m * n_states)
                   for m in modes])


_NO_ROWS = StepTransitions(*(np.zeros(0, dtype=t) for t in (np.int64, np.int64, np.int64, np.int64, float, float, float)))


def backward_transitions(problem: DPProblem, k: int) -> tuple[StepTransitions, tuple]:
    """:func:`all_transitions` (``detail=False``) and its kernel inputs
    (:func:`splitsearch.dp.backward.kernel_inputs`) for the backward pass under ``mg1_control =
    next_speed``, the same rows and values, with the landing rows, shift copies and kernel inputs
    written by one compiled pass (:func:`splitsearch.dp.landing.assemble_mode`) instead of some
    forty whole-array numpy operations per step (``tests/unit/test_ddp_landing.py``)."""
    g, dt = problem.grids, problem.dt_s
    n_states, n_on = g.n_states, g.n_on
    modes = [int(problem.rule_modes[k])] if problem.rule_modes is not None else list(range(problem.n_modes))
    rule = int(problem.rule_modes[k + 1]) if problem.rule_modes is not None else -1
    shifting = rule < 0 and problem.join_mg is not None
    w = g.engine_speed_radps
    pieces, total = [], 0
    for m in modes:
        step = problem.steps[m]
        out = step.output_over_step(problem.speeds_mps[k], problem.speeds_mps[k + 1], dt)
        l_src, l_thr, l_nxt, _, _, _, l_fuel, l_power = grid_landing(problem, step, out)
        # the rows from and to the engine-off state (none without it)
        small = stage_transitions(problem, k, mode=m, detail=False, on_on=False) if g.engine_off else _NO_ROWS
        if shifting:
            w_out1 = problem.powertrain.output_speed_radps(problem.speeds_mps[k + 1])
            tol = problem.shift_tolerance_radps
            shift_at = np.abs(problem.modes[m].joined_mg_speed(problem.join_mg, w, w_out1)) <= tol
            s_shift = np.abs(problem.modes[m].joined_mg_speed(problem.join_mg, small.dest_speed, w_out1)) <= tol
            n = l_src.size + small.src.size + int(np.count_nonzero(shift_at[l_nxt])) + int(np.count_nonzero(s_shift))
        else:
            shift_at, s_shift = np.zeros(n_on, dtype=bool), np.zeros(small.src.size, dtype=bool)
            n = l_src.size + small.src.size
        pieces.append((m, l_src, l_thr, l_nxt, l_fuel, l_power, small, shift_at, s_shift))
        total += n
    i64, f64 = np.int64, np.float64
    arrays = tuple(np.empty(total, dtype=t) for t in (i64, i64, i64, i64, f64, f64, f64, i64, i64, i64, f64))
    at = 0
    for m, l_src, l_thr, l_nxt, l_fuel, l_power, small, shift_at, s_shift in pieces:
        c = lambda x, t: np.ascontiguousarray(x, dtype=t)  # noqa: E731
        at = assemble_mode(arrays, at, l_src, l_thr, l_nxt, l_fuel, l_power, np.ascontiguousarray(w, dtype=f64), float(dt),
                           c(small.src, i64), c(small.throttle_idx, i64), c(small.mg1_idx, i64), c(small.kind, i64), c(small.dest_speed, f64),
                           c(small.fuel_g, f64), c(small.battery_power_w, f64), s_shift, shift_at, m, rule if rule >= 0 else (m if not shifting else -1),
                           m * n_states, n_states, n_on)
    src, thr, mg1, kind, speed, fuel, power, dmode, i0, i1, f = arrays
    tr = StepTransitions(src=src, throttle_idx=thr, mg1_idx=mg1, kind=kind, dest_speed=speed, fuel_g=fuel, battery_power_w=power,
                         dest_mode=dmode)
    return tr, (i0, i1, f, src, fuel, power)
