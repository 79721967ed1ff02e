"""Deterministic dynamic programming over a drive cycle (thesis section 5.1, Eqs. 5.9-5.12).

States: engine speed ω_e on a grid (plus, optionally, the engine-off state ω_e = 0) and SOC on
a grid; the vehicle speed comes from the cycle. Controls: engine throttle and MG1 torque. For a
step from t_k to t_k+1 (1 s) the cycle gives the output acceleration; the two-DOF dynamics of
the design (Eq. 3.4) then give the MG2 torque and the engine acceleration (the quasi-static
form of this is Eq. 5.10). The friction brakes take what MG2 cannot regenerate.

Energy consistency: torques are held over the step and the speeds move linearly (explicit
Euler), and every power term — fuel rate, MG electrical power, road load — is evaluated at the
step's mid-point speeds. Then Σ T·ω̄·Δt equals the change of kinetic energy exactly, and no
energy can be created by the discretisation (a DP exploits any such gap).

Engine-off transitions: off → off holds the engine at rest (a one-way clutch: the engine shaft
is an extra constraint, one DOF left); off → on cranks the unfuelled engine with MG1 and lands
on the speed grid; on → off stops the engine within the step, its torque (≤ 0, friction and
clutch) found from the dynamics with ω̇_e = −ω_e/Δt.

The mechanical part of a transition does not depend on SOC: it is computed once per engine
speed and control (:func:`stage_transitions`), then the battery (Eqs. 2.12-2.13) is broadcast
over the SOC grid by one compiled kernel (:mod:`splitsearch.dp.kernel`). The next state's
cost-to-go is interpolated linearly in ω_e and SOC.

Feasibility is a level-set function V beside J (see :class:`Backward`), so the feasible set does
not shrink by a grid cell per step where the SOC moves less than a cell. With ``mg1_control =
"next_speed"`` the engine-on control is the next grid engine speed (MG1's torque solved from the
dynamics and checked against its limits) instead of Table 5.2's MG1 torque grid, so the engine
speed never leaves its grid and traces cannot fall between grid speeds that reach each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from splitsearch.errors import ConfigError
from splitsearch.dp.kernel import FEASIBLE_TOL, battery_columns, best_transitions, soc_steps, violation_rows
from splitsearch.design.model import D_at, dynamics_matrix_numeric, mg_speed_matrix_numeric

RADPS_PER_RPM = np.pi / 30.0
INFEASIBLE = np.inf


@dataclass(frozen=True)
class Grids:
    engine_speed_radps: np.ndarray
    soc: np.ndarray
    throttle: np.ndarray
    mg1_torque_nm: np.ndarray
    engine_off: bool
    engine_accel_limit_radps2: float
    mg1_control: str = "torque_grid"  # or "next_speed": MG1 torque solved to land on each grid engine speed

    @classmethod
    def from_config(cls, section) -> "Grids":
        grids = cls(
            engine_speed_radps=section.engine_speed_rpm.values() * RADPS_PER_RPM,
            soc=section.soc.values(),
            throttle=section.throttle.values(),
            mg1_torque_nm=section.mg1_torque_nm.values(),
            engine_off=section.engine_off,
            engine_accel_limit_radps2=section.engine_accel_limit_rpm_per_s * RADPS_PER_RPM,
            mg1_control=section.mg1_control,
        )
        for name in ("engine_speed_radps", "soc", "throttle", "mg1_torque_nm"):
            if len(getattr(grids, name)) < 2:
                raise ConfigError(f"[ddp.{name}] needs at least 2 grid points")
        return grids

    @property
    def n_on(self) -> int:
        return len(self.engine_speed_radps)

    @property
    def n_states(self) -> int:
        """Engine-speed states: the on grid, plus one off state (index n_on) when enabled."""
        return self.n_on + (1 if self.engine_off else 0)


@dataclass
class StepTransitions:
    """All mechanically feasible transitions of one step, independent of SOC (flat arrays)."""

    src: np.ndarray  # source engine-speed state (0..n_on-1 on, n_on = off)
    throttle_idx: np.ndarray  # -1 where the throttle is not used (engine off / cranking / stopping)
    mg1_idx: np.ndarray  # MG1 grid index; with mg1_control next_speed, on->on and cranking: the next engine-speed index
    kind: np.ndarray  # 0 on->on, 1 off->off, 2 off->on (crank), 3 on->off (stop)
    dest_speed: np.ndarray  # next engine speed (rad/s), 0 for off
    fuel_g: np.ndarray
    battery_power_w: np.ndarray  # MG electrical power + accessories (W, > 0 discharging)
    detail: dict = field(default_factory=dict)  # torques and speeds, for trajectories and audits
    dest_mode: np.ndarray | None = None  # mode after the step (dual-mode designs); None: all 0


@dataclass(frozen=True)
class ModeNumbers:
    """One mode's numbers: Eq. (3.4) with the engine free (M) and held at rest (M_locked), Eq. (4.8) (N)."""

    M: np.ndarray
    M_locked: np.ndarray
    N: np.ndarray


@dataclass(frozen=True)
class DPProblem:
    """A design (one or two modes), a vehicle and a cycle prepared for the DP (numbers only)."""

    powertrain: object
    speeds_mps: np.ndarray  # cycle speed at each step boundary (N + 1)
    dt_s: float
    grids: Grids
    modes: tuple
    join_mg: int | None = None  # dual mode: the MG (0, 1) whose shaft the clutch joins
    shift_tolerance_radps: float = 10.0
    rule_modes: np.ndarray | None = None  # thesis rule: the prescribed mode (0/1) at each step boundary

    @cached_property
    def battery_cols(self) -> np.ndarray:
        """(5, n_soc) battery numbers at the SOC grid (:func:`splitsearch.dp.kernel.battery_columns`)."""
        return battery_columns(self.powertrain.battery, self.grids.soc)

    @cached_property
    def mg1_order(self) -> np.ndarray:
        """MG1 grid indices, smallest torque magnitude first, so that ties (e.g. at standstill, where
        every torque costs nothing) go to the smallest torque."""
        return np.argsort(np.abs(self.grids.mg1_torque_nm), kind="stable")

    @cached_property
    def grid_engine_torque_nm(self) -> np.ndarray:
        """(engine-speed state, throttle): engine torque at every on-grid speed and throttle."""
        g = self.grids
        return self.powertrain.engine.torque_from_throttle(g.throttle[None, :], g.engine_speed_radps[:, None])

    @property
    def dt_per_capacity(self) -> float:
        """Δt / Q_max: SOC change per ampere over a step (Eq. 2.12)."""
        return self.dt_s / self.powertrain.battery.capacity_c

    @classmethod
    def build(cls, powertrain, cycle, grids: Grids, dt_s: float = 1.0, shift_tolerance_radps: float | None = None) -> "DPProblem":
        if cycle.duration_s < 2 * dt_s:
            raise ConfigError(f"cycle {cycle.name}: {cycle.duration_s:g} s is shorter than two DP steps of {dt_s:g} s")
        n = int(np.floor(cycle.duration_s / dt_s + 1e-9))
        times = cycle.time_s[0] + dt_s * np.arange(n + 1)
        J = powertrain.inertias
        modes = []
        designs = [powertrain.design] + ([powertrain.mode2] if powertrain.mode2 is not None else [])
        for design in designs:
            D = D_at(design, powertrain.gear_ratios)
            D_locked = np.column_stack([D, np.array([1.0, 0.0, 0.0, 0.0])])
            modes.append(ModeNumbers(dynamics_matrix_numeric(D, J), dynamics_matrix_numeric(D_locked, J), mg_speed_matrix_numeric(D)))
            if grids.mg1_control == "next_speed" and not _solvable(modes[-1].M, 2, 3):
                raise ConfigError(f"[ddp.mg1_control] next_speed: in {design.code!r} MG1 cannot set the engine speed independently of MG2; use torque_grid")
        join = None
        if len(designs) == 2:
            from splitsearch.sim.simulate import _joining_row

            join = _joining_row(powertrain) - 2
        tol = shift_tolerance_radps if shift_tolerance_radps is not None else powertrain.config.controller.shift_speed_tolerance_radps
        speeds = cycle.speed_at(times)
        rule = None
        section = powertrain.config.ddp
        if join is not None and section.mode_rule == "thesis":
            rule = thesis_mode_rule(powertrain, speeds, dt_s, section.mode_rule_speed_mps, section.mode_rule_power_kw * 1e3)
        return cls(powertrain, speeds, dt_s, grids, tuple(modes), join, tol, rule)

    @property
    def n_steps(self) -> int:
        return len(self.speeds_mps) - 1

    @property
    def n_modes(self) -> int:
        return len(self.modes)


