"""The quasi-static power flow the chapter-6 system controllers (ECMS, SDP) optimise over.

Given the wheel power demand P_d, the vehicle speed v and a candidate engine power P_e, the
engine-optimisation layer of section 6.1 fixes everything else, and this module computes it the
way the forward simulation's step does (:mod:`splitsearch.sim.simulate`), at a steady engine
speed:

* engine on (P_e > 0): the speed of the optimal operating line for P_e, clamped into the window
  the MG speed limits leave at this output speed (Fig. 6.9, the kinematic constraint), torque
  P_e / ω_e; infeasible if that torque exceeds the engine's maximum or the window is empty;
* engine off (P_e = 0): at rest (fuel 0), or idling unfuelled-torque-free when the MG speed
  limits force it to turn (idle fuel), as the simulation does;
* MG torques from the universal model (Eq. 3.4, the design's own lever ratios): the 2×2 system
  "engine acceleration = 0, torque delivered to the vehicle = demand" — at steady state the
  static split T = D F of Eq. (6.3); the speeder (MG1) may use ``SPEEDER_MARGIN`` of its torque
  range, as in the simulation; MG speeds by Eq. (4.8);
* braking (P_d < 0): the MGs regenerate what their torque limits allow, the friction brakes take
  the rest (below ``REGEN_MIN_SPEED_MPS`` the brakes take everything);
* battery terminal power P_b = P_MG1 + P_MG2 + accessories (Eq. 2.10 per machine).

The battery (SOC-dependent power limits, current and SOC change, Eqs. 2.12-2.13) is applied by
:func:`battery_step` so callers can broadcast it over a SOC grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splitsearch.errors import ConfigError
from splitsearch.sim.controllers import ControllerOutput
from splitsearch.sim.stepper import FUEL_ON_SPEED_FRACTION, REGEN_MIN_SPEED_MPS, SPEED_MARGIN, SPEEDER_MARGIN

FEASIBILITY_TOL = 1e-9


@dataclass
class PowerFlow:
    """Arrays (broadcast shape of the inputs) of one quasi-static evaluation."""

    engine_speed_radps: np.ndarray
    engine_torque_nm: np.ndarray
    fuel_gps: np.ndarray
    mg1_speed_radps: np.ndarray
    mg2_speed_radps: np.ndarray
    mg1_torque_nm: np.ndarray
    mg2_torque_nm: np.ndarray
    battery_power_w: np.ndarray  # terminal power incl. accessories, > 0 discharging
    delivered_power_w: np.ndarray  # wheel power the powertrain delivers (brakes take P_d − this)
    feasible: np.ndarray  # bool: all of Eq. (6.7) but the battery (see battery_step)
    braking: np.ndarray  # bool: P_d < 0 (battery charge-limit excess goes to the brakes)


class PowerFlowModel:
    """Quasi-static model of one powertrain (all its modes), vectorised over (P_d, v, P_e)."""

    def __init__(self, powertrain):
        pt = powertrain
        self.powertrain = pt
        self.modes = list(pt.symbolic_modes)  # the simulation's route (Powertrain.symbolic_modes)
        self.line = pt.engine.optimal_line()
        self.r_w = pt.vehicle.wheel_radius_m
        self.fd = pt.vehicle.final_drive_ratio
        self.w_idle = pt.engine_idle_speed_radps
        self.w_emax = pt.engine_max_speed_radps
        self.w_mg_max = (pt.mg_max_speed_radps(1), pt.mg_max_speed_radps(2))
        self.accessory_w = pt.vehicle.accessory_power_w

    @property
    def n_modes(self) -> int:
        return len(self.modes)

    def engine_speed_window(self, output_speed_radps, mode: int = 0):
        """(lo, hi) engine speeds that keep both MGs within ``SPEED_MARGIN`` of their speed limits (Fig. 6.9)."""
        mm = self.modes[mode]
        w_out = np.asarray(output_speed_radps, dtype=float)
        lo = np.zeros_like(w_out)
        hi = np.full_like(w_out, self.w_emax)
        for i in range(2):
            a, b = mm.N[i, 0], mm.N[i, 1]
            if abs(a) > 1e-12:
                w_lim = SPEED_MARGIN * self.w_mg_max[i]
                b1, b2 = (-w_lim - b * w_out) / a, (w_lim - b * w_out) / a
                lo, hi = np.maximum(lo, np.minimum(b1, b2)), np.minimum(hi, np.maximum(b1, b2))
        return lo, hi

    def evaluate(self, power_demand_w, speed_mps, engine_power_w, mode: int = 0) -> PowerFlow:
        """The section-6.1 engine layer at steady engine speed for every broadcast (P_d, v, P_e)."""
        pt, mm = self.powertrain, self.modes[mode]
        p_d, v, p_e = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (power_demand_w, speed_mps, engine_power_w)))
        w_out = v * self.fd / self.r_w
        t_drive = np.where(w_out > 1e-6, p_d / np.maximum(w_out, 1e-6), 0.0)
        t_drive = np.where((t_drive < 0) & (v <= REGEN_MIN_SPEED_MPS), 0.0, t_drive)
        t_ext = -np.asarray(pt.road_load_force_n(v)) * self.r_w / self.fd
        lo, hi = self.engine_speed_window(w_out, mode)
        on = p_e > 0
        # engine speed: the optimal line, clamped into the MG-speed window (as the simulation does)
        w_line = np.maximum(self.line.speed_for_power(p_e), self.w_idle)
        w_top = np.maximum(np.minimum(self.w_emax, hi), self.w_idle)
        w_on = np.clip(w_line, np.maximum(self.w_idle, lo), w_top)
        forced = lo >= FUEL_ON_SPEED_FRACTION * self.w_idle  # the MG limits keep an "off" engine turning: it idles
        w_off = np.where(forced, np.clip(np.maximum(lo, self.w_idle), 0.0, w_top), np.maximum(lo, 0.0))
        w_e = np.where(on, w_on, w_off)
        t_e = np.where(on, p_e / np.maximum(w_e, 1.0), 0.0)
        fuel = np.where(on | forced, pt.engine.fuel_rate(w_e, t_e), 0.0)
        ok = (lo <= hi + 1e-9) & (t_e <= pt.engine.max_torque(w_e) + 1e-9)
        # MG torques: engine acceleration 0 and the demanded torque at the vehicle (the simulation's 2x2 system)
        A = np.array([[mm.M[0, 2], mm.M[0, 3]], [mm.drive[2], mm.drive[3]]])
        A_inv = np.linalg.inv(A)
        r0 = -mm.M[0, 0] * t_e - mm.M[0, 1] * t_ext
        r1_base = -mm.drive[0] * t_e - mm.drive[1] * t_ext
        w1 = mm.N[0, 0] * w_e + mm.N[0, 1] * w_out
        w2 = mm.N[1, 0] * w_e + mm.N[1, 1] * w_out
        lo1, hi1 = (SPEEDER_MARGIN * np.asarray(x) for x in pt.mg1.torque_limits(w1))
        lo2, hi2 = (np.asarray(x) for x in pt.mg2.torque_limits(w2))
        base1 = A_inv[0, 0] * r0 + A_inv[0, 1] * r1_base
        base2 = A_inv[1, 0] * r0 + A_inv[1, 1] * r1_base
        s1, s2 = A_inv[0, 1], A_inv[1, 1]  # d T_MG / d (torque at the vehicle)
        # braking: the most regeneration the MG torque limits allow between the demand and zero
        braking = t_drive < 0
        t_min = t_drive.copy()
        for base, s, lo_m, hi_m in ((base1, s1, lo1, hi1), (base2, s2, lo2, hi2)):
            if abs(s) > 1e-12:
                a_, b_ = (lo_m - base) / s, (hi_m - base) / s
                t_min = np.where(braking, np.maximum(t_min, np.minimum(a_, b_)), t_min)
        t_min = np.minimum(t_min, 0.0)
        t_deliver = np.where(braking, t_min, t_drive)
        t1 = base1 + s1 * t_deliver
        t2 = base2 + s2 * t_deliver
        ok &= (t1 >= lo1 - 1e-6) & (t1 <= hi1 + 1e-6) & (t2 >= lo2 - 1e-6) & (t2 <= hi2 + 1e-6)
        ok &= (np.abs(w1) <= self.w_mg_max[0] * 1.001) & (np.abs(w2) <= self.w_mg_max[1] * 1.001)
        p1 = pt.mg1.electrical_power(w1, t1)
        p2 = pt.mg2.electrical_power(w2, t2)
        return PowerFlow(
            engine_speed_radps=w_e, engine_torque_nm=t_e, fuel_gps=fuel,
            mg1_speed_radps=w1, mg2_speed_radps=w2, mg1_torque_nm=t1, mg2_torque_nm=t2,
            battery_power_w=p1 + p2 + self.accessory_w, delivered_power_w=t_deliver * w_out,
            feasible=ok, braking=braking,
        )


def battery_step(battery, soc, battery_power_w, braking, dt_s: float):
    """Battery power limits at SOC (Eq. 2.13); braking excess charge goes to the brakes, a
    driving power beyond them is infeasible. Returns (next SOC by Eq. 2.12, feasible, power used)."""
    soc = np.asarray(soc, dtype=float)
    p_lo, p_hi = battery.power_limits(soc)
    p = np.asarray(battery_power_w, dtype=float)
    clipped = np.where(braking, np.maximum(p, p_lo), p)
    ok = (clipped >= p_lo - 1e-6) & (clipped <= p_hi + 1e-6)
    current = battery.current(soc, clipped)
    return soc - current * dt_s / battery.capacity_c, ok, clipped


IDLE_POWER_W = 1.0  # the "idle" control: engine running at idle speed with (almost) no torque


def engine_power_candidates(powertrain, n_points: int) -> np.ndarray:
    """Control grid of the system controllers: 0 (engine off), ``IDLE_POWER_W`` (engine idling, e.g.
    while braking, as the rule-based controller's ``braking_engine = "idle"``) and ``n_points − 2``
    powers from the rule-based controller's minimum engine power to the engine's rated power."""
    if n_points < 4:
        raise ConfigError(f"engine_power_points {n_points}: need at least 4 (off, idle and two powers)")
    p_min = max(powertrain.config.controller.engine_min_power_kw * 1e3, 1e3)
    return np.r_[0.0, IDLE_POWER_W, np.linspace(p_min, powertrain.engine.rated_power_w, n_points - 2)]


@dataclass
class EnginePowerMap:
    """A time-invariant engine-power map P_e(P_d, v, SOC) on regular axes (Figs. 6.6 and 6.11).

    :meth:`lookup` interpolates it online (trilinear): the engine runs when the corners that ask
    for it weigh at least one half, at the weighted mean of their powers.
    """

    power_demand_w: np.ndarray
    speed_mps: np.ndarray
    soc: np.ndarray
    engine_power_w: np.ndarray  # (mode, P_d, v, SOC)

    def lookup(self, power_demand_w: float, speed_mps: float, soc: float, mode: int = 0) -> float:
        table = self.engine_power_w[min(mode, self.engine_power_w.shape[0] - 1)]
        idx, wts = [], []
        for axis, x in ((self.power_demand_w, power_demand_w), (self.speed_mps, speed_mps), (self.soc, soc)):
            j = int(np.clip(np.searchsorted(axis, x) - 1, 0, len(axis) - 2))
            h = float(np.clip((x - axis[j]) / (axis[j + 1] - axis[j]), 0.0, 1.0))
            idx.append(j)
            wts.append(h)
        on_weight, power = 0.0, 0.0
        for a in (0, 1):
            for b in (0, 1):
                for c in (0, 1):
                    w = (wts[0] if a else 1 - wts[0]) * (wts[1] if b else 1 - wts[1]) * (wts[2] if c else 1 - wts[2])
                    value = table[idx[0] + a, idx[1] + b, idx[2] + c]
                    if value > 0:
                        on_weight += w
                        power += w * value
        return power / on_weight if on_weight >= 0.5 else 0.0

    def save(self, path, meta: dict) -> None:
        """Write the map and its metadata (npz) atomically so a simulation can reuse it without re-solving."""
        import json
        import os
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, power_demand_w=self.power_demand_w, speed_mps=self.speed_mps, soc=self.soc,
                 engine_power_w=self.engine_power_w, meta=np.array(json.dumps(meta, default=str)))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path) -> tuple["EnginePowerMap", dict]:
        import json

        try:
            with np.load(path, allow_pickle=False) as data:
                table = cls(data["power_demand_w"], data["speed_mps"], data["soc"], data["engine_power_w"])
                meta = json.loads(str(data["meta"]))
        except (OSError, KeyError, ValueError) as exc:
            raise ConfigError(f"policy file {path}: cannot be read as an engine-power map ({exc})") from exc
        return table, meta


class MapController:
    """A system controller that looks its engine power up in an :class:`EnginePowerMap` (ECMS or
    SDP, section 6.2-6.3), with the rule-based controller's minimum on/off dwell
    (``[controller] min_on_off_time_s``) so the engine does not start and stop every step."""

    def __init__(self, powertrain, table: EnginePowerMap):
        self.table = table
        self.dwell_s = powertrain.config.controller.min_on_off_time_s
        self._on = False
        self._last_change_s = -1e9

    def decide(self, s):
        p_e = self.table.lookup(s.demand_power_w, s.speed_mps, s.soc, s.mode)
        want = p_e > 0
        if want != self._on and s.time_s - self._last_change_s >= self.dwell_s:
            self._on = want
            self._last_change_s = s.time_s
        if not self._on:
            return ControllerOutput(False, 0.0, s.mode)
        if p_e <= 0:  # kept running by the dwell: the least engine power of the map
            positive = self.table.engine_power_w[self.table.engine_power_w > 0]
            p_e = float(positive.min()) if positive.size else 0.0
        return ControllerOutput(True, p_e, s.mode)
