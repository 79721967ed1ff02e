"""Equivalent consumption minimisation strategy for power-split designs (thesis section 6.3).

The equivalent fuel rate of a candidate engine power (Eqs. 6.10-6.13) is

    ṁ_equi = ṁ_eng(P_e; P_d, v) + f(SOC) · s · FC̄ · P_batt / η̄_trans,   η̄_trans = η̄_batt · η̄_i · η̄_MG,

with ṁ_eng and the battery terminal power P_batt from the quasi-static engine layer
(:mod:`splitsearch.sim.powerflow`: the optimal operating line, the MG speed and torque limits of
Figs. 6.9-6.10 — the *kinematic* constraint that makes the feasible engine power a function of
P_d and v), plus the battery window (at SOC_max no engine charging, at SOC_min no
discharging), FC̄ the engine's average fuel conversion factor (by default the mean BSFC of its
optimal line from 20 % to 100 % of rated power), s the equivalence factor (1 = the thesis's
average factor, or tuned by :func:`tune_equivalence`) and f(SOC) Paganelli's weighting
(Fig. 6.8), f = 1 − (1 − 0.7 x) x³ with x = (SOC − SOC_target) / ((SOC_max − SOC_min) / 2).

The map P_e*(P_d, v, SOC) (Fig. 6.11) is computed offline over a grid by exhaustive search of the
candidates and looked up online (:class:`~splitsearch.sim.powerflow.MapController`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from splitsearch.errors import ConfigError
from splitsearch.sim.stepper import simulate
from splitsearch.sim.powerflow import EnginePowerMap, MapController, PowerFlowModel, battery_step, engine_power_candidates


def fuel_factor_g_per_j(powertrain, section=None) -> float:
    """FC̄ of Eq. (6.11) in g/J: the configured value, else the mean fuel per shaft energy of the
    optimal operating line from 20 % to 100 % of the engine's rated power."""
    section = section or powertrain.config.ecms
    if section.fuel_factor_g_per_kwh:
        return section.fuel_factor_g_per_kwh / 3.6e6
    line = powertrain.engine.optimal_line()
    keep = line.power_w >= 0.2 * powertrain.engine.rated_power_w
    return float(np.mean(line.fuel_rate_gps[keep] / line.power_w[keep]))


def soc_weighting(soc, soc_target: float, soc_min: float, soc_max: float):
    """f(SOC) of Fig. 6.8 (Paganelli et al., 2002): 1 at the target, > 1 below it, < 1 above it."""
    x = (np.asarray(soc, dtype=float) - soc_target) / (0.5 * (soc_max - soc_min))
    return np.maximum(1.0 - (1.0 - 0.7 * x) * x**3, 0.0)


@dataclass
class ECMSTables:
    """The SOC-independent part of the search: fuel and battery power of every candidate (per mode)."""

    power_demand_w: np.ndarray
    speed_mps: np.ndarray
    soc: np.ndarray
    engine_power_w: np.ndarray  # candidates (0 = off)
    fuel_gps: list  # per mode (P_d, v, P_e)
    battery_power_w: list
    feasible: list
    braking: list
    fuel_factor_g_per_j: float
    transmission_efficiency: float
    soc_target: float
    build_s: float = 0.0
    info: dict = field(default_factory=dict)


def build_tables(powertrain) -> ECMSTables:
    """Evaluate every (P_d, v, P_e) of the [ecms] grids through the engine layer, once per mode."""
    start = time.perf_counter()
    pt, sec, batt = powertrain, powertrain.config.ecms, powertrain.config.battery
    p_hi = pt.engine.rated_power_w + pt.mg2.rated_power_w
    power_demand = np.linspace(-pt.mg2.rated_power_w, p_hi, sec.power_demand_points)
    speeds = sec.speed_mps.values()
    soc = np.linspace(batt.soc_min, batt.soc_max, sec.soc_points)
    candidates = engine_power_candidates(pt, sec.engine_power_points)
    model = PowerFlowModel(pt)
    fuel, pb, ok, brk = [], [], [], []
    for mode in range(model.n_modes):
        flow = model.evaluate(power_demand[:, None, None], speeds[None, :, None], candidates[None, None, :], mode)
        fuel.append(flow.fuel_gps)
        pb.append(flow.battery_power_w)
        ok.append(flow.feasible)
        brk.append(flow.braking)
    eta = sec.battery_efficiency * sec.inverter_efficiency * sec.mg_efficiency
    target = sec.soc_target if sec.soc_target is not None else batt.soc_initial
    return ECMSTables(power_demand, speeds, soc, candidates, fuel, pb, ok, brk, fuel_factor_g_per_j(pt, sec), eta, target,
                      time.perf_counter() - start)


