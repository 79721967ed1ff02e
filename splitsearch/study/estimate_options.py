"""The operating options of the fuel estimator (``splitsearch estimate``): for every step of a cycle
and every feasible operating point of a design, the fuel and the battery current.

Quasi-static, after Zhang and Peng's PEARS: the engine holds its speed over a step (engine
acceleration ignored, so the engine row of Ω̇ = M T, Eq. 3.4, is imposed with ω̇_e = 0) and the
output follows the cycle. An option is a mode (both modes of a dual-mode design at every step),
and either

* engine on: a grid engine speed × a throttle (engine torque from Eq. 2.5's map), the MG1 and MG2
  torques from rows 0 and 1 of Eq. (3.4) (the friction brake where MG2 would regenerate beyond its
  limit) — :meth:`~splitsearch.powertrain.step.StepModel.landing_torques` with zero engine acceleration;
* engine off (where ``engine_off``): the engine held at rest by the one-way clutch (the locked
  model), as the DDP's engine-off transitions (:func:`splitsearch.dp.transitions._from_off`):
  MG1's torque from a grid and MG2's from the output row; MG2's torque from the same grid (within
  its limits) and MG1's from the output row, so that the options do not depend on which machine
  is called MG1 (MG-relabelled twins agree); and, while decelerating, the friction brake alone.

Every option goes through the one step model (:class:`~splitsearch.powertrain.step.StepModel`) and
the DP's limit check (:func:`splitsearch.dp.transitions.limits_ok`: MG speeds and torques, a brake
that only brakes), and the battery power limits at the start SOC. The battery current of Eq. (2.13)
is taken at the start SOC (V_oc and R there): a Coulomb count whose ΔSOC is linear in the per-step
choice (see :mod:`splitsearch.study.estimate`). Steps with the same pair of cycle speeds share
their options (FTP75: 1874 steps, 996 distinct pairs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splitsearch.config import Grid
from splitsearch.dp.transitions import limits_ok
from splitsearch.errors import ConfigError
from splitsearch.powertrain.step import OutputMotion, StepModel
from splitsearch.study.estimate_kernel import option_kernel
from splitsearch.units import RADPS_PER_RPM


# The default grid: the [ddp] ranges at 200 rpm x 0.1 throttle (engine on) and 60 N·m of MG1 torque
# (engine off), 264 options a step for a two-mode design; chosen for the <= 20 ms goal per design
# and cycle, not by the comparison with the DDP (benchmarks/estimate_vs_ddp.py reports a finer one beside it).
DEFAULT_ENGINE_SPEED_STEP_RPM = 200.0
DEFAULT_THROTTLE_STEP = 0.1
DEFAULT_MG1_TORQUE_STEP_NM = 60.0
MAX_OPTION_GRID_POINTS = 100_000  # per grid axis; the memory guard (estimate_memory_bytes) bounds the product


@dataclass(frozen=True)
class EstimateGrid:
    """The estimator's operating-point grid: engine speeds × throttles (engine on), MG1 torques
    (engine off). The defaults are the ``[ddp]`` ranges at coarser steps (a stated choice: the
    estimator ranks, the DDP gives the answer)."""

    engine_speed_radps: np.ndarray
    throttle: np.ndarray
    mg1_torque_nm: np.ndarray
    engine_off: bool

    @classmethod
    def from_section(cls, section, engine_speed_step_rpm: float = DEFAULT_ENGINE_SPEED_STEP_RPM, throttle_step: float = DEFAULT_THROTTLE_STEP,
                     mg1_torque_step_nm: float = DEFAULT_MG1_TORQUE_STEP_NM, engine_off: bool | None = None) -> "EstimateGrid":
        """From a ``[ddp]`` section's ranges with these steps (validated like any grid)."""
        grids = {}
        for name, key, step in (("--engine-speed-step-rpm", "engine_speed_rpm", engine_speed_step_rpm),
                                ("--throttle-step", "throttle", throttle_step), ("--mg1-torque-step-nm", "mg1_torque_nm", mg1_torque_step_nm)):
            base = getattr(section, key)
            span = base.stop - base.start
            if not (isinstance(step, (int, float)) and np.isfinite(step) and 0 < step <= span):
                raise ConfigError(f"{name} {step!r}: must be > 0 and at most the [ddp.{key}] range ({span:g})")
            count = np.floor(span / step + 1e-9) + 1  # before any allocation (Grid.count)
            if count > MAX_OPTION_GRID_POINTS:
                raise ConfigError(f"{name} {step!r}: makes {count:.3g} points over the [ddp.{key}] range ({span:g}), "
                                  f"more than {MAX_OPTION_GRID_POINTS:g}; use a step >= {span / (MAX_OPTION_GRID_POINTS - 1):.3g}")
            grids[key] = Grid(start=base.start, stop=base.stop, step=float(step)).values()
        return cls(grids["engine_speed_rpm"] * RADPS_PER_RPM, grids["throttle"], grids["mg1_torque_nm"],
                   section.engine_off if engine_off is None else bool(engine_off))

    @property
    def options_per_mode(self) -> int:
        return len(self.engine_speed_radps) * len(self.throttle) + (2 * len(self.mg1_torque_nm) + 1 if self.engine_off else 0)

    def describe(self) -> str:
        rpm = self.engine_speed_radps / RADPS_PER_RPM
        text = (f"engine {rpm[0]:g}-{rpm[-1]:g} rpm x {len(rpm)} speeds x {len(self.throttle)} throttles")
        return text + (f" + engine off x {len(self.mg1_torque_nm)} MG1 or MG2 torques + brake only" if self.engine_off else "")