def thesis_mode_rule(powertrain, speeds_mps, dt_s, speed_mps, power_w) -> np.ndarray:
    """Section 5.1.2: the mode from vehicle speed and power demand — mode 2 (index 1) at or above
    ``speed_mps`` unless the wheel power demand of the coming step exceeds ``power_w``. Under this
    rule the models are switched as the thesis does (section 2.3.2), without a synchronism check."""
    v = np.asarray(speeds_mps, dtype=float)
    v_next = np.r_[v[1:], v[-1]]
    v_mid = 0.5 * (v + v_next)
    demand = (powertrain.mass_kg * (v_next - v) / dt_s + powertrain.road_load_force_n(v_mid)) * v_mid
    return ((v >= speed_mps) & (demand <= power_w)).astype(int)


def stage_transitions(problem: DPProblem, k: int, source_speeds=None, from_off: bool | None = None, mode: int = 0) -> StepTransitions:
    """The SOC-independent part of step k for every engine-speed state and control (vectorised).

    Each transition is checked against Eq. (5.12): engine speed within its grid, |ω̇_e| within
    the limit, MG speeds at both ends of the step and MG torques (at mid-step speed) within
    their limits, and a friction-brake torque that only brakes.
    """
    pt, g = problem.powertrain, problem.grids
    numbers = problem.modes[mode]
    M, ML, N = numbers.M, numbers.M_locked, numbers.N
    dt = problem.dt_s
    r_w, fd = pt.vehicle.wheel_radius_m, pt.vehicle.final_drive_ratio
    v0, v1 = problem.speeds_mps[k], problem.speeds_mps[k + 1]
    w_out0, w_out1 = v0 * fd / r_w, v1 * fd / r_w
    dw_out = (w_out1 - w_out0) / dt
    w_out_mid = 0.5 * (w_out0 + w_out1)
    t_road = float(pt.road_load_force_n(0.5 * (v0 + v1))) * r_w / fd
    engine, mg1, mg2 = pt.engine, pt.mg1, pt.mg2
    w_lo, w_hi = g.engine_speed_radps[0], g.engine_speed_radps[-1]
    w1_max, w2_max = pt.mg_max_speed_radps(1), pt.mg_max_speed_radps(2)
    acc_lim = g.engine_accel_limit_radps2
    p_acc = pt.vehicle.accessory_power_w
    on_speeds = g.engine_speed_radps if source_speeds is None else np.atleast_1d(np.asarray(source_speeds, dtype=float))
    from_off = g.engine_off if from_off is None else (from_off and g.engine_off)
    E, H, G = len(on_speeds), len(g.throttle), len(g.mg1_torque_nm)
    OFF = g.n_on  # index of the off state
    mg1_order = problem.mg1_order  # smallest magnitude first; indices still refer to the grid
    t1_all = g.mg1_torque_nm[mg1_order]
    # engine torque at each (source speed, throttle): the grid's is computed once per problem
    t_e_grid = problem.grid_engine_torque_nm if source_speeds is None else engine.torque_from_throttle(g.throttle[None, :], on_speeds[:, None])

    pending = []

    def finish(src, thr, mg1i, kind, w_e0, w_e1, t_e, t1, t2, t_brake, fuel_on):
        """Queue a batch of candidate transitions (1-D arrays); all are checked together below."""
        n = np.size(src)
        pending.append((src, thr, mg1i, np.full(n, kind), w_e0, w_e1, t_e, t1, t2, t_brake, np.full(n, bool(fuel_on))))

    def check_all():
        """Common checks and power terms of every queued candidate, in one pass."""
        src, thr, mg1i, kinds, w_e0, w_e1, t_e, t1, t2, t_brake, fuel_on = (np.concatenate(c) for c in zip(*pending))
        w_e_mid = 0.5 * (w_e0 + w_e1)
        w1_0 = N[0, 0] * w_e0 + N[0, 1] * w_out0
        w1_1 = N[0, 0] * w_e1 + N[0, 1] * w_out1
        w2_0 = N[1, 0] * w_e0 + N[1, 1] * w_out0
        w2_1 = N[1, 0] * w_e1 + N[1, 1] * w_out1
        w1_mid, w2_mid = 0.5 * (w1_0 + w1_1), 0.5 * (w2_0 + w2_1)
        lo1, hi1 = mg1.torque_limits(w1_mid)
        lo2, hi2 = mg2.torque_limits(w2_mid)
        braking = t_brake < 0  # MG2 at its regeneration limit: judged at the speed _with_brake used
        ok = (
            (np.maximum(np.abs(w1_0), np.abs(w1_1)) <= w1_max)
            & (np.maximum(np.abs(w2_0), np.abs(w2_1)) <= w2_max)
            & (t1 >= lo1 - 1e-9) & (t1 <= hi1 + 1e-9)
            & ((t2 >= lo2 - 1e-9) | braking) & (t2 <= hi2 + 1e-9)
            & (t_brake <= 1e-9)
        )
        keep = np.flatnonzero(ok)
        w_e_mid, w1_mid, w2_mid = w_e_mid[keep], w1_mid[keep], w2_mid[keep]
        t_e, t1, t2 = t_e[keep], t1[keep], t2[keep]
        fuel = np.where(fuel_on[keep], engine.fuel_rate(w_e_mid, t_e), 0.0) * dt
        p_batt = mg1.electrical_power(w1_mid, t1) + mg2.electrical_power(w2_mid, t2) + p_acc
        return {
            "src": src[keep], "thr": thr[keep], "mg1": mg1i[keep], "kind": kinds[keep],
            "dest": w_e1[keep], "fuel": fuel, "p": p_batt,
            "t_e": t_e, "t1": t1, "t2": t2, "t_brake": t_brake[keep],
            "w_e_mid": w_e_mid, "w1_mid": w1_mid, "w2_mid": w2_mid,
        }

    if g.mg1_control == "next_speed":
        # ---- on -> on: throttle x next grid engine speed from every on state; MG1 and MG2 torques
        # from rows 0 and 1 of Ω̇ = M T (engine and output accelerations imposed), so the engine
        # lands exactly on the grid; MG1's torque is checked against its limits like any other
        n_next = g.n_on
        src, thr_i, nxt = (a.ravel() for a in np.meshgrid(np.arange(E), np.arange(H), np.arange(n_next), indexing="ij"))
        w0, w1 = on_speeds[src], g.engine_speed_radps[nxt]
        dw_e = (w1 - w0) / dt
        sel = np.flatnonzero(np.abs(dw_e) <= acc_lim)
        src, thr_i, nxt, w0, w1, dw_e = src[sel], thr_i[sel], nxt[sel], w0[sel], w1[sel], dw_e[sel]
        t_e = t_e_grid[src, thr_i]
        t1, t2, t_brake = _speed_landing(M, dw_e, dw_out, t_e, -t_road, w0, w_out_mid, N, mg2)
        finish(src, thr_i, nxt, 0, w0, w1, t_e, t1, t2, t_brake, True)
    else:
        _on_to_on_torque_grid(problem, M, N, on_speeds, t_e_grid, t1_all, mg1_order, dw_out, t_road, w_out_mid, finish)

    if from_off:
        zeros = np.zeros(G)
        # ---- off -> off: engine held at rest (one DOF), MG1 torque is the control
        t2, t_brake = _with_brake(ML, dw_out, zeros, t1_all, -t_road, zeros, w_out_mid, N, mg2)
        finish(np.full(G, OFF), np.full(G, -1), mg1_order, 1, zeros, zeros, zeros, t1_all, t2, t_brake, False)
        if g.mg1_control == "next_speed":
            # ---- off -> on: crank the unfuelled engine onto each grid speed (MG1 torque solved)
            w1 = g.engine_speed_radps
            dw_e = w1 / dt
            ok = np.flatnonzero(np.abs(dw_e) <= acc_lim)
            z = np.zeros(ok.size)
            t1, t2, t_brake = _speed_landing(M, dw_e[ok], dw_out, z, -t_road, z, w_out_mid, N, mg2)
            finish(np.full(ok.size, OFF), np.full(ok.size, -1), ok, 2, z, w1[ok], z, t1, t2, t_brake, False)
        else:
            # ---- off -> on: crank the unfuelled engine with MG1, land on the speed grid
            t2, t_brake = _with_brake(M, dw_out, zeros, t1_all, -t_road, zeros, w_out_mid, N, mg2)
            dw_e = M[0, 1] * (-t_road + t_brake) + M[0, 2] * t1_all + M[0, 3] * t2
            w1 = dt * dw_e
            ok = (w1 >= w_lo - 1e-9) & (w1 <= w_hi + 1e-9) & (np.abs(dw_e) <= acc_lim)
            sel = np.flatnonzero(ok)
            finish(np.full(sel.size, OFF), np.full(sel.size, -1), mg1_order[sel], 2, zeros[sel], w1[sel], zeros[sel], t1_all[sel], t2[sel], t_brake[sel], False)
    if g.engine_off and E:
        # ---- on -> off: stop the engine within the step; engine torque (≤ 0) and MG2 from the dynamics
        w0 = np.repeat(on_speeds, G)
        src = np.repeat(np.arange(E), G)
        mg1_pos = np.tile(np.arange(G), E)
        t1 = t1_all[mg1_pos]
        mg1_i = mg1_order[mg1_pos]
        dw_e = -w0 / dt
        # rows 0 and 1 of Ω̇ = M T with unknowns T_e (engine node) and T_MG2
        t_e, t2 = _solve_rows(M, 0, 3, dw_e - M[0, 1] * (-t_road) - M[0, 2] * t1, dw_out - M[1, 1] * (-t_road) - M[1, 2] * t1)
        ok = (t_e <= 1e-9) & (np.abs(dw_e) <= acc_lim)
        sel = np.flatnonzero(ok)
        finish(src[sel], np.full(sel.size, -1), mg1_i[sel], 3, w0[sel], np.zeros(sel.size), t_e[sel], t1[sel], t2[sel], np.zeros(sel.size), False)

    cat = check_all()
    return StepTransitions(
        src=cat["src"], throttle_idx=cat["thr"], mg1_idx=cat["mg1"], kind=cat["kind"], dest_speed=cat["dest"],
        fuel_g=cat["fuel"], battery_power_w=cat["p"],
        detail={k: cat[k] for k in ("t_e", "t1", "t2", "t_brake", "w_e_mid", "w1_mid", "w2_mid")},
    )