def ecms_map(powertrain, tables: ECMSTables, equivalence_factor: float) -> EnginePowerMap:
    """P_e* minimising Eq. (6.13) over the feasible candidates at every (mode, P_d, v, SOC)."""
    pt, batt = powertrain, powertrain.config.battery
    weight = soc_weighting(tables.soc, tables.soc_target, batt.soc_min, batt.soc_max)  # (n_soc,)
    lam = equivalence_factor * tables.fuel_factor_g_per_j / tables.transmission_efficiency
    maps = []
    for fuel, pb, ok, brk in zip(tables.fuel_gps, tables.battery_power_w, tables.feasible, tables.braking):
        out = np.zeros((len(tables.power_demand_w), len(tables.speed_mps), len(tables.soc)))
        for m, soc in enumerate(tables.soc):
            _, batt_ok, used = battery_step(pt.battery, soc, pb, brk, 1.0)
            cost = fuel + weight[m] * lam * used
            feasible = ok & batt_ok
            # the battery window: no engine charging at the top, no discharging at the bottom
            if m == len(tables.soc) - 1:
                feasible &= (used >= 0) | brk
            elif m == 0:
                feasible &= used <= 0
            cost = np.where(feasible, cost, np.inf)
            best = np.argmin(cost, axis=2)
            none = ~feasible.any(axis=2)
            # nothing feasible (beyond the powertrain's capability): the most engine power
            best = np.where(none, len(tables.engine_power_w) - 1, best)
            out[:, :, m] = tables.engine_power_w[best]
        maps.append(out)
    return EnginePowerMap(tables.power_demand_w, tables.speed_mps, tables.soc, np.stack(maps))


class ECMSController(MapController):
    """ECMS (section 6.3) from its offline map; ``equivalence_factor`` defaults to ``[ecms]``."""

    def __init__(self, powertrain, equivalence_factor: float | None = None, tables: ECMSTables | None = None):
        self.tables = tables or build_tables(powertrain)
        self.equivalence_factor = float(equivalence_factor if equivalence_factor is not None else powertrain.config.ecms.equivalence_factor)
        if not self.equivalence_factor > 0:
            raise ConfigError(f"equivalence factor {self.equivalence_factor}: must be > 0")
        super().__init__(powertrain, ecms_map(powertrain, self.tables, self.equivalence_factor))


@dataclass
class Tuning:
    """Bisection of the equivalence factor for a charge-sustaining cycle."""

    factor: float
    soc_change: float
    iterations: list  # dicts: factor, soc_change
    converged: bool
    seconds: float


def tune_equivalence(powertrain, cycle, step_s: float | None = None, tables: ECMSTables | None = None, progress=None) -> Tuning:
    """The equivalence factor s that makes ``cycle`` charge-sustaining (|ΔSOC| ≤ ``[ecms] tune_tolerance``),
    by bisection between ``tune_bracket`` (a low factor drains the battery, a high one charges it).
    The bisection runs on log s (the factor is a ratio)."""
    sec = powertrain.config.ecms
    start = time.perf_counter()
    tables = tables or build_tables(powertrain)
    history = []

    def soc_change(s):
        run = simulate(powertrain, cycle, ECMSController(powertrain, s, tables), step_s)
        d = run.summary["soc_end"] - run.summary["soc_start"]
        history.append({"factor": s, "soc_change": d})
        if progress:
            progress(len(history) / (sec.tune_max_iterations + 2))
        return d

    lo, hi = sorted(sec.tune_bracket)
    if not 0 < lo < hi:
        raise ConfigError(f"[ecms.tune_bracket] {sec.tune_bracket}: need two different factors > 0")
    d_lo, d_hi = soc_change(lo), soc_change(hi)
    if d_lo > 0 or d_hi < 0:
        raise ConfigError(
            f"[ecms.tune_bracket] {sec.tune_bracket}: the SOC change is {d_lo:+.4f} at {lo:g} and {d_hi:+.4f} at {hi:g}; "
            "a bracket must drain the battery at its low end and charge it at its high end"
        )
    best = min(((lo, d_lo), (hi, d_hi)), key=lambda x: abs(x[1]))
    converged = abs(best[1]) <= sec.tune_tolerance
    while not converged and len(history) < sec.tune_max_iterations + 2:
        mid = float(np.sqrt(lo * hi))
        d = soc_change(mid)
        if abs(d) < abs(best[1]):
            best = (mid, d)
        if abs(d) <= sec.tune_tolerance:
            converged = True
            break
        if d < 0:
            lo = mid
        else:
            hi = mid
    return Tuning(best[0], best[1], history, converged, time.perf_counter() - start)