@dataclass
class OptionTable:
    """Every option of every distinct step (speed pair): flat arrays over (pair, option).

    ``fuel_g`` and ``current_a`` are +inf / nan where the option is infeasible; the options are
    described by ``mode``, ``engine_on``, ``engine_speed_radps``, ``engine_torque_nm`` and
    ``mg1_torque_nm`` / ``mg2_torque_nm`` (the grid value of the machine an engine-off option gives, nan
    for the one it solves and for engine-on options; both 0 for the brake alone)."""

    pairs_mps: np.ndarray  # (U, 2): cycle speed at the start and end of a step
    step_pair: np.ndarray  # (N,): the pair of each step
    fuel_g: np.ndarray  # (U, O)
    current_a: np.ndarray  # (U, O), > 0 discharging
    battery_power_w: np.ndarray  # (U, O); all nan (a read-only view) from the compiled kernel
    feasible: np.ndarray  # (U, O)
    mode: np.ndarray  # (O,)
    engine_on: np.ndarray
    engine_speed_radps: np.ndarray
    engine_torque_nm: np.ndarray
    mg1_torque_nm: np.ndarray
    mg2_torque_nm: np.ndarray

    @property
    def n_options(self) -> int:
        return self.mode.size

    @property
    def group_starts(self) -> np.ndarray:
        """Boundaries of the runs of options of one mode and engine speed (engine on, across the
        throttles) or one mode's engine-off options of one kind (MG1 given, MG2 given, brake alone), and the end."""
        key = np.stack([self.mode, self.engine_on, self.engine_speed_radps, np.isnan(self.mg1_torque_nm), np.isnan(self.mg2_torque_nm)])
        change = np.flatnonzero((np.diff(key, axis=1) != 0).any(axis=0)) + 1
        return np.r_[0, change, self.mode.size].astype(np.int64)