def _on_to_on_torque_grid(problem, M, N, on_speeds, t_e_grid, t1_all, mg1_order, dw_out, t_road, w_out_mid, finish):
    """On -> on transitions with the MG1 torque from its grid (Table 5.2)."""
    pt, g, dt = problem.powertrain, problem.grids, problem.dt_s
    mg2 = pt.mg2
    w_lo, w_hi = g.engine_speed_radps[0], g.engine_speed_radps[-1]
    acc_lim = g.engine_accel_limit_radps2
    E, H, G = len(on_speeds), len(g.throttle), len(t1_all)
    # ---- on -> on: throttle x MG1 torque from every on state. A cheap first pass on the full
    # (state, throttle, MG1) grid without braking keeps the candidates whose next engine speed can
    # be in range; braking only raises MG2's torque, so it is re-solved on those alone.
    # Without braking, ω̇_e = A(state, throttle) + B·T_MG1 (MG2's torque eliminated with the output
    # row), so "next speed in range" is a bound on B·T_MG1 per (state, throttle): one comparison
    # per (state, throttle, MG1) candidate instead of solving each.
    r = M[0, 3] / M[1, 3]
    A = (M[0, 0] - r * M[1, 0]) * t_e_grid + (M[0, 1] - r * M[1, 1]) * (-t_road) + r * dw_out
    B = M[0, 2] - r * M[1, 2]
    margin = (w_hi - w_lo) + acc_lim * dt  # braking changes ω̇_e by a bounded amount; keep a wide band
    band = margin if dw_out < 0 else 1e-6  # no braking while the vehicle does not decelerate (1e-6: rounding slack)
    lo = ((w_lo - band - on_speeds[:, None]) / dt - A)[:, :, None]
    hi = ((w_hi + band - on_speeds[:, None]) / dt - A)[:, :, None]
    x = (B * t1_all)[None, None, :]
    cand = np.flatnonzero(((x >= lo) & (x <= hi)).ravel())
    src, thr_i, mg1_pos = np.unravel_index(cand, (E, H, G))
    w0 = on_speeds[src]
    t_e = t_e_grid[src, thr_i]
    t1 = t1_all[mg1_pos]
    mg1_i = mg1_order[mg1_pos]
    t2, t_brake = _with_brake(M, dw_out, t_e, t1, -t_road, w0, w_out_mid, N, mg2)
    dw_e = M[0, 0] * t_e + M[0, 1] * (-t_road + t_brake) + M[0, 2] * t1 + M[0, 3] * t2
    w1 = w0 + dt * dw_e
    in_range = (w1 >= w_lo - 1e-9) & (w1 <= w_hi + 1e-9) & (np.abs(dw_e) <= acc_lim)
    sel = np.flatnonzero(in_range)
    finish(src[sel], thr_i[sel], mg1_i[sel], 0, w0[sel], w1[sel], t_e[sel], t1[sel], t2[sel], t_brake[sel], True)


