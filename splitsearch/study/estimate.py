"""A near-optimal fuel estimate of one design on one cycle without dynamic programming (issue 16,
item 4; in the spirit of Zhang and Peng's PEARS): rank many designs fast, leave the answer to the DDP.

1. Every step's feasible operating options, their fuel and battery current
   (:mod:`splitsearch.study.estimate_options`: quasi-static, one step model, the DP's limits).
2. One equivalence factor s for the whole cycle: each step takes the option minimising

       fuel_g + s · FC̄ · V_oc(SOC_0) · I · Δt,

   the battery's chemical energy V_oc·I·Δt priced at the engine's mean fuel per shaft energy FC̄
   (:func:`splitsearch.sim.ecms.fuel_factor_g_per_j`, Eq. 6.11) times s. With V_oc and R taken at
   the start SOC, ΔSOC = −Σ I Δt / Q_max (Eq. 2.12 as a Coulomb count) is linear in the per-step
   choices, so the cost is the Lagrangian of "least fuel subject to ΔSOC = 0": each step's choice
   is a vertex of the lower convex hull of its options in the (current, fuel) plane and moves to
   lower currents as s grows, ΔSOC(s) is non-decreasing and piecewise constant, and bisection on
   s over the hulls' breakpoints finds the charge-balancing factor exactly (no tolerance).
3. The options hold the engine speed, so between steps the choice jumps it (and the MG speeds)
   at no cost; those jumps' kinetic energy is separable by step (:func:`inertia_current_a`: each
   option's inertial work over its step refunded), so the current priced in 2. includes it and
   the choice does not pump energy through the free jumps.
4. The chosen operating points are replayed through the battery model (Eqs. 2.12-2.13 at the
   actual SOC) for the SOC trace, with the jumps' kinetic energy (:func:`speed_jump_energy_j`)
   drawn from the battery at unit efficiency, and the fuel is SOC-corrected exactly as the DDP's
   (:func:`splitsearch.dp.soc_correction.soc_corrected_fuel_g`).

Simplifications (stated; the DDP has none of them): no engine dynamics (any engine speed, and
engine on/off, from one step to the next; only the jumps' kinetic energy is priced, at unit
efficiency); a dual-mode design holds one mode between the step boundaries where a synchronous shift
is kinematically possible (:func:`splitsearch.study.estimate_hulls.shift_segments`: the joining MG
can rest for the engine at rest or at some speed of the grid's range), not only where the engine
actually is at that speed (the DDP); the battery's power limits at the start SOC and no SOC window
within the cycle. The estimate is meant to rank designs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from splitsearch.jit import njit_cached

from splitsearch.dp.soc_correction import describe as describe_correction
from splitsearch.dp.soc_correction import soc_corrected_fuel_g
from splitsearch.errors import ConfigError
from splitsearch.powertrain.step import OutputMotion, StepModel, kinetic_energy_j
from splitsearch.sim.ecms import fuel_factor_g_per_j
from splitsearch.study.estimate_hulls import Balance, Hulls, balance, balance_segments, lower_hulls, mode_hulls, shift_segments, soc_change  # noqa: F401
from splitsearch.study.estimate_options import (EstimateGrid, OptionTable, binding_limit, build_options, off_brake_only, off_given_mg1,
                                                off_given_mg2, output_motion)
from splitsearch.units import fuel_economy_mpg

TABLE_COLUMNS = ("design", "mode2", "vehicle", "cycle", "grid", "feasible", "balanced", "equivalence_factor", "fuel_g",
                 "fuel_economy_mpg", "soc_start", "soc_end", "soc_corrected_mpg", "reason", "seconds")


@njit_cached()
def integrate_soc(power_w, soc0, soc_axis, voc_v, r_dis_ohm, r_chg_ohm, dt_per_capacity):
    """SOC at every step boundary for battery powers held over each step: Eqs. (2.12)-(2.13) with
    the physical root I = (V_oc − sqrt(V_oc² − 4PR)) / 2R at the SOC of each step's start (as
    :meth:`splitsearch.powertrain.components.Battery.current`)."""
    n = power_w.size
    soc = np.empty(n + 1)
    soc[0] = soc0
    for k in range(n):
        voc = np.interp(soc[k], soc_axis, voc_v)
        r = np.interp(soc[k], soc_axis, r_dis_ohm) if power_w[k] >= 0 else np.interp(soc[k], soc_axis, r_chg_ohm)
        disc = max(voc * voc - 4.0 * power_w[k] * r, 0.0)
        soc[k + 1] = soc[k] - (voc - np.sqrt(disc)) / (2.0 * r) * dt_per_capacity
    return soc


@dataclass
class EstimateResult:
    """The estimate of one design on one cycle: ``summary`` (figures, the balance), ``frame`` (one row per step)."""

    summary: dict
    columns: dict  # one array per column, one row per step (empty when infeasible)
    balance: Balance | None = None
    table: OptionTable | None = field(default=None, repr=False)

    @property
    def feasible(self) -> bool:
        return bool(self.summary["feasible"])

    def to_pandas(self) -> pd.DataFrame:
        """One row per step: the chosen option, its torques and mid-step speeds, fuel, current, SOC."""
        return pd.DataFrame(self.columns)

    def row(self) -> dict:
        return {k: self.summary[k] for k in TABLE_COLUMNS}


@dataclass
class _Trace:
    """What :func:`soc_corrected_fuel_g` reads from a DP trajectory."""

    frame: dict  # columns (arrays), as read by the correction
    fuel_g: float
    soc_start: float
    soc_end: float


def estimate(powertrain, cycle, grid: EstimateGrid, soc_start: float, dt_s: float = 1.0, fuel_factor: float | None = None) -> EstimateResult:
    """The estimator (module docstring) for ``powertrain`` (one or two modes) over ``cycle``.
    ``fuel_factor``: FC̄ in g/J (default :func:`fuel_factor_g_per_j`; it only scales the reported
    equivalence factor, so a caller estimating one design on several cycles computes it once)."""
    start = time.perf_counter()
    powertrain.join_mg  # a dual-mode design must shift synchronously somewhere (section 4.3), as the DDP checks: ConfigError if not
    if cycle.duration_s < 2 * dt_s:
        raise ConfigError(f"cycle {cycle.name}: {cycle.duration_s:g} s is shorter than two steps of {dt_s:g} s")
    if not 0 < soc_start < 1:
        raise ConfigError(f"--soc-start {soc_start}: must be in (0, 1)")
    n = int(np.floor(cycle.duration_s / dt_s + 1e-9))
    speeds = cycle.speed_at(cycle.time_s[0] + dt_s * np.arange(n + 1))
    table = build_options(powertrain, speeds, dt_s, grid, soc_start)
    marks = [("options", time.perf_counter())]
    battery = powertrain.battery
    dt_per_capacity = dt_s / battery.capacity_c
    distance_m = float(np.trapezoid(speeds, dx=dt_s))
    summary = {"design": powertrain.design.code, "mode2": powertrain.mode2.code if powertrain.mode2 else None,
               "vehicle": powertrain.vehicle.name, "cycle": cycle.name, "grid": grid.describe(), "engine_off": grid.engine_off,
               "n_steps": n, "n_distinct_steps": len(table.pairs_mps), "options_per_step": table.n_options, "soc_start": soc_start,
               "feasible": False, "balanced": False, "equivalence_factor": float("nan"), "fuel_g": float("nan"),
               "fuel_economy_mpg": float("nan"), "soc_end": float("nan"), "soc_corrected_mpg": float("nan"), "reason": "",
               "infeasible_step": None, "binding_limit": None, "distance_m": distance_m}
    priced = inertia_current_a(powertrain, table, dt_s, soc_start)  # the options' inertial work refunded, priced with their currents
    bal, option, k, why = _choose(powertrain, table, priced, speeds, grid, dt_s)
    marks.append(("hulls and bisection", time.perf_counter()))
    if k is not None:
        limit, margin = binding_limit(powertrain, table.pairs_mps[table.step_pair[k]], dt_s, grid, soc_start)
        summary.update(infeasible_step=k, binding_limit=limit, seconds=time.perf_counter() - start,
                       reason=(f"no operating point drives step {k} (t = {k * dt_s:g} s, {speeds[k]:.2f} -> {speeds[k + 1]:.2f} m/s): "
                               f"binding {limit} (best option's margin {margin:+.3f})"))
        return EstimateResult(summary, {}, None, table)
    if why:
        summary.update(reason=why, seconds=time.perf_counter() - start)
        return EstimateResult(summary, {}, None, table)
    per_lam = (fuel_factor if fuel_factor is not None else fuel_factor_g_per_j(powertrain)) * float(battery.voc(soc_start)) * dt_s  # λ = s · FC̄ · V_oc · Δt
    summary.update(equivalence_factor=bal.lam / per_lam, balanced=bal.balanced, soc_change_coulomb=bal.soc_change,
                   bisection_probes=len(bal.iterations))
    if not bal.balanced and bal.soc_change < 0:
        summary.update(reason=bal.reason, seconds=time.perf_counter() - start)
        return EstimateResult(summary, {}, bal, table)
    frame = chosen_columns(powertrain, table, option, speeds, dt_s)
    jump_j = speed_jump_energy_j(powertrain, frame["engine_speed_radps"], frame["mode"] - 1, speeds[:-1])
    frame["speed_jump_power_w"] = jump_j / dt_s
    soc = integrate_soc(frame["battery_power_w"] + frame["speed_jump_power_w"], soc_start, battery.soc, battery.voc_v, battery.r_dis_ohm,
                        battery.r_chg_ohm, dt_per_capacity)
    frame["soc"], frame["soc_next"] = soc[:-1], soc[1:]
    fuel = float(frame["fuel_g"].sum())
    corrected, figures = soc_corrected_fuel_g(powertrain, _Trace(frame, fuel, soc_start, float(soc[-1])), dt_s)
    density = powertrain.engine.fuel_density_g_per_l
    summary.update(feasible=True, fuel_g=fuel, fuel_economy_mpg=fuel_economy_mpg(distance_m, fuel, density), soc_end=float(soc[-1]),
                   soc_corrected_mpg=fuel_economy_mpg(distance_m, corrected, density), soc_correction=describe_correction(figures),
                   soc_min=float(soc.min()), soc_max=float(soc.max()),
                   soc_window_ok=bool(battery_window(powertrain)[0] <= soc.min() and soc.max() <= battery_window(powertrain)[1]),
                   reason=bal.reason, mode_changes=int((np.diff(frame["mode"]) != 0).sum()),
                   engine_starts=int((np.diff(frame["engine_on"].astype(int)) > 0).sum()), speed_jump_mj=float(jump_j.sum()) / 1e6,
                   seconds=time.perf_counter() - start)
    marks.append(("replay", time.perf_counter()))
    summary["stage_ms"] = {name: 1e3 * (t - (marks[i - 1][1] if i else start)) for i, (name, t) in enumerate(marks)}
    return EstimateResult(summary, frame, bal, table)


def _choose(powertrain, table: OptionTable, priced: tuple, speeds_mps: np.ndarray, grid: EstimateGrid, dt_s: float):
    """(balance, the option of every step, the first step no option drives or None, why no mode
    sequence drives the cycle or ''). One mode: the hulls' choice. Two modes: one mode per run of steps
    between synchronous shift points (:func:`splitsearch.study.estimate_hulls.shift_segments`)."""
    dt_per_capacity = dt_s / powertrain.battery.capacity_c
    if len(powertrain.modes) < 2:
        hulls = Hulls.of(table, priced)
        dead = np.flatnonzero(hulls.counts[table.step_pair] == 0)
        if dead.size:
            return None, None, int(dead[0]), ""
        bal = balance(table, hulls, dt_per_capacity, priced)
        return bal, hulls.choice(bal.lam)[table.step_pair], None, ""
    by_mode = mode_hulls(table, priced)
    alive = np.stack([h.counts > 0 for h in by_mode])[:, table.step_pair]  # (modes, steps)
    dead = np.flatnonzero(~alive.any(axis=0))
    if dead.size:
        return None, None, int(dead[0]), ""
    starts = shift_segments(powertrain, speeds_mps, grid.engine_speed_radps, powertrain.config.controller.shift_speed_tolerance_radps)
    bad = np.flatnonzero(~(np.minimum.reduceat(alive.astype(np.int8), starts, axis=1) > 0).any(axis=0))
    if bad.size:
        a, b = int(starts[bad[0]]), int(starts[bad[0] + 1] - 1 if bad[0] + 1 < starts.size else alive.shape[1] - 1)
        return None, None, None, (f"no single mode drives steps {a}-{b} (t = {a * dt_s:g}-{(b + 1) * dt_s:g} s) and no synchronous "
                                  "shift is possible between them")
    bal, choice = balance_segments(table, by_mode, starts, dt_per_capacity, priced)
    return bal, choice.per_step(choice.option), None, ""


def speed_jump_energy_j(powertrain, engine_speed_radps, mode, output_start_mps) -> np.ndarray:
    """Per step: the kinetic energy ½ ΩᵀJΩ (:func:`splitsearch.powertrain.step.kinetic_energy_j`) that the jump
    of the engine speed (and of the MG speeds, Eq. 4.8 in each step's mode) at the step's start takes (> 0)
    or gives back (< 0), the output at the step's start speed; the engine is at rest before the first step.

    The options hold the engine speed over a step (ω̇_e = 0), so the choice lets it jump between
    steps at no cost; the estimate's replay charges these jumps to the battery at unit efficiency
    (the least they can cost; the DDP pays them through Eq. 3.4's engine row), so the energy balance
    of the replayed trajectory holds and the SOC correction prices it like any other battery energy."""
    w_e = np.asarray(engine_speed_radps, dtype=float)
    w_out = np.asarray(powertrain.output_speed_radps(np.asarray(output_start_mps, dtype=float)), dtype=float)
    N = np.stack([np.asarray(m.N, dtype=float) for m in powertrain.modes])[np.asarray(mode, dtype=int)]  # (n, 2, 2)

    def energy(w, n):
        return kinetic_energy_j(powertrain.inertias, w, w_out, n[:, 0, 0] * w + n[:, 0, 1] * w_out, n[:, 1, 0] * w + n[:, 1, 1] * w_out)

    return energy(w_e, N) - energy(np.r_[0.0, w_e[:-1]], np.concatenate([N[:1], N[:-1]]))


def inertia_current_a(powertrain, table: OptionTable, dt_s: float, soc0: float) -> tuple[np.ndarray, np.ndarray]:
    """The current that prices, per step and option, the engine-speed jumps of :func:`speed_jump_energy_j`,
    as (extra_a, key) for :func:`lower_hulls`: (U, K) per distinct (mode, engine speed) and the (O,) key of each option.

    Summed over a trajectory, the jumps' energy telescopes: Σ_k [KE(o_k, v_k) − KE(o_{k−1}, v_k)] =
    −Σ_k W_k(o_k) + KE(o_last, v_N) − KE(rest, v_0), where W_k(o) = KE(o, v_{k+1}) − KE(o, v_k) is the
    work the option's own MG torques do on the engine and MG inertias over step k (engine speed held,
    the MG speeds following the output, Eq. 4.8). So the jumps are separable by step: the option's
    inertial work is refunded at unit efficiency (as the current −W / (V_oc Δt) at the start SOC),
    and the choice prices them exactly but for the two end terms (the engine at rest at the start,
    the last option's kinetic energy at the end), which only the replay charges."""
    pt = powertrain
    J1, J2 = float(pt.inertias[2]), float(pt.inertias[3])
    w0 = np.asarray(pt.output_speed_radps(table.pairs_mps[:, 0]), dtype=float)[:, None]
    w1 = np.asarray(pt.output_speed_radps(table.pairs_mps[:, 1]), dtype=float)[:, None]
    # the work depends on the option through its mode and engine speed only: computed per distinct pair of them
    keys, column = np.unique(np.stack([table.mode.astype(float), table.engine_speed_radps]), axis=1, return_inverse=True)
    N = np.stack([np.asarray(m.N, dtype=float) for m in pt.modes])[keys[0].astype(int)]  # (K, 2, 2)
    work = 0.0
    for J, row in ((J1, 0), (J2, 1)):
        a, b = (N[:, row, 0] * keys[1])[None, :], N[:, row, 1][None, :]
        work = work + 0.5 * J * ((a + b * w1) ** 2 - (a + b * w0) ** 2)
    return np.ascontiguousarray(work * (-1.0 / (float(pt.battery.voc(soc0)) * dt_s))), column.ravel().astype(np.int64)


def off_torques(powertrain, step: StepModel, out, t1_given, t2_given):
    """(T_MG1, T_MG2, T_brake) of engine-off options, each of its kind (the given machine's torque, nan for
    the solved one; both 0: the brake alone), by the option table's functions."""
    t1, t2, t_b = (np.zeros(t1_given.size) for _ in range(3))
    kinds = ((~np.isnan(t1_given) & np.isnan(t2_given), lambda o, r: off_given_mg1(step, o, t1_given[r])),
             (np.isnan(t1_given) & ~np.isnan(t2_given), lambda o, r: off_given_mg2(powertrain, step, o, t2_given[r])),
             (~np.isnan(t1_given) & ~np.isnan(t2_given), lambda o, r: off_brake_only(step, o)))
    for mask, solve in kinds:
        rows = np.flatnonzero(mask)
        if rows.size:
            sub = OutputMotion(*(np.asarray(f)[rows] for f in (out.start_radps, out.end_radps, out.accel_radps2, out.torque_nm)))
            a, b, c, _ = solve(sub, rows)
            t1[rows], t2[rows], t_b[rows] = a, b, c
    return t1, t2, t_b


def battery_window(powertrain) -> tuple[float, float]:
    """The battery's SOC window ([battery] soc_min, soc_max): the estimate does not hold the SOC in it
    within the cycle (the DDP does); ``soc_window_ok`` says whether the replayed SOC stayed inside."""
    section = powertrain.config.battery
    return float(section.soc_min), float(section.soc_max)


def chosen_columns(powertrain, table: OptionTable, option: np.ndarray, speeds_mps: np.ndarray, dt_s: float) -> dict:
    """Columns (one row per step) for the chosen options, their torques and mid-step speeds re-evaluated by the
    step model (the same calls as the option table; the battery power must agree with it)."""
    n = option.size
    cols = {name: np.zeros(n) for name in ("engine_torque_nm", "mg1_torque_nm", "mg2_torque_nm", "brake_torque_nm",
                                            "engine_speed_mid_radps", "mg1_speed_mid_radps", "mg2_speed_mid_radps", "battery_power_w")}
    pairs = np.stack([speeds_mps[:-1], speeds_mps[1:]], axis=1)
    for m, mode in enumerate(powertrain.modes):
        step = StepModel(powertrain, mode)
        for on in (True, False):
            rows = np.flatnonzero((table.mode[option] == m) & (table.engine_on[option] == on))
            if not rows.size:
                continue
            out = output_motion(powertrain, pairs[rows], dt_s, 1)
            j = option[rows]
            w_e, t_e = table.engine_speed_radps[j], table.engine_torque_nm[j]
            if on:
                t1, t2, t_b = step.landing_torques(out, 0.0, t_e, w_e)
                state = step.evaluate(out, w_e, w_e, t_e, t1, t2, t_b)
            else:
                t1, t2, t_b = off_torques(powertrain, step, out, table.mg1_torque_nm[j], table.mg2_torque_nm[j])
                state = step.evaluate(out, w_e, w_e, t_e, t1, t2, t_b)
            for name, value in (("engine_torque_nm", t_e), ("mg1_torque_nm", t1), ("mg2_torque_nm", t2), ("brake_torque_nm", t_b),
                                ("engine_speed_mid_radps", state.engine_mid_radps), ("mg1_speed_mid_radps", state.mg1_mid_radps),
                                ("mg2_speed_mid_radps", state.mg2_mid_radps), ("battery_power_w", state.battery_power_w())):
                cols[name][rows] = value
    pair_rows = table.step_pair
    return {"step": np.arange(n), "time_s": dt_s * np.arange(n), "speed_mps": speeds_mps[:-1], "speed_next_mps": speeds_mps[1:],
            "mode": table.mode[option] + 1, "engine_on": table.engine_on[option], "option": option,
            "engine_speed_radps": table.engine_speed_radps[option], **cols,
            "fuel_g": table.fuel_g[pair_rows, option], "current_a": table.current_a[pair_rows, option]}