def step_pairs(speeds_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distinct (v_k, v_k+1) pairs, the pair of each step)."""
    v = np.asarray(speeds_mps, dtype=float)
    a, b = v[:-1], v[1:]
    order = np.lexsort((b, a))  # as np.unique(..., axis=0) (sorted by start, then end speed), without its slow row view
    sa, sb = a[order], b[order]
    first = np.r_[True, (sa[1:] != sa[:-1]) | (sb[1:] != sb[:-1])]
    inverse = np.empty(order.size, dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    return np.stack([sa[first], sb[first]], axis=1), inverse


def output_motion(powertrain, pairs_mps: np.ndarray, dt_s: float, ndim: int) -> OutputMotion:
    """:meth:`StepModel.output_over_step` for every pair at once, shaped (U, 1, ...) to broadcast over options."""
    shape = (len(pairs_mps),) + (1,) * (ndim - 1)
    w0 = np.asarray(powertrain.output_speed_radps(pairs_mps[:, 0]), dtype=float).reshape(shape)
    w1 = np.asarray(powertrain.output_speed_radps(pairs_mps[:, 1]), dtype=float).reshape(shape)
    road = np.asarray(powertrain.road_load_torque_nm(0.5 * (pairs_mps[:, 0] + pairs_mps[:, 1])), dtype=float).reshape(shape)
    return OutputMotion(w0, w1, (w1 - w0) / dt_s, -road)


def _battery_terms(powertrain, step: StepModel, out: OutputMotion, selected, fields, soc0: float):
    """Battery power and current (start SOC) of the options ``selected`` (an index into the full
    broadcast shape), each field (engine speed, engine torque, T_MG1, T_MG2, T_brake) picked there."""
    shape = np.broadcast_shapes(*(np.shape(f) for f in fields), np.shape(out.start_radps))
    pick = lambda x: np.broadcast_to(np.asarray(x, dtype=float), shape)[selected]  # noqa: E731
    w_e, t_e, t1, t2, t_brake = (pick(f) for f in fields)
    sub = OutputMotion(pick(out.start_radps), pick(out.end_radps), pick(out.accel_radps2), pick(out.torque_nm))
    p_batt = step.evaluate(sub, w_e, w_e, t_e, t1, t2, t_brake).battery_power_w()
    p_lo, p_hi = powertrain.battery.power_limits(soc0)
    within = (p_batt >= p_lo) & (p_batt <= p_hi)
    return p_batt, powertrain.battery.current(soc0, p_batt), within


def engine_on_options(powertrain, step: StepModel, out: OutputMotion, grid: EstimateGrid, soc0: float, dt_s: float):
    """(fuel_g, current_a, p_batt_w, feasible) over (pair, engine speed × throttle), the engine at
    constant speed over the step (ω̇_e = 0 in Eq. 3.4's engine row)."""
    w = grid.engine_speed_radps[None, :, None]  # (1, E, 1)
    t_e = powertrain.engine.torque_from_throttle(grid.throttle[None, None, :], w)  # (1, E, H)
    fuel_gps = powertrain.engine.fuel_rate(w, t_e)  # the mid-step engine speed is the grid speed: step-independent
    t1, t2, t_brake = step.landing_torques(out, 0.0, t_e, w)  # (U, E, H)
    ok = limits_ok(step.evaluate(out, w, w, t_e, t1, t2, t_brake))
    return _costed(powertrain, step, out, ok, (w, t_e, t1, t2, t_brake), np.broadcast_to(fuel_gps * dt_s, ok.shape), soc0)


def engine_off_options(powertrain, step: StepModel, out: OutputMotion, grid: EstimateGrid, soc0: float):
    """(fuel_g, current_a, p_batt_w, feasible) over (pair, 2G + 1) engine-off options (the locked model,
    no fuel): MG1's torque on the grid, then MG2's on the grid, then the brake alone (module docstring)."""
    g = grid.mg1_torque_nm[None, :]
    U, G = len(out.start_radps), g.size
    t1, t2, t_brake, ok = (np.empty((U, 2 * G + 1)) for _ in range(4))
    for part, (a, b, c, d) in enumerate((off_given_mg1(step, out, g), off_given_mg2(powertrain, step, out, g), off_brake_only(step, out))):
        cols = slice(part * G, part * G + b.shape[1]) if part < 2 else slice(2 * G, 2 * G + 1)
        t1[:, cols], t2[:, cols], t_brake[:, cols], ok[:, cols] = (np.broadcast_to(x, (U, cols.stop - cols.start)) for x in (a, b, c, d))
    ok = ok.astype(bool) & limits_ok(step.evaluate(out, 0.0, 0.0, 0.0, t1, t2, t_brake))
    return _costed(powertrain, step, out, ok, (0.0, 0.0, t1, t2, t_brake), np.zeros(ok.shape), soc0)


def off_given_mg1(step: StepModel, out: OutputMotion, t1):
    """Engine off, MG1's torque given: MG2's from the output row (:meth:`StepModel.mg2_with_brake`). (T1, T2, T_brake, usable)."""
    t2, t_brake = step.mg2_with_brake(out, 0.0, t1, 0.0, M=step.M_locked)
    return t1, t2, t_brake, np.ones(np.shape(t2), bool)


def off_given_mg2(powertrain, step: StepModel, out: OutputMotion, t2):
    """Engine off, MG2's torque given within its limits (at the brake rule's speed, as the DDP):
    MG1's from the output row (:meth:`StepModel.mg1_with_brake`); none where MG1 cannot move the
    output with the engine held. (T1, T2, T_brake, usable)."""
    M = step.M_locked
    lo2, hi2 = powertrain.mg2.torque_limits(step.mg_speeds(0.0, out.mid_radps)[1])
    usable = (t2 >= lo2 - 1e-9) & (t2 <= hi2 + 1e-9)
    if abs(M[1, 2]) <= 1e-12 * abs(M[1, 3]):
        z = np.zeros(np.shape(usable))
        return z, z + t2, z, np.zeros(np.shape(usable), bool)
    t1, t_brake = step.mg1_with_brake(out, 0.0, t2, 0.0, M=M)
    return t1, t2 + np.zeros(np.shape(t1)), t_brake, usable


def off_brake_only(step: StepModel, out: OutputMotion):
    """Engine off, both machines idle, the friction brake alone (decelerating steps only). (T1, T2, T_brake, usable)."""
    M = step.M_locked
    acc = np.asarray(out.accel_radps2, dtype=float)
    brake = (acc - M[1, 1] * np.asarray(out.torque_nm, dtype=float)) / M[1, 1]
    z = np.zeros(np.shape(brake))
    return z, z, brake, acc < 0


def _costed(powertrain, step, out, ok, fields, fuel_g, soc0):
    """The battery terms of the mechanically feasible options only (the costly part), inf/nan elsewhere."""
    selected = np.nonzero(ok)
    p_batt_sel, current_sel, within = _battery_terms(powertrain, step, out, selected, fields, soc0)
    feasible = np.zeros(ok.shape, dtype=bool)
    feasible[selected] = within
    current = np.full(ok.shape, np.nan)
    current[selected] = current_sel
    p_batt = np.full(ok.shape, np.nan)
    p_batt[selected] = p_batt_sel
    fuel = np.where(feasible, fuel_g, np.inf)
    return fuel, np.where(feasible, current, np.nan), p_batt, feasible


def build_options(powertrain, speeds_mps: np.ndarray, dt_s: float, grid: EstimateGrid, soc0: float, compiled: bool = True) -> OptionTable:
    """The option table of a design (every mode of ``powertrain``) over the steps between ``speeds_mps``:
    by the compiled kernel (:mod:`splitsearch.study.estimate_kernel`), or (``compiled=False``) by
    the numpy step-model path, the reference the kernel must match."""
    for mode in powertrain.modes:
        if not StepModel(powertrain, mode).solvable(2, 3):
            raise ConfigError(f"design {mode.design.code!r}: MG1 and MG2 cannot hold the engine speed and follow the cycle "
                              "independently (rows 0-1 of Eq. 3.4 are singular in their torques); the estimator needs both")
    pairs, inverse = step_pairs(speeds_mps)
    E, H, G = len(grid.engine_speed_radps), len(grid.throttle), len(grid.mg1_torque_nm)
    t_grid = np.asarray(powertrain.engine.torque_from_throttle(grid.throttle[None, :], grid.engine_speed_radps[:, None]), dtype=float)
    desc = []
    for m in range(len(powertrain.modes)):
        desc.append((np.full(E * H, m), np.ones(E * H, bool), np.repeat(grid.engine_speed_radps, H), t_grid.ravel(), np.full(E * H, np.nan),
                     np.full(E * H, np.nan)))
        if grid.engine_off:
            nan = np.full(G, np.nan)
            desc.append((np.full(2 * G + 1, m), np.zeros(2 * G + 1, bool), np.zeros(2 * G + 1), np.zeros(2 * G + 1),
                         np.r_[grid.mg1_torque_nm, nan, 0.0], np.r_[nan, grid.mg1_torque_nm, 0.0]))
    mode, on, w_e, t_e, t1, t2 = (np.concatenate([d[i] for d in desc]) for i in range(6))
    if compiled:
        fuel, cur, ok = _compiled(powertrain, pairs, dt_s, grid, soc0, t_grid, mode.size)
        pb = np.broadcast_to(np.nan, fuel.shape)  # not kept by the kernel (the chosen options' are re-evaluated): a view, no memory
    else:
        parts = []
        for step in (StepModel(powertrain, mode) for mode in powertrain.modes):
            fuel, cur, pb, ok = engine_on_options(powertrain, step, output_motion(powertrain, pairs, dt_s, 3), grid, soc0, dt_s)
            parts.append(tuple(a.reshape(len(pairs), E * H) for a in (fuel, cur, pb, ok)))
            if grid.engine_off:
                parts.append(engine_off_options(powertrain, step, output_motion(powertrain, pairs, dt_s, 2), grid, soc0))
        fuel, cur, pb, ok = (np.ascontiguousarray(np.concatenate([p[i] for p in parts], axis=1)) for i in range(4))
    return OptionTable(pairs, inverse, fuel, cur, pb, ok, mode.astype(np.int64), on, w_e, t_e, t1, t2)


def _compiled(powertrain, pairs, dt_s, grid, soc0, t_grid, n_options):
    """:func:`option_kernel` on the powertrain's numbers."""
    pt = powertrain
    out = output_motion(pt, pairs, dt_s, 1)
    out_cols = np.ascontiguousarray(np.stack([out.start_radps, out.end_radps, out.accel_radps2, out.torque_nm], axis=1), dtype=float)
    steps = [StepModel(pt, mode) for mode in pt.modes]
    M = np.ascontiguousarray(np.stack([np.asarray(s.M, dtype=float)[:2] for s in steps]))
    M_locked = np.ascontiguousarray(np.stack([np.asarray(s.M_locked, dtype=float)[:2] for s in steps]))
    N = np.ascontiguousarray(np.stack([np.asarray(s.N, dtype=float) for s in steps]))
    fuel_step = np.ascontiguousarray(pt.engine.fuel_rate(grid.engine_speed_radps[:, None], t_grid) * dt_s, dtype=float)
    p_lo, p_hi = pt.battery.power_limits(soc0)
    battery = np.array([p_lo, p_hi, pt.battery.voc(soc0), np.interp(soc0, pt.battery.soc, pt.battery.r_dis_ohm),
                        np.interp(soc0, pt.battery.soc, pt.battery.r_chg_ohm)], dtype=float)
    machines = []
    for mg in (pt.mg1, pt.mg2):
        machines += [(np.ascontiguousarray(mg.speed_radps, dtype=float), np.ascontiguousarray(mg.torque_nm, dtype=float)),
                     np.ascontiguousarray(mg.efficiency_map, dtype=float),
                     (np.ascontiguousarray(mg.max_torque_nm_vs_speed, dtype=float), np.ascontiguousarray(mg.max_gen_torque_nm_vs_speed, dtype=float))]
    mirrored = (bool(pt.mg1.speed_radps[0] >= 0), bool(pt.mg2.speed_radps[0] >= 0))
    w_max = np.array([steps[0].mg_max_speed_radps[0], steps[0].mg_max_speed_radps[1]], dtype=float)
    fuel = np.full((len(pairs), n_options), np.inf)
    current = np.zeros((len(pairs), n_options))
    feasible = np.zeros((len(pairs), n_options), dtype=np.bool_)
    option_kernel(out_cols, M, M_locked, N, np.ascontiguousarray(grid.engine_speed_radps, dtype=float), np.ascontiguousarray(t_grid), fuel_step,
                  np.ascontiguousarray(grid.mg1_torque_nm, dtype=float), bool(grid.engine_off), *machines, mirrored, w_max, battery,
                  float(steps[0].accessory_power_w), fuel, current, feasible)
    return fuel, current, feasible

BRAKE_SCALE_NM = 1000.0  # a positive (driving) friction-brake torque is judged against this


def binding_limit(powertrain, pair_mps, dt_s: float, grid: EstimateGrid, soc0: float) -> tuple[str, float]:
    """For a step no option can drive: the limit that binds on the option nearest to feasible
    (the largest least normalised margin, :meth:`StepState.margins` plus the battery power and a
    brake that only brakes) and that margin (< 0)."""
    pair = np.asarray(pair_mps, dtype=float)[None, :]
    best_name, best = "none", -np.inf
    for mode in powertrain.modes:
        step = StepModel(powertrain, mode)
        w = grid.engine_speed_radps[None, :, None]
        t_e = powertrain.engine.torque_from_throttle(grid.throttle[None, None, :], w)
        out3 = output_motion(powertrain, pair, dt_s, 3)
        states = [step.evaluate(out3, w, w, t_e, *step.landing_torques(out3, 0.0, t_e, w))]
        if grid.engine_off:
            out2 = output_motion(powertrain, pair, dt_s, 2)
            g = grid.mg1_torque_nm[None, :]
            for t1, t2, t_brake, usable in (off_given_mg1(step, out2, g), off_given_mg2(powertrain, step, out2, g), off_brake_only(step, out2)):
                if np.any(usable):
                    keep = np.broadcast_to(usable, np.broadcast_shapes(np.shape(t1), np.shape(usable)))
                    pick = lambda x: np.broadcast_to(x, keep.shape)[keep]  # noqa: E731
                    sub = OutputMotion(*(pick(np.broadcast_to(f, keep.shape)) for f in (out2.start_radps, out2.end_radps, out2.accel_radps2, out2.torque_nm)))
                    states.append(step.evaluate(sub, 0.0, 0.0, 0.0, pick(t1), pick(t2), pick(t_brake)))
        for state in states:
            margins = state.margins()
            margins["battery_power"] = step.battery_margin(state.battery_power_w(), powertrain.battery.power_limits(soc0))
            margins["brake_only_brakes"] = -np.maximum(np.asarray(state.brake_torque_nm, dtype=float), 0.0) / BRAKE_SCALE_NM
            names = list(margins)
            stacked = np.stack(np.broadcast_arrays(*(np.asarray(margins[k], dtype=float) for k in names))).reshape(len(names), -1)
            worst = stacked.min(axis=0)
            j = int(np.argmax(worst))
            if worst[j] > best:
                best, best_name = float(worst[j]), names[int(np.argmin(stacked[:, j]))]
    return best_name, best