def _speed_landing(M, dw_e, dw_out, t_e, t_out, w_e0, w_out_mid, N, mg2):
    """MG1 and MG2 torques for imposed engine and output accelerations (rows 0 and 1 of Ω̇ = M T);
    where MG2 would regenerate beyond its limit while decelerating, MG2 stays at the limit and
    MG1 and the friction brake (≤ 0) are solved instead. Returns (T_MG1, T_MG2, T_brake)."""
    r0 = dw_e - M[0, 0] * t_e - M[0, 1] * t_out
    r1 = dw_out - M[1, 0] * t_e - M[1, 1] * t_out
    t1, t2 = _solve_rows(M, 2, 3, r0, r1)
    w2 = N[1, 0] * w_e0 + N[1, 1] * w_out_mid  # approximate speed for the regen limit (as _with_brake)
    lo2, _ = mg2.torque_limits(w2)
    need = (t2 < lo2) & (dw_out < 0)
    t_brake = np.zeros_like(t1)
    if np.any(need):
        t2 = np.where(need, lo2, t2)
        t1_b, brake = _solve_rows(M, 2, 1, r0 - M[0, 3] * t2, r1 - M[1, 3] * t2)  # unknowns T_MG1 and the brake
        t1 = np.where(need, t1_b, t1)
        t_brake = np.where(need, brake, 0.0)
    return t1, t2, t_brake


def _solve_rows(M, a, b, r0, r1):
    """Solve rows 0 and 1 of Ω̇ = M T (engine and output accelerations) for the torques on nodes
    ``a`` and ``b``, the other torques moved into the right-hand sides ``r0`` and ``r1`` (Cramer's rule)."""
    det = M[0, a] * M[1, b] - M[0, b] * M[1, a]
    return (r0 * M[1, b] - M[0, b] * r1) / det, (M[0, a] * r1 - M[1, a] * r0) / det


def _solvable(M, a, b) -> bool:
    """Whether torques on nodes ``a`` and ``b`` can set both accelerations independently."""
    det = M[0, a] * M[1, b] - M[0, b] * M[1, a]
    return abs(det) >= 1e-12 * max(abs(M[0, a] * M[1, b]), abs(M[0, b] * M[1, a]), 1e-300)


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
    pt = problem.powertrain
    w_out1 = problem.speeds_mps[k + 1] * pt.vehicle.final_drive_ratio / pt.vehicle.wheel_radius_m
    N = problem.modes[mode].N
    joined = N[problem.join_mg, 0] * tr.dest_speed + N[problem.join_mg, 1] * w_out1
    rows = np.flatnonzero(np.abs(joined) <= problem.shift_tolerance_radps)
    if rows.size == 0:
        return tr
    shifted = _subset(tr, rows)
    shifted.dest_mode = np.full(rows.size, 1 - mode)
    return _concat([tr, shifted])


def _concat(parts: list[StepTransitions]) -> StepTransitions:
    parts = [p for p in parts if p.src.size] or parts[:1]
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    return StepTransitions(
        cat("src"), cat("throttle_idx"), cat("mg1_idx"), cat("kind"), cat("dest_speed"), cat("fuel_g"), cat("battery_power_w"),
        {k: np.concatenate([p.detail[k] for p in parts]) for k in parts[0].detail},
        np.concatenate([p.dest_mode if p.dest_mode is not None else np.zeros(p.src.size, dtype=int) for p in parts]),
    )


def all_transitions(problem: DPProblem, k: int) -> StepTransitions:
    """Step k for every mode, source states numbered mode × n_states + state, with shifts."""
    n_states = problem.grids.n_states
    modes = [int(problem.rule_modes[k])] if problem.rule_modes is not None else range(problem.n_modes)
    return _concat([with_shifts(problem, k, stage_transitions(problem, k, mode=m), m, m * n_states) for m in modes])


def _with_brake(M, dw_out, t_e, t1, t_out, w_e0, w_out_mid, N, mg2):
    """MG2 torque for the imposed output acceleration; if it would regenerate beyond MG2's limit,
    MG2 stays at the limit and the friction brake supplies the rest (brake torque ≤ 0)."""
    t2 = (dw_out - M[1, 0] * t_e - M[1, 1] * t_out - M[1, 2] * t1) / M[1, 3]
    w2 = N[1, 0] * w_e0 + N[1, 1] * w_out_mid  # approximate speed for the regen limit
    lo2, _ = mg2.torque_limits(w2)
    need_brake = (t2 < lo2) & (dw_out < 0)
    t2b = np.where(need_brake, lo2, t2)
    t_brake = np.where(need_brake, (dw_out - M[1, 0] * t_e - M[1, 1] * t_out - M[1, 2] * t1 - M[1, 3] * t2b) / M[1, 1], 0.0)
    return t2b, t_brake


# ----------------------------------------------------------------------------------- the DP
BIG = 1e9  # cost-to-go of a state with no transition at all (g); finite so that interpolation stays finite
DEAD_VIOLATION = 1e3  # V of a state with no transition (SOC units): any weight on it above 1e-3 is infeasible
VIOLATION_COST_G = 1e5  # J beyond the feasible set rises by this per unit violation (0.003 SOC: 300 g)


@dataclass
class Backward:
    """Cost-to-go J[k] and the level-set violation V[k] over (state, SOC), and the policy.

    Feasibility is carried by V (Elbert, Ebbesen & Guzzella's level-set DP): V_N is the terminal
    constraint's violation, V_k = min over inputs of max(SOC-bound violation, V_{k+1} at the next
    state), in SOC units; a state is feasible where V_k ≤ 0. Because V is continuous and is
    interpolated linearly like J, the feasibility boundary moves by the real SOC change of a step,
    not by whole grid cells: with a large cost marking infeasible states (the usual way) the
    feasible set shrinks by up to a grid cell per step wherever the SOC moves less than a cell.
    """

    cost_to_go: np.ndarray  # (N + 1, n_states, n_soc)
    violation: np.ndarray  # (N + 1, n_states, n_soc): ≤ FEASIBLE_TOL where the cycle can be finished
    policy: np.ndarray  # (N, n_modes·n_states, n_soc, 4): kind, throttle, MG1, next mode; -2 where infeasible
    blocked_step: int | None = None  # first step no input can drive, else the latest step no state can finish from
    blocked_cause: str | None = None

    def feasible(self, k: int) -> np.ndarray:
        """States (mode·state, SOC) at step k from which the rest of the cycle can be driven."""
        return self.violation[k] <= FEASIBLE_TOL


def terminal_cost(grids: Grids, mode: str, soc_final: float, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """(J_N, V_N) over (state, SOC): Eq. (5.11)'s α (SOC_N − SOC_f)² with no terminal constraint
    (``penalty``), SOC_N within one SOC grid step of SOC_f as a constraint (``hard``, V_N =
    |SOC_N − SOC_f| − step), or neither (``free``)."""
    soc = grids.soc
    zeros = np.zeros_like(soc)
    if mode == "penalty":
        J, V = weight * (soc - soc_final) ** 2, zeros
    elif mode == "hard":
        step = soc[1] - soc[0]
        V = np.abs(soc - soc_final) - step * (1 + 1e-9)
        J = VIOLATION_COST_G * np.maximum(V, 0.0)  # the extension of J beyond the band, as at every step
    elif mode == "free":
        J, V = zeros, zeros
    else:
        raise ConfigError(f"terminal {mode!r}: allowed: penalty, hard, free")
    return np.tile(J, (grids.n_states, 1)), np.tile(V, (grids.n_states, 1))


def soc_step(problem: DPProblem, tr: StepTransitions, soc: np.ndarray):
    """Next SOC (F × S) by Eqs. (2.12)-(2.13) — the physical root I = (V_oc − sqrt(V_oc² − 4PR)) / 2R —
    and the battery-feasibility mask (power limits at the current SOC, next SOC within the grid's range)."""
    soc = np.atleast_1d(np.asarray(soc, dtype=float))
    g = problem.grids.soc
    cols = battery_columns(problem.powertrain.battery, soc)
    nxt, ok = soc_steps(np.ascontiguousarray(tr.battery_power_w, dtype=float), soc, cols, problem.dt_per_capacity)
    return nxt, ok & (nxt >= g[0] - FEASIBLE_TOL) & (nxt <= g[-1] + FEASIBLE_TOL)


def speed_weights(problem: DPProblem, tr: StepTransitions):
    """Rows of J_{k+1} on either side of each transition's next engine speed and the linear weight
    on the upper one; an engine-off destination is its own row; rows are offset by the destination mode."""
    g = problem.grids
    w = g.engine_speed_radps
    a = np.clip((tr.dest_speed - w[0]) / (w[1] - w[0]), 0.0, len(w) - 1.0)
    i0 = np.minimum(np.floor(a).astype(np.int64), len(w) - 2)
    f = a - i0
    off = (tr.kind == 1) | (tr.kind == 3)
    base = 0 if tr.dest_mode is None else tr.dest_mode.astype(np.int64) * g.n_states
    i1 = np.where(off, g.n_on, i0 + 1) + base
    i0 = np.where(off, g.n_on, i0) + base
    f = np.where(off, 0.0, f)
    return np.ascontiguousarray(i0, dtype=np.int64), np.ascontiguousarray(i1, dtype=np.int64), np.ascontiguousarray(f, dtype=float)


def best_of_step(problem: DPProblem, tr: StepTransitions, J_next: np.ndarray, V_next: np.ndarray, n_states: int, soc=None, src=None):
    """Eq. (5.8) for one step (compiled kernel :func:`splitsearch.dp.kernel.best_transitions`): per
    (source state, current SOC) the cost, the first feasible transition that attains it (−1: none),
    its next SOC and the violation V."""
    g = problem.grids
    if soc is None:
        soc, cols = g.soc, problem.battery_cols
    else:
        soc = np.atleast_1d(np.asarray(soc, dtype=float))
        cols = battery_columns(problem.powertrain.battery, soc)
    i0, i1, f = speed_weights(problem, tr)
    src = tr.src if src is None else src
    return best_transitions(
        np.ascontiguousarray(src, dtype=np.int64), np.ascontiguousarray(tr.fuel_g, dtype=float),
        np.ascontiguousarray(tr.battery_power_w, dtype=float), i0, i1, f, soc, cols, problem.dt_per_capacity,
        g.soc, np.ascontiguousarray(J_next), np.ascontiguousarray(V_next), n_states, BIG, DEAD_VIOLATION, VIOLATION_COST_G,
    )


def backward_pass(problem: DPProblem, terminal: str = "penalty", soc_final: float = 0.55, weight: float = 1e6, progress=None) -> Backward:
    """Eqs. (5.7)-(5.8) backwards from J_N, with the level-set violation V carrying feasibility
    (see :class:`Backward`); ties go to the first transition in a fixed order."""
    g = problem.grids
    n, n_soc = problem.n_steps, len(g.soc)
    n_states = g.n_states * problem.n_modes  # (mode, engine-speed state) pairs
    J = np.empty((n + 1, n_states, n_soc))
    V = np.empty((n + 1, n_states, n_soc))
    J_N, V_N = terminal_cost(g, terminal, soc_final, weight)
    J[n], V[n] = np.tile(J_N, (problem.n_modes, 1)), np.tile(V_N, (problem.n_modes, 1))
    policy = np.full((n, n_states, n_soc, 4), -2, dtype=np.int16)
    locally_dead = []
    for k in range(n - 1, -1, -1):
        tr = all_transitions(problem, k)
        if tr.src.size == 0:
            J[k], V[k] = BIG, DEAD_VIOLATION
            locally_dead.append(k)
        else:
            J[k], best_row, _, V[k] = best_of_step(problem, tr, J[k + 1], V[k + 1], n_states)
            has = best_row >= 0
            rows = np.where(has, best_row, 0)
            chosen = np.stack([tr.kind[rows], tr.throttle_idx[rows], tr.mg1_idx[rows], tr.dest_mode[rows]], axis=-1).astype(np.int16)
            policy[k] = np.where(has[..., None], chosen, -2)
        if progress and k % 50 == 0:
            progress((n - k) / n)
    dead = [k for k in range(n) if not (V[k] <= FEASIBLE_TOL).any()]
    # the first step that no input can drive at all; else the latest step no state can finish from
    blocked = min(locally_dead) if locally_dead else (max(dead) if dead else None)
    cause = None if blocked is None else ("no feasible input" if locally_dead else "no reachable continuation")
    return Backward(J, V, policy, blocked, cause)


def _subset(tr: StepTransitions, rows: np.ndarray) -> StepTransitions:
    return StepTransitions(
        tr.src[rows], tr.throttle_idx[rows], tr.mg1_idx[rows], tr.kind[rows], tr.dest_speed[rows],
        tr.fuel_g[rows], tr.battery_power_w[rows], {k: v[rows] for k, v in tr.detail.items()},
        None if tr.dest_mode is None else tr.dest_mode[rows],
    )


# ----------------------------------------------------------------------------------- forward pass
@dataclass
class DPResult:
    """The optimal trajectory from one initial SOC: per-step table, fuel and audit."""

    frame: "object"
    fuel_g: float
    soc_start: float
    soc_end: float
    feasible: bool
    infeasible_step: int | None
    audit: dict


def forward_pass(problem: DPProblem, backward: Backward, soc0: float, engine_on0: bool = False) -> DPResult:
    """Follow the optimum from (engine off, or running at its best grid speed, SOC0), re-optimising
    each step against the interpolated cost-to-go from the actual (off-grid) state."""
    import pandas as pd

    g, pt = problem.grids, problem.powertrain
    on = engine_on0 or not g.engine_off
    soc = float(soc0)
    mode = int(problem.rule_modes[0]) if problem.rule_modes is not None else 0
    w_e = 0.0
    if on:
        # a running engine starts at the grid speed with the least cost-to-go (the initial engine
        # speed is free; with the engine-off state the vehicle starts with the engine off)
        rows_on = slice(mode * g.n_states, mode * g.n_states + g.n_on)
        J0, V0 = backward.cost_to_go[0][rows_on], backward.violation[0][rows_on]
        j = int(np.clip(np.searchsorted(g.soc, soc), 1, len(g.soc) - 1))
        h = (soc - g.soc[j - 1]) / (g.soc[j] - g.soc[j - 1])
        cost = (1 - h) * J0[:, j - 1] + h * J0[:, j]
        violation = (1 - h) * V0[:, j - 1] + h * V0[:, j]
        pick = np.argmin(np.where(violation <= FEASIBLE_TOL, cost, np.inf)) if (violation <= FEASIBLE_TOL).any() else np.argmin(violation)
        w_e = float(g.engine_speed_radps[int(pick)])
    rows = []
    infeasible = None
    r_w, fd = pt.vehicle.wheel_radius_m, pt.vehicle.final_drive_ratio
    for k in range(problem.n_steps):
        tr = with_shifts(problem, k, stage_transitions(problem, k, source_speeds=[w_e] if on else [], from_off=not on, mode=mode), mode)
        if tr.src.size == 0:
            infeasible = k
            break
        _, best_row, best_next, _ = best_of_step(problem, tr, backward.cost_to_go[k + 1], backward.violation[k + 1], 1, soc=[soc], src=np.zeros(tr.src.size, dtype=np.int64))
        best = int(best_row[0, 0])
        if best < 0:
            infeasible = k
            break
        d = {key: float(v[best]) for key, v in tr.detail.items()}
        v0, v1 = problem.speeds_mps[k], problem.speeds_mps[k + 1]
        rows.append({
            "step": k, "time_s": k * problem.dt_s, "speed_mps": v0, "speed_next_mps": v1,
            "mode": mode + 1, "mode_next": int(tr.dest_mode[best]) + 1,
            "engine_on": bool(on), "kind": int(tr.kind[best]),
            "throttle": float(g.throttle[tr.throttle_idx[best]]) if tr.throttle_idx[best] >= 0 else 0.0,
            "engine_speed_radps": w_e, "engine_speed_next_radps": float(tr.dest_speed[best]),
            "engine_torque_nm": d["t_e"], "mg1_torque_nm": d["t1"], "mg2_torque_nm": d["t2"], "brake_torque_nm": d["t_brake"],
            "engine_speed_mid_radps": d["w_e_mid"], "mg1_speed_mid_radps": d["w1_mid"], "mg2_speed_mid_radps": d["w2_mid"],
            "output_speed_mid_radps": 0.5 * (v0 + v1) * fd / r_w,
            "fuel_g": float(tr.fuel_g[best]), "battery_power_w": float(tr.battery_power_w[best]),
            "soc": soc, "soc_next": float(best_next[0, 0]),
        })
        soc = float(best_next[0, 0])
        mode = int(tr.dest_mode[best])
        kind = int(tr.kind[best])
        on = kind in (0, 2)
        w_e = float(tr.dest_speed[best]) if on else 0.0
    frame = pd.DataFrame(rows)
    fuel = float(frame["fuel_g"].sum()) if len(frame) else 0.0
    audit = audit_trajectory(problem, frame) if len(frame) else {}
    return DPResult(frame, fuel, float(soc0), soc, infeasible is None, infeasible, audit)


def audit_trajectory(problem: DPProblem, frame) -> dict:
    """Energy balance of a DP trajectory: Σ T·ω̄·Δt over the nodes against the kinetic-energy change
    (exact for the discretisation), the battery's SOC change against its Coulomb count, and the
    constraint margins that were used."""
    pt = problem.powertrain
    J = pt.inertias
    dt = problem.dt_s
    r_w, fd = pt.vehicle.wheel_radius_m, pt.vehicle.final_drive_ratio
    modes = frame["mode"].to_numpy() - 1
    modes_next = frame["mode_next"].to_numpy() - 1
    t_road = pt.road_load_force_n(0.5 * (frame["speed_mps"] + frame["speed_next_mps"]).to_numpy()) * r_w / fd
    w_out0 = frame["speed_mps"].to_numpy() * fd / r_w
    w_out1 = frame["speed_next_mps"].to_numpy() * fd / r_w
    w_e0 = frame["engine_speed_radps"].to_numpy()
    w_e1 = frame["engine_speed_next_radps"].to_numpy()

    def kinetic(w_e, w_out, mode_of_row):
        Ns = np.stack([problem.modes[m].N for m in mode_of_row])
        w1 = Ns[:, 0, 0] * w_e + Ns[:, 0, 1] * w_out
        w2 = Ns[:, 1, 0] * w_e + Ns[:, 1, 1] * w_out
        return 0.5 * (J[0] * w_e**2 + J[1] * w_out**2 + J[2] * w1**2 + J[3] * w2**2)

    work = (
        frame["engine_torque_nm"] * frame["engine_speed_mid_radps"]
        + frame["mg1_torque_nm"] * frame["mg1_speed_mid_radps"]
        + frame["mg2_torque_nm"] * frame["mg2_speed_mid_radps"]
        + (frame["brake_torque_nm"] - t_road) * frame["output_speed_mid_radps"]
    ).to_numpy() * dt
    dke = kinetic(w_e1, w_out1, modes) - kinetic(w_e0, w_out0, modes)
    shifted = modes_next != modes
    shift_j = float((kinetic(w_e1, w_out1, modes_next) - kinetic(w_e1, w_out1, modes))[shifted].sum()) if shifted.any() else 0.0
    # the engine-stop steps dissipate the engine's kinetic energy in its own (negative) torque
    residual = work - dke
    throughput = np.abs(work).sum() + 1.0
    fuel_j = float(frame["fuel_g"].sum()) * pt.engine.fuel_lhv_j_per_g
    return {
        "mechanical_imbalance_j": float(residual.sum()),
        "mechanical_imbalance_relative": float(np.abs(residual).sum() / throughput),
        "largest_step_imbalance_j": float(np.abs(residual).max()),
        "tolerance_relative": 1e-9,
        "balanced": bool(np.abs(residual).sum() / throughput <= 1e-9),
        "engine_work_mj": float((frame["engine_torque_nm"] * frame["engine_speed_mid_radps"]).sum() * dt / 1e6),
        "fuel_energy_mj": fuel_j / 1e6,
        "soc_change": float(frame["soc_next"].iloc[-1] - frame["soc"].iloc[0]),
        "soc_coulomb_check": _coulomb_check(pt, frame, dt),
        "cycle_following": "exact (the cycle's speeds are imposed at every step)",
        "mode_shifts": int(shifted.sum()),
        "shift_kinetic_mismatch_j": shift_j,
        "constraint_margins": _margins(problem, frame),
    }


def _coulomb_check(pt, frame, dt) -> float:
    """Largest difference between each step's SOC change and −I·Δt/Q recomputed from its power (Eq. 2.12)."""
    batt = pt.battery
    current = batt.current(frame["soc"].to_numpy(), frame["battery_power_w"].to_numpy())
    expected = frame["soc"].to_numpy() - current * dt / batt.capacity_c
    return float(np.abs(expected - frame["soc_next"].to_numpy()).max())


def _margins(problem: DPProblem, frame) -> dict:
    """Smallest normalised margin to each limit of Eq. (5.12) along the trajectory (≥ 0: respected)."""
    pt, g = problem.powertrain, problem.grids
    w1, w2 = frame["mg1_speed_mid_radps"].to_numpy(), frame["mg2_speed_mid_radps"].to_numpy()
    t1, t2 = frame["mg1_torque_nm"].to_numpy(), frame["mg2_torque_nm"].to_numpy()
    lo1, hi1 = pt.mg1.torque_limits(w1)
    lo2, hi2 = pt.mg2.torque_limits(w2)
    braking = frame["brake_torque_nm"].to_numpy() < 0
    p = frame["battery_power_w"].to_numpy()
    p_lo, p_hi = pt.battery.power_limits(frame["soc"].to_numpy())
    on = frame["kind"].isin([0, 2]).to_numpy()
    w_next = frame["engine_speed_next_radps"].to_numpy()
    span = g.engine_speed_radps[-1] - g.engine_speed_radps[0]
    out = {
        "mg1_speed": float(((pt.mg_max_speed_radps(1) - np.abs(w1)) / pt.mg_max_speed_radps(1)).min()),
        "mg2_speed": float(((pt.mg_max_speed_radps(2) - np.abs(w2)) / pt.mg_max_speed_radps(2)).min()),
        "mg1_torque": float((np.minimum(hi1 - t1, t1 - lo1) / np.maximum(hi1 - lo1, 1e-9)).min()),
        "mg2_torque": float((np.where(braking, hi2 - t2, np.minimum(hi2 - t2, t2 - lo2)) / np.maximum(hi2 - lo2, 1e-9)).min()),
        "battery_power": float((np.minimum(p_hi - p, p - p_lo) / np.maximum(p_hi - p_lo, 1e-9)).min()),
        "soc": float(np.minimum(frame["soc_next"] - g.soc[0], g.soc[-1] - frame["soc_next"]).min() / (g.soc[-1] - g.soc[0])),
    }
    if on.any():
        out["engine_speed"] = float((np.minimum(w_next[on] - g.engine_speed_radps[0], g.engine_speed_radps[-1] - w_next[on]) / span).min())
    return out


# ----------------------------------------------------------------------------------- the benchmark
@dataclass
class DDPBenchmark:
    """Fuel economy of one design on one cycle by DDP, charge-sustained by the chosen method."""

    summary: dict
    trajectory: DPResult
    traces: list


def solve(powertrain, cycle, grids: Grids, charge: str = "interpolate", soc_target: float = 0.55,
          soc_spread: float = 0.03, n_traces: int = 5, weight: float = 1e6, progress=None) -> DDPBenchmark:
    """DDP benchmark (section 5.1) with a charge-sustaining method:

    * ``interpolate`` (the thesis's Figs. 5.3-5.4): one backward pass with the terminal penalty of
      Eq. (5.11) towards ``soc_target``, forward traces from several initial SOCs around it, and
      the fuel interpolated (least squares, linear) to zero SOC change;
    * ``hard``: SOC_N within one SOC grid step of SOC_0 = ``soc_target``;
    * ``penalty``: Eq. (5.11) alone, one trace from ``soc_target``.
    """
    import time

    from splitsearch.powertrain.cycles import M_PER_MILE
    from splitsearch.sim.simulate import LITERS_PER_GALLON

    start = time.perf_counter()
    problem = DPProblem.build(powertrain, cycle, grids)
    terminal = "hard" if charge == "hard" else "penalty"
    if charge not in ("interpolate", "hard", "penalty"):
        raise ConfigError(f"charge {charge!r}: allowed: interpolate, hard, penalty")
    backward = backward_pass(problem, terminal, soc_target, weight, progress)
    socs = [soc_target] if charge != "interpolate" else list(np.linspace(soc_target - soc_spread, soc_target + soc_spread, n_traces))
    traces = [forward_pass(problem, backward, s) for s in socs]
    main = min(traces, key=lambda r: abs(r.soc_start - soc_target))
    seconds = time.perf_counter() - start
    diagnosis = None
    if not main.feasible:
        step = backward.blocked_step if backward.blocked_step is not None else main.infeasible_step
        diagnosis = diagnose_step(problem, step, soc_target)
        diagnosis["cause"] = backward.blocked_cause or "no path from this state"
        hint = " (an engine-speed grid effect is likely: try --mg1-control next_speed)" if grids.mg1_control == "torque_grid" else ""
        if backward.blocked_step is None:
            # other states can finish the cycle, the trace's own state cannot (with the MG1 torque
            # grid, typically an off-grid engine speed whose reachable next speeds miss the grid's)
            diagnosis["binding_constraint"] = f"the state reached (SOC {main.soc_end:.3f}) has no feasible continuation{hint}"
        elif diagnosis["cause"] == "no reachable continuation":
            # inputs exist at this step, but none lands on a state from which the rest of the
            # cycle can be driven (the limits bind over more than one step, or the grids do not
            # reach each other)
            diagnosis["binding_constraint"] = (f"reachability: every input lands where the rest of the cycle cannot be driven "
                                               f"(the latest step with no way through; earlier steps can fail too){hint}")
    distance_m = float(np.trapezoid(problem.speeds_mps, dx=problem.dt_s))
    miles = distance_m / M_PER_MILE
    density = powertrain.engine.fuel_density_g_per_l

    def mpg(fuel_g):
        return miles / (fuel_g / density / LITERS_PER_GALLON) if fuel_g > 0 else float("inf")

    feasible = [t for t in traces if t.feasible]
    corrected = float("nan")
    if charge == "interpolate" and len(feasible) >= 2:
        dsoc = np.array([t.soc_end - t.soc_start for t in feasible])
        fuel = np.array([t.fuel_g for t in feasible])
        slope, intercept = np.polyfit(dsoc, fuel, 1)
        corrected_fuel = float(intercept)
        corrected = mpg(corrected_fuel)
    elif main.feasible:
        corrected_fuel = main.fuel_g
        corrected = mpg(main.fuel_g)
    summary = {
        "design": powertrain.design.code,
        "mode2": powertrain.mode2.code if powertrain.mode2 else None,
        "vehicle": powertrain.vehicle.name,
        "cycle": cycle.name,
        "grid": (
            f"w_e {len(grids.engine_speed_radps)} x SOC {len(grids.soc)} x throttle {len(grids.throttle)} x "
            f"T_MG1 {len(grids.mg1_torque_nm)}" + (" + engine off" if grids.engine_off else "")
            + (" | engine on: next grid speed (MG1 torque solved)" if grids.mg1_control == "next_speed" else "")
        ),
        "engine_off": grids.engine_off,
        "mg1_control": grids.mg1_control,
        "charge_sustaining": charge,
        "feasible": main.feasible,
        "infeasible_step": None if diagnosis is None else diagnosis["step"],
        "infeasibility": diagnosis,
        "fuel_g": main.fuel_g,
        "fuel_economy_mpg": mpg(main.fuel_g) if main.feasible else float("nan"),
        "soc_start": main.soc_start,
        "soc_end": main.soc_end,
        "soc_corrected_mpg": corrected,
        "traces": [{"soc_start": t.soc_start, "soc_end": t.soc_end, "fuel_g": t.fuel_g, "feasible": t.feasible} for t in traces],
        "audit": main.audit,
        "solve_s": round(seconds, 2),
    }
    return DDPBenchmark(summary, main, traces)


CONSTRAINT_NAMES = ("engine_speed", "engine_accel", "mg1_speed", "mg2_speed", "mg1_torque", "mg2_torque", "battery_power")


def diagnose_step(problem: DPProblem, k: int, soc: float) -> dict:
    """Which constraint of Eq. (5.12) (or the battery) blocks step k: for every engine speed and
    control of every mode (engine on), count the inputs that fail *only* that constraint."""
    g, pt = problem.grids, problem.powertrain
    dt = problem.dt_s
    r_w, fd = pt.vehicle.wheel_radius_m, pt.vehicle.final_drive_ratio
    v0, v1 = problem.speeds_mps[k], problem.speeds_mps[k + 1]
    w_out0, w_out1 = v0 * fd / r_w, v1 * fd / r_w
    dw_out = (w_out1 - w_out0) / dt
    t_road = float(pt.road_load_force_n(0.5 * (v0 + v1))) * r_w / fd
    only = dict.fromkeys(CONSTRAINT_NAMES, 0)
    total = 0
    all_fails = []
    for numbers in problem.modes:
        M, N = numbers.M, numbers.N
        w0 = g.engine_speed_radps[:, None, None]
        t_e = pt.engine.torque_from_throttle(g.throttle[None, :, None], w0)
        if g.mg1_control == "next_speed":  # inputs: throttle x next grid speed, MG1 and MG2 solved (no braking)
            w1 = np.broadcast_to(g.engine_speed_radps[None, None, :], (g.n_on, len(g.throttle), g.n_on))
            dw_e = (w1 - w0) / dt
            t1, t2 = _solve_rows(M, 2, 3, dw_e - M[0, 0] * t_e + M[0, 1] * t_road, dw_out - M[1, 0] * t_e + M[1, 1] * t_road)
        else:
            t1 = g.mg1_torque_nm[None, None, :]
            t2 = (dw_out - M[1, 0] * t_e + M[1, 1] * t_road - M[1, 2] * t1) / M[1, 3]
            dw_e = M[0, 0] * t_e - M[0, 1] * t_road + M[0, 2] * t1 + M[0, 3] * t2
            w1 = w0 + dt * dw_e
        wm1_0, wm2_0 = N[0, 0] * w0 + N[0, 1] * w_out0, N[1, 0] * w0 + N[1, 1] * w_out0
        wm1_1, wm2_1 = N[0, 0] * w1 + N[0, 1] * w_out1, N[1, 0] * w1 + N[1, 1] * w_out1
        wm1, wm2 = 0.5 * (wm1_0 + wm1_1), 0.5 * (wm2_0 + wm2_1)
        lo1, hi1 = pt.mg1.torque_limits(wm1)
        lo2, hi2 = pt.mg2.torque_limits(wm2)
        p = pt.mg1.electrical_power(wm1, t1) + pt.mg2.electrical_power(wm2, t2) + pt.vehicle.accessory_power_w
        p_lo, p_hi = pt.battery.power_limits(soc)
        fails = {
            "engine_speed": (w1 < g.engine_speed_radps[0]) | (w1 > g.engine_speed_radps[-1]),
            "engine_accel": np.abs(dw_e) > g.engine_accel_limit_radps2,
            "mg1_speed": np.maximum(np.abs(wm1_0), np.abs(wm1_1)) > pt.mg_max_speed_radps(1),
            "mg2_speed": np.maximum(np.abs(wm2_0), np.abs(wm2_1)) > pt.mg_max_speed_radps(2),
            "mg1_torque": (t1 < lo1) | (t1 > hi1),
            "mg2_torque": (t2 < lo2) | (t2 > hi2),
            "battery_power": (p < p_lo) | (p > p_hi),
        }
        fails = {name: np.broadcast_to(v, t2.shape) for name, v in fails.items()}
        all_fails.append(fails)
        count = sum(v.astype(int) for v in fails.values())
        for name, v in fails.items():
            only[name] += int((v & (count == 1)).sum())
        total += int(t2.size)
    if any(only.values()):
        binding = max(only, key=only.get)
    else:  # every input breaks several limits: name the one broken most often
        broken = {name: 0 for name in CONSTRAINT_NAMES}
        for numbers_fails in all_fails:
            for name, v in numbers_fails.items():
                broken[name] += int(v.sum())
        binding = max(broken, key=broken.get)
    return {"step": k, "time_s": k * dt, "speed_mps": [float(v0), float(v1)], "binding_constraint": binding,
            "inputs_failing_only_this": only, "inputs": total}


# ----------------------------------------------------------------------------------- rule-based in the DP model
def rule_based_trajectory(problem: DPProblem, soc0: float, reachable: Backward | None = None) -> DPResult:
    """The rule-based controller of Table 2.1 driven through the DP's own model and grids.

    Each step, the controller (:class:`splitsearch.simulate.RuleBasedController`) decides engine
    on/off and its power from the step's wheel-power demand; among the DP's feasible transitions
    from the actual state, the one closest to that decision is taken (engine on: next engine
    speed nearest the optimal-line speed for the power, then engine power nearest the command;
    engine off: the least MG1 torque). Used as the optimality sanity check of the DP: on the same
    model, grid and cycle the DP must not need more fuel. With ``reachable`` (a backward pass),
    only transitions from which the cycle can still be finished are taken — its feasibility is
    used, not its costs — so the rules do not steer into a dead end of the grid.
    """
    import pandas as pd

    from splitsearch.sim.simulate import ControllerInput, RuleBasedController

    g, pt = problem.grids, problem.powertrain
    controller = RuleBasedController(pt)
    ool = pt.engine.optimal_line()
    mass = pt.mass_kg
    on = False if g.engine_off else True
    w_e = 0.0 if not on else float(g.engine_speed_radps[0])
    soc, mode = float(soc0), 0
    rows, fuel, infeasible = [], 0.0, None
    for k in range(problem.n_steps):
        v0, v1 = problem.speeds_mps[k], problem.speeds_mps[k + 1]
        v_mid = 0.5 * (v0 + v1)
        p_d = (mass * (v1 - v0) / problem.dt_s + float(pt.road_load_force_n(v_mid))) * v_mid
        decision = controller.decide(ControllerInput(k * problem.dt_s, v0, p_d, soc, w_e, on, mode))
        tr = with_shifts(problem, k, stage_transitions(problem, k, source_speeds=[w_e] if on else [], from_off=not on, mode=mode), mode)
        soc_next, ok = soc_step(problem, tr, np.array([soc]))
        ok = ok[:, 0] & (tr.dest_mode == mode)
        if reachable is not None:
            i0, i1, f = speed_weights(problem, tr)
            ok &= violation_rows(np.ascontiguousarray(reachable.violation[k + 1]), i0, i1, f, np.ascontiguousarray(soc_next[:, 0]), g.soc) <= FEASIBLE_TOL
        if not ok.any():
            infeasible = k
            break
        dest_on = (tr.kind == 0) | (tr.kind == 2)
        if decision.engine_on and (ok & dest_on).any():
            target = float(np.clip(ool.speed_for_power(max(decision.engine_power_w, 1.0)), g.engine_speed_radps[0], g.engine_speed_radps[-1]))
            power = tr.detail["t_e"] * tr.detail["w_e_mid"]
            score = ((tr.dest_speed - target) / (g.engine_speed_radps[1] - g.engine_speed_radps[0])) ** 2 + ((power - decision.engine_power_w) / 1e3) ** 2
            score = np.where(ok & dest_on, score, np.inf)
        elif not decision.engine_on and (ok & ~dest_on).any():
            score = np.where(ok & ~dest_on, np.abs(tr.detail["t1"]), np.inf)
        else:
            score = np.where(ok, tr.fuel_g, np.inf)  # the decision cannot be followed: least fuel
        best = int(np.argmin(score))
        fuel += float(tr.fuel_g[best])
        rows.append({"step": k, "engine_on_decision": decision.engine_on, "kind": int(tr.kind[best]), "fuel_g": float(tr.fuel_g[best]),
                     "soc": soc, "soc_next": float(soc_next[best, 0])})
        soc = float(soc_next[best, 0])
        on = int(tr.kind[best]) in (0, 2)
        w_e = float(tr.dest_speed[best]) if on else 0.0
    return DPResult(pd.DataFrame(rows), fuel, float(soc0), soc, infeasible is None, infeasible, {})
