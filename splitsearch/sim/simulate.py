"""Forward-looking simulation of any two-DOF design (thesis sections 2.1, 2.4, 2.5, 6.1).

Per fixed step (``[simulation] step_s``, 0.05 s by default, which resolves the 0.05 s MG torque
lag; halving it changes fuel by < 1 %,
``tests/integration/test_simulate.py``):

1. **Driver** (section 2.5): PI on the normalised speed error with conditional-integration
   anti-windup, plus (optionally) a feed-forward of the cycle's acceleration and road load; the
   pedal lies in [−1, 1] and maps to a wheel-force demand (``max_accel_mps2`` × mass at ±1).
2. **Supervisory controller** (:class:`RuleBasedController`, Table 2.1): engine on/off and its
   power command from the demand power, speed and SOC; for dual-mode designs the mode.
3. **Engine optimisation** (section 6.1): the commanded power sets the engine speed on the
   optimal operating line; the engine delivers the line's torque. MG1 (the speeder) holds the
   speed by feed-forward plus PI, Eqs. (6.3)-(6.4), and MG2 (the torquer) supplies the rest of the
   demanded output torque. For a general design both MG torques are found together from the
   universal model so that the engine acceleration equals the PI's demand and the torque the
   gears deliver to the vehicle equals the driver's; at steady state this is the static torque
   split T = D F (the feed-forward of Eq. 6.3), and for the THS the MG1 part is Eq. (6.4).
4. MG torque limits, battery power limits (MG2 is trimmed first), friction brakes for the
   braking the MGs cannot take, first-order MG torque lag (exact discretisation).
5. **Dynamics**: Ω̇ = M T (Eq. 3.4) by explicit Euler on the two independent speeds; the
   engine cannot turn backwards (a one-way clutch reacts when it would).
6. Power terms are evaluated at the step's mid-point speeds, so the discrete mechanical energy
   balance closes to rounding (Σ T·ω̄·Δt = ΔKE for the explicit step) and no energy is created.

After the run :func:`energy_audit` checks fuel, battery, road, brake and component energies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Protocol

import numpy as np
import pandas as pd

from splitsearch.powertrain.cycles import M_PER_MILE, MPS_PER_MPH, Cycle
from splitsearch.design.codes import Design
from splitsearch.errors import ConfigError
from splitsearch.sim import soc_correction
from splitsearch.powertrain.vehicle import Powertrain

LITERS_PER_GALLON = 3.785411784
AUDIT_TOLERANCE = 1e-3  # energy imbalance / energy throughput
REGEN_MIN_SPEED_MPS = 0.5
FUEL_ON_SPEED_FRACTION = 0.6  # a cranked engine is fuelled from this fraction of its idle speed
SPEEDER_MARGIN = 0.9
SPEED_MARGIN = 0.9  # engine-speed commands keep the MGs this far inside their speed limits  # share of MG1's torque range the engine torque may load (the rest is for speed control)  # below this the friction brakes alone stop and hold the vehicle


# ----------------------------------------------------------------------------------- numeric model per mode
@dataclass(frozen=True)
class ModeMatrices:
    """Numbers of the universal model for one mode at the vehicle's inertias and gear ratios."""

    design: Design
    D: np.ndarray  # 4 × n
    M: np.ndarray  # Ω̇ = M T (Eq. 3.4)
    F: np.ndarray  # internal forces F = F T
    N: np.ndarray  # [ω_MG1, ω_MG2] = N [ω_e, ω_out] (Eq. 4.8)
    drive: np.ndarray  # torque delivered to the vehicle node, −(D F)_out, as a row on T
    static: np.ndarray  # [T_MG1, T_MG2] = static [T_e, T_out] (T = D F, Ω̇ = 0)

    @classmethod
    def build(cls, model, inertias, ratios) -> "ModeMatrices":
        D = model.D_numeric(ratios)
        M = model.dynamics_matrix(inertias, ratios)
        J_inv = np.diag(1.0 / np.asarray(inertias))
        F = np.linalg.solve(D.T @ J_inv @ D, D.T @ J_inv)
        N = model.mg_speeds(1.0, 0.0, ratios), model.mg_speeds(0.0, 1.0, ratios)
        N = np.column_stack(N)
        drive = -(D[1, :] @ F)
        static = model.static_mg_torques(1.0, 0.0, ratios), model.static_mg_torques(0.0, 1.0, ratios)
        return cls(model.design, D, M, F, N, drive, np.column_stack(static))


# ----------------------------------------------------------------------------------- controller interface
@dataclass
class ControllerInput:
    time_s: float
    speed_mps: float
    demand_power_w: float
    soc: float
    engine_speed_radps: float
    engine_on: bool
    mode: int


@dataclass
class ControllerOutput:
    engine_on: bool
    engine_power_w: float
    mode: int


class SupervisoryController(Protocol):
    def decide(self, state: ControllerInput) -> ControllerOutput: ...


class RuleBasedController:
    """The rule-based THS strategy of Table 2.1 (Hermance, 1999), with PTC_PRIUS_JPN-like details.

    * braking (P_d < 0): engine off; MG2 regenerates up to its and the battery's limits; friction
      brakes take the rest;
    * P_d < P_ev, speed below the electric-launch limit and no charging need: electric drive;
    * P_ev < P_d < P_emax, or charging: the engine supplies P_d (+ P_ch); MG1 generates, MG2 uses it;
    * P_d > P_emax: the engine at P_emax, the battery supplies the rest through MG2.

    P_ch grows linearly from 0 at ``soc_target`` to ``charge_power_kw`` at ``soc_min``; the engine
    switches on when SOC falls below ``engine_on_below_soc``. On/off changes wait at least
    ``min_on_off_time_s``. Mode choice for dual-mode designs is made by the simulator at the
    synchronous point (see :func:`simulate`).
    """

    def __init__(self, powertrain: Powertrain):
        self.c = powertrain.config.controller
        self.b = powertrain.config.battery
        self.accessory_w = powertrain.vehicle.accessory_power_w
        self.engine_max_w = min(self.c.engine_max_power_kw * 1e3, powertrain.engine.rated_power_w)
        self._last_change_s = -1e9
        self._on = False

    def charge_power_w(self, soc: float) -> float:
        span = max(self.c.soc_target - self.b.soc_min, 1e-6)
        return self.c.charge_power_kw * 1e3 * min(max((self.c.soc_target - soc) / span, 0.0), 1.0)

    def decide(self, s: ControllerInput) -> ControllerOutput:
        p_d = s.demand_power_w
        charging = s.soc < self.c.engine_on_below_soc
        idle_braking = self.c.braking_engine == "idle" and s.speed_mps > self.c.ev_speed_limit_mps
        if s.soc < self.b.soc_min:
            want = p_d >= 0 or idle_braking
        elif p_d < 0:
            want = idle_braking
        else:
            p_ev = self.c.ev_power_kw * 1e3 * (self.c.ev_off_power_fraction if self._on else 1.0)
            want = p_d > p_ev or s.speed_mps > self.c.ev_speed_limit_mps or charging
        if want != self._on and s.time_s - self._last_change_s >= self.c.min_on_off_time_s:
            self._on = want
            self._last_change_s = s.time_s
        if not self._on:
            return ControllerOutput(False, 0.0, s.mode)
        p_ch = self.charge_power_w(s.soc) + (self.accessory_w if s.soc < self.c.soc_target else 0.0)
        if s.soc > self.b.soc_max:
            p_ch = 0.0
        if p_d < 0:
            return ControllerOutput(True, 0.0, s.mode)  # idling while braking (braking_engine = "idle")
        p_e = min(max(p_d + p_ch, self.c.engine_min_power_kw * 1e3), self.engine_max_w)
        return ControllerOutput(True, p_e, s.mode)


# ----------------------------------------------------------------------------------- result
@dataclass
class SimulationResult:
    """Time series (``frame``), ``summary`` and ``audit`` of one run; ``.plot(folder)`` draws the figures."""

    frame: pd.DataFrame
    summary: dict
    audit: dict
    powertrain: Powertrain = field(repr=False)
    cycle: Cycle = field(repr=False)

    def to_frame(self) -> pd.DataFrame:
        return self.frame

    def plot(self, folder, prefix: str = "simulate_") -> list:
        from splitsearch.study.plots import plot_simulation

        return plot_simulation(self, folder, prefix)


LIMIT_FLAGS = (
    "mg1_torque",
    "mg2_torque",
    "battery_power",
    "engine_torque",
    "mg1_speed",
    "mg2_speed",
    "engine_speed",
    "brake_force",
)


def _sat(value, lo, hi):
    return lo if value < lo else hi if value > hi else value


def simulate(
    powertrain: Powertrain,
    cycle: Cycle,
    controller: Optional[SupervisoryController] = None,
    step_s: Optional[float] = None,
    progress: Optional[Callable[[float], None]] = None,
) -> SimulationResult:
    """Run the forward-looking simulation of ``powertrain`` over ``cycle`` (module docstring)."""
    pt = powertrain
    dt = float(step_s or pt.config.simulation.step_s)
    if not 0 < dt <= 1.0:
        raise ConfigError(f"step_s {dt}: must be in (0, 1] s")
    controller = controller or RuleBasedController(pt)
    ctl = pt.config.controller
    drv = pt.config.driver
    veh = pt.vehicle
    engine, mg1, mg2, batt = pt.engine, pt.mg1, pt.mg2, pt.battery
    J = pt.inertias
    ratios = list(pt.gear_ratios)
    modes = [ModeMatrices.build(m, J, ratios) for m in pt.models]
    join_row = _joining_row(pt) if len(modes) == 2 else None
    sync_ratio = 0.0
    if join_row is not None:
        n_row = modes[0].N[join_row - 2]
        if abs(n_row[0]) < 1e-12:
            raise ConfigError(f"mode shift of {pt.design.code!r}: the joining shaft's speed does not depend on the engine")
        sync_ratio = -n_row[1] / n_row[0]  # ω_e/ω_out at which the joining shaft stands still
    ool = engine.optimal_line()
    mass = pt.mass_kg
    r_w, fd = veh.wheel_radius_m, veh.final_drive_ratio
    f_max = mass * drv.max_accel_mps2
    brake_max_n = veh.max_brake_force_n or mass * veh.gravity_mps2
    w_idle, w_emax = pt.engine_idle_speed_radps, pt.engine_max_speed_radps
    w_mg_max = (pt.mg_max_speed_radps(1), pt.mg_max_speed_radps(2))
    bw = ctl.engine_speed_bandwidth_radps
    kp_w, ki_w = 2.0 * bw, bw * bw  # PI on engine speed: critically damped at the bandwidth
    lag1 = 1.0 - math.exp(-dt / mg1.time_constant_s)
    lag2 = 1.0 - math.exp(-dt / mg2.time_constant_s)
    p_acc = veh.accessory_power_w

    n_steps = int(math.floor(cycle.duration_s / dt + 1e-9))
    t0 = float(cycle.time_s[0])
    times = t0 + dt * np.arange(n_steps + 1)
    v_ref_all = cycle.speed_at(times)

    # state
    mode = 0
    w_out = pt.output_speed_radps(v_ref_all[0])
    w_e = 0.0
    soc = pt.config.battery.soc_initial
    t_mg = [0.0, 0.0]
    i_drv = 0.0
    i_w = 0.0
    engine_on = False
    columns = {k: np.zeros(n_steps + 1) for k in (
        "time_s", "speed_ref_mps", "speed_mps", "pedal", "demand_power_w", "engine_on", "mode",
        "engine_speed_radps", "output_speed_radps", "mg1_speed_radps", "mg2_speed_radps",
        "engine_torque_nm", "engine_speed_cmd_radps", "mg1_torque_nm", "mg2_torque_nm", "brake_torque_nm",
        "fuel_rate_gps", "mg1_elec_power_w", "mg2_elec_power_w", "battery_power_w", "battery_current_a", "soc",
    )}
    flags = {k: np.zeros(n_steps + 1, dtype=bool) for k in LIMIT_FLAGS}
    energy = dict.fromkeys(
        ("fuel_j", "engine_shaft_j", "mg1_shaft_j", "mg2_shaft_j", "mg1_elec_j", "mg2_elec_j", "road_j", "brake_j",
         "battery_chem_j", "battery_loss_j", "accessory_j", "clutch_j", "shift_j", "gen_elec_out_j", "gen_mech_in_j"),
        0.0,
    )
    kinetic0 = None
    shifts = 0
    fuel_g = 0.0
    report_every = max(1, n_steps // 100)

    for k in range(n_steps + 1):
        t = times[k]
        mm = modes[mode]
        v = w_out * r_w / fd
        w_mg = mm.N @ np.array([w_e, w_out])
        if kinetic0 is None:
            kinetic0 = _kinetic(J, w_e, w_out, w_mg)
        # ---- driver (section 2.5)
        v_ref = v_ref_all[k]
        v_next = v_ref_all[min(k + 1, n_steps)]
        err = (v_ref - v) / drv.speed_norm_mps
        ff = 0.0
        if drv.feedforward:
            ff = (mass * (v_next - v_ref) / dt + float(pt.road_load_force_n(v_ref))) / f_max
        raw = ff + drv.kp * err + drv.ki * i_drv
        pedal = _sat(raw, -1.0, 1.0)
        if raw == pedal or (raw > 1.0 and err < 0) or (raw < -1.0 and err > 0):
            i_drv += err * dt  # conditional integration: anti-windup
        if v_ref <= 0.0 and v < 0.05:
            pedal = min(pedal, -0.05)  # hold the vehicle at rest
        f_dem = pedal * f_max
        t_drive_dem = f_dem * r_w / fd
        p_d = f_dem * v
        t_drive_pt = t_drive_dem if (t_drive_dem >= 0 or v > REGEN_MIN_SPEED_MPS) else 0.0
        # ---- supervisory controller (Table 2.1)
        out = controller.decide(ControllerInput(t, v, p_d, soc, w_e, engine_on, mode))
        engine_on = out.engine_on
        # engine-speed window imposed by the MG speed limits (the engine must spin at speed)
        lo, hi = 0.0, w_emax
        for i in range(2):
            a, b = mm.N[i, 0], mm.N[i, 1]
            if abs(a) > 1e-12:
                w_lim = SPEED_MARGIN * w_mg_max[i]
                bounds = sorted(((-w_lim - b * w_out) / a, (w_lim - b * w_out) / a))
                lo, hi = max(lo, bounds[0]), min(hi, bounds[1])
        wanted_mode = mode
        if join_row is not None:
            if mode == 0 and v >= ctl.shift_up_speed_mps:
                wanted_mode = 1
            elif mode == 1 and v <= ctl.shift_down_speed_mps:
                wanted_mode = 0
        if engine_on:
            p_e = out.engine_power_w
            w_cmd = float(ool.speed_for_power(p_e)) if p_e > 0 else w_idle
            if wanted_mode != mode:
                w_cmd = sync_ratio * w_out  # steer the engine to the synchronous point
            w_cmd = _sat(w_cmd, max(w_idle, lo), max(min(w_emax, hi), w_idle))
            fuelled = w_e >= FUEL_ON_SPEED_FRACTION * w_idle
            t_e = min(p_e / max(w_cmd, 1.0), float(engine.max_torque(w_e))) if fuelled else 0.0
            flags["engine_torque"][k] = fuelled and p_e / max(w_cmd, 1.0) > float(engine.max_torque(w_e)) + 1e-9
        elif lo >= FUEL_ON_SPEED_FRACTION * w_idle:
            # "off", but the MG speed limits keep the engine turning: idle it (zero torque) rather
            # than have MG1 drag it round unfuelled
            w_cmd = _sat(max(lo, w_idle), 0.0, max(min(w_emax, hi), w_idle))
            fuelled = w_e >= FUEL_ON_SPEED_FRACTION * w_idle
            t_e = 0.0
        else:
            w_cmd = max(lo, 0.0)
            fuelled = False
            t_e = 0.0
        if not fuelled and w_e > 1.0:
            t_e = float(engine.closed_throttle_torque(w_e)) * min(w_e / w_idle, 1.0)  # unfuelled drag
        elif fuelled:
            # the speeder (MG1) must be able to react the engine torque (static split, Eq. 6.3)
            lo1s, hi1s = (SPEEDER_MARGIN * float(x) for x in mg1.torque_limits(w_mg[0]))
            a1, b1 = mm.static[0, 0], mm.static[0, 1] * -t_drive_dem
            if abs(a1) > 1e-12:
                bounds = sorted(((lo1s - b1) / a1, (hi1s - b1) / a1))
                t_cap = max(bounds[1], 0.0)
                if t_e > t_cap:
                    t_e = t_cap
                    flags["engine_torque"][k] = True
        # ---- MG torques: engine speed PI (Eq. 6.4) + torquer, via the model
        e_w = w_cmd - w_e
        alpha = kp_w * e_w + ki_w * i_w
        t_road = float(pt.road_load_force_n(v)) * r_w / fd
        t_ext_out = -t_road
        A = np.array([[mm.M[0, 2], mm.M[0, 3]], [mm.drive[2], mm.drive[3]]])
        rhs = np.array([alpha - mm.M[0, 0] * t_e - mm.M[0, 1] * t_ext_out, t_drive_pt - mm.drive[0] * t_e - mm.drive[1] * t_ext_out])
        lo1, hi1 = mg1.torque_limits(w_mg[0])
        lo2, hi2 = mg2.torque_limits(w_mg[1])
        if abs(np.linalg.det(A)) > 1e-12 * np.abs(A).max() ** 2:
            A_inv = np.linalg.inv(A)
            cmd = A_inv @ rhs
            # engine-speed control has priority: if the speeder (MG1) cannot supply its share,
            # give the driver less output torque rather than lose the engine speed
            slope = A_inv[0, 1]  # d T_MG1 / d T_drive
            if (cmd[0] > hi1 or cmd[0] < lo1) and abs(slope) > 1e-12:
                target = _sat(cmd[0], float(lo1), float(hi1))
                delta = (target - cmd[0]) / slope  # change of the output torque that frees MG1
                if min(-t_drive_pt, 0.0) <= delta <= max(-t_drive_pt, 0.0):  # only by reducing it
                    cmd = cmd + A_inv[:, 1] * delta
        else:
            cmd = mm.static @ np.array([t_e, -t_drive_pt])
        c1, c2 = _sat(cmd[0], float(lo1), float(hi1)), _sat(cmd[1], float(lo2), float(hi2))
        flags["mg1_torque"][k] = c1 != cmd[0]
        flags["mg2_torque"][k] = c2 != cmd[1]
        if abs(e_w) < 50.0 and not flags["mg1_torque"][k]:
            i_w += e_w * dt
        # first-order torque lag (exact discretisation), then the battery power limits act on the
        # actual torques: trim MG2 (the torquer) first, then MG1
        t_mg[0] += (c1 - t_mg[0]) * lag1
        t_mg[1] += (c2 - t_mg[1]) * lag2
        p_lo, p_hi = (float(x) for x in batt.power_limits(soc))
        p1 = float(mg1.electrical_power(w_mg[0], t_mg[0]))
        p2 = float(mg2.electrical_power(w_mg[1], t_mg[1]))
        if p1 + p2 + p_acc > p_hi or p1 + p2 + p_acc < p_lo:
            flags["battery_power"][k] = True
            target = _sat(p1 + p2 + p_acc, p_lo, p_hi) - p_acc
            t_mg[1] = _torque_for_power(mg2, w_mg[1], target - p1, t_mg[1])
            p2 = float(mg2.electrical_power(w_mg[1], t_mg[1]))
            if abs(p1 + p2 - target) > 1.0:
                t_mg[0] = _torque_for_power(mg1, w_mg[0], target - p2, t_mg[0])
        # friction brakes take the braking the powertrain does not deliver
        t_vec = np.array([t_e, t_ext_out, t_mg[0], t_mg[1]])
        delivered = float(mm.drive @ t_vec)
        t_brake = 0.0
        brake_cap = brake_max_n * r_w / fd
        if t_drive_dem < delivered:
            t_brake = max(t_drive_dem - delivered, -brake_cap)
            flags["brake_force"][k] = t_brake <= -brake_cap + 1e-9
        t_vec[1] += t_brake
        # ---- dynamics (Eq. 3.4), explicit Euler
        acc = mm.M @ t_vec
        if fuelled and acc[0] > alpha and w_e > w_cmd and t_e > 0.0:
            # governor: the speeder is saturated and the engine would run away; cut its torque
            t_e_gov = max(t_e + (alpha - acc[0]) / mm.M[0, 0], 0.0)
            t_vec[0] += t_e_gov - t_e
            t_e = t_e_gov
            flags["engine_torque"][k] = True
            acc = mm.M @ t_vec
        w_e_new = w_e + dt * acc[0]
        w_out_new = w_out + dt * acc[1]
        t_clutch = 0.0
        if w_e_new < 0.0:  # one-way clutch: the engine cannot turn backwards
            need = -w_e_new / dt
            t_clutch = need / mm.M[0, 0]
            t_vec[0] += t_clutch
            acc = mm.M @ t_vec
            w_e_new, w_out_new = w_e + dt * acc[0], w_out + dt * acc[1]
            w_e_new = max(w_e_new, 0.0)
        if w_out_new < 0.0 and (t_brake < 0.0 or v_ref <= 0.0):
            # brakes stop the vehicle, they do not reverse it: the brake torque that lands exactly at rest
            t_brake = _sat(t_brake - w_out_new / (dt * mm.M[1, 1]), -brake_cap, brake_cap)
            t_vec[1] = t_ext_out + t_brake
            t_vec[0] -= t_clutch
            acc = mm.M @ t_vec
            w_e_new, w_out_new = w_e + dt * acc[0], w_out + dt * acc[1]
            if w_e_new < 0.0:
                t_clutch = -w_e_new / dt / mm.M[0, 0]
                t_vec[0] += t_clutch
                acc = mm.M @ t_vec
                w_e_new, w_out_new = max(w_e + dt * acc[0], 0.0), w_out + dt * acc[1]
            else:
                t_clutch = 0.0
        # ---- mid-step power terms and battery
        w_e_mid, w_out_mid = 0.5 * (w_e + w_e_new), 0.5 * (w_out + w_out_new)
        w_mg_new = mm.N @ np.array([w_e_new, w_out_new])
        w_mg_mid = 0.5 * (w_mg + w_mg_new)
        fuel = float(engine.fuel_rate(w_e_mid, t_e)) if fuelled else 0.0
        pe1 = float(mg1.electrical_power(w_mg_mid[0], t_mg[0]))
        pe2 = float(mg2.electrical_power(w_mg_mid[1], t_mg[1]))
        p_batt = pe1 + pe2 + p_acc
        i_batt = float(batt.current(soc, p_batt))
        voc = float(batt.voc(soc))
        r_b = float(batt.resistance(soc, p_batt))
        # record
        row = columns
        row["time_s"][k], row["speed_ref_mps"][k], row["speed_mps"][k], row["pedal"][k] = t, v_ref, v, pedal
        row["demand_power_w"][k], row["engine_on"][k], row["mode"][k] = p_d, engine_on, mode + 1
        row["engine_speed_radps"][k], row["output_speed_radps"][k] = w_e, w_out
        row["mg1_speed_radps"][k], row["mg2_speed_radps"][k] = w_mg[0], w_mg[1]
        row["engine_torque_nm"][k], row["engine_speed_cmd_radps"][k] = t_e, w_cmd
        row["mg1_torque_nm"][k], row["mg2_torque_nm"][k], row["brake_torque_nm"][k] = t_mg[0], t_mg[1], t_brake
        row["fuel_rate_gps"][k], row["mg1_elec_power_w"][k], row["mg2_elec_power_w"][k] = fuel, pe1, pe2
        row["battery_power_w"][k], row["battery_current_a"][k], row["soc"][k] = p_batt, i_batt, soc
        flags["mg1_speed"][k] = abs(w_mg[0]) > w_mg_max[0] * 1.001
        flags["mg2_speed"][k] = abs(w_mg[1]) > w_mg_max[1] * 1.001
        flags["engine_speed"][k] = w_e > w_emax * 1.001
        if k == n_steps:
            break
        # energy (mid-step)
        energy["fuel_j"] += fuel * engine.fuel_lhv_j_per_g * dt
        fuel_g += fuel * dt
        energy["engine_shaft_j"] += t_e * w_e_mid * dt
        energy["clutch_j"] += t_clutch * w_e_mid * dt
        energy["mg1_shaft_j"] += t_mg[0] * w_mg_mid[0] * dt
        energy["mg2_shaft_j"] += t_mg[1] * w_mg_mid[1] * dt
        energy["mg1_elec_j"] += pe1 * dt
        energy["mg2_elec_j"] += pe2 * dt
        for pe, tq, w in ((pe1, t_mg[0], w_mg_mid[0]), (pe2, t_mg[1], w_mg_mid[1])):
            if pe < 0:
                energy["gen_elec_out_j"] += -pe * dt
                energy["gen_mech_in_j"] += -tq * w * dt
        energy["road_j"] += t_road * w_out_mid * dt
        energy["brake_j"] += -t_brake * w_out_mid * dt
        energy["battery_chem_j"] += voc * i_batt * dt
        energy["battery_loss_j"] += i_batt**2 * r_b * dt
        energy["accessory_j"] += p_acc * dt
        soc = soc - i_batt * dt / batt.capacity_c  # Eq. (2.12)
        w_e, w_out = w_e_new, w_out_new
        # ---- synchronous mode shift (dual-mode designs): only when the joining shaft is at rest
        if join_row is not None and wanted_mode != mode:
            w_join_old, w_join_new = w_mg[join_row - 2], w_mg_new[join_row - 2]
            crossed = w_join_old * w_join_new <= 0.0 or abs(w_join_new) <= ctl.shift_speed_tolerance_radps
            if crossed and abs(w_join_new) <= 2 * ctl.shift_speed_tolerance_radps:
                before = _kinetic(J, w_e, w_out, w_mg_new)
                mode = wanted_mode
                w_e, w_out = _project(modes[mode], J, w_e, w_out, w_mg_new)
                after = _kinetic(J, w_e, w_out, modes[mode].N @ np.array([w_e, w_out]))
                energy["shift_j"] += before - after
                shifts += 1
        if progress and k % report_every == 0:
            progress(k / n_steps)
    if progress:
        progress(1.0)

    frame = pd.DataFrame(columns)
    for name, values in flags.items():
        frame[f"limit_{name}"] = values
    w_mg_end = modes[mode].N @ np.array([w_e, w_out])
    kinetic_end = _kinetic(J, w_e, w_out, w_mg_end)
    audit = energy_audit(energy, kinetic_end - kinetic0)
    summary = summarize(pt, cycle, frame, energy, fuel_g, audit, dt, shifts)
    return SimulationResult(frame, summary, audit, pt, cycle)


def _joining_row(pt: Powertrain) -> int:
    """The shaft row that mode 2 joins a formerly grounded node to (must be an MG row, section 4.3)."""
    d1, d2 = pt.design.D_kinematic(), pt.mode2.D_kinematic()
    diff = [(i, j) for i in range(d1.rows) for j in range(d1.cols) if d1[i, j] != d2[i, j]]
    rows = sorted({i for i, _ in diff})
    if len(rows) != 1 or rows[0] < 2:
        raise ConfigError(
            f"mode2 {pt.mode2.code!r} must differ from {pt.design.code!r} by one node joined to an MG shaft "
            "(a synchronous shift, section 4.3)"
        )
    return rows[0]


def _kinetic(J, w_e, w_out, w_mg) -> float:
    return 0.5 * (J[0] * w_e**2 + J[1] * w_out**2 + J[2] * w_mg[0] ** 2 + J[3] * w_mg[1] ** 2)


def _project(mm: ModeMatrices, J, w_e, w_out, w_mg) -> tuple[float, float]:
    """Clutch engagement: project the node speeds onto the new mode's constraint, conserving the
    generalised momentum (an impulse through the constraint forces): Ω⁺ = Ω − J⁻¹D(DᵀJ⁻¹D)⁻¹DᵀΩ."""
    omega = np.array([w_e, w_out, w_mg[0], w_mg[1]])
    D = mm.D
    J_inv = np.diag(1.0 / J)
    omega = omega - J_inv @ D @ np.linalg.solve(D.T @ J_inv @ D, D.T @ omega)
    return float(max(omega[0], 0.0)), float(omega[1])


def _torque_for_power(machine, speed, power_w, current_torque):
    """The torque (same limits) whose electrical power is ``power_w`` at ``speed`` (two fixed-point steps)."""
    if abs(speed) < 1e-6:
        return current_torque
    torque = power_w / speed
    for _ in range(3):
        eta = float(machine.efficiency(speed, torque))
        torque = power_w * eta / speed if power_w > 0 else power_w / (eta * speed)
    lo, hi = machine.torque_limits(speed)
    return _sat(torque, float(lo), float(hi))


def energy_audit(e: dict, kinetic_change_j: float) -> dict:
    """Energy balance of a run: sources (engine shaft, battery chemistry) against sinks (road,
    brakes, MG and battery losses, accessories, kinetic energy change, clutch and shift impulses).

    imbalance = engine shaft + battery chemical − road − brakes − MG losses − battery loss −
    accessories − ΔKE − shift loss + clutch work; tolerance = 1e-3 of the energy throughput.
    """
    mg_loss = (e["mg1_elec_j"] - e["mg1_shaft_j"]) + (e["mg2_elec_j"] - e["mg2_shaft_j"])
    sources = e["engine_shaft_j"] + e["battery_chem_j"] + e["clutch_j"]
    sinks = e["road_j"] + e["brake_j"] + mg_loss + e["battery_loss_j"] + e["accessory_j"] + kinetic_change_j + e["shift_j"]
    throughput = abs(e["engine_shaft_j"]) + abs(e["battery_chem_j"]) + e["road_j"] + abs(e["brake_j"]) + 1.0
    imbalance = sources - sinks
    return {
        "fuel_energy_mj": e["fuel_j"] / 1e6,
        "engine_shaft_mj": e["engine_shaft_j"] / 1e6,
        "engine_loss_mj": (e["fuel_j"] - e["engine_shaft_j"]) / 1e6,
        "battery_chemical_out_mj": e["battery_chem_j"] / 1e6,
        "battery_loss_mj": e["battery_loss_j"] / 1e6,
        "mg_loss_mj": mg_loss / 1e6,
        "road_mj": e["road_j"] / 1e6,
        "brake_mj": e["brake_j"] / 1e6,
        "accessory_mj": e["accessory_j"] / 1e6,
        "kinetic_change_mj": kinetic_change_j / 1e6,
        "shift_loss_mj": e["shift_j"] / 1e6,
        "one_way_clutch_mj": e["clutch_j"] / 1e6,
        "imbalance_mj": imbalance / 1e6,
        "imbalance_relative": imbalance / throughput,
        "tolerance_relative": AUDIT_TOLERANCE,
        "balanced": bool(abs(imbalance / throughput) <= AUDIT_TOLERANCE),
    }


def summarize(pt: Powertrain, cycle: Cycle, frame: pd.DataFrame, e: dict, fuel_g: float, audit: dict, dt: float, shifts: int) -> dict:
    """Fuel economy (raw and SOC-corrected), cycle following, limits reached."""
    distance_m = float(np.trapezoid(frame["speed_mps"], frame["time_s"]))
    miles = distance_m / M_PER_MILE
    liters = fuel_g / pt.engine.fuel_density_g_per_l
    mpg = miles / (liters / LITERS_PER_GALLON) if liters > 0 else float("inf")
    # SOC correction: the one rule of splitsearch.sim.soc_correction (energy-equivalent)
    fuel_corr_g, eta_engine, eta_gen = soc_correction.corrected_fuel_g(
        fuel_g, e["battery_chem_j"], e["engine_shaft_j"], e["fuel_j"], e["gen_elec_out_j"], e["gen_mech_in_j"], pt.engine.fuel_lhv_j_per_g)
    liters_corr = fuel_corr_g / pt.engine.fuel_density_g_per_l
    mpg_corr = miles / (liters_corr / LITERS_PER_GALLON) if liters_corr > 0 else float("inf")
    # speed error at each whole second of the cycle
    seconds = frame["time_s"].to_numpy()
    on_second = np.isclose(seconds, np.round(seconds), atol=dt / 4)
    err_mph = (frame["speed_mps"] - frame["speed_ref_mps"]).to_numpy() / MPS_PER_MPH
    err_s = np.abs(err_mph[on_second])
    worst = int(np.argmax(np.abs(err_mph) * on_second))
    limits = {name: int(frame[f"limit_{name}"].sum()) for name in LIMIT_FLAGS}
    over = np.abs(err_mph) > 2.0
    over_limits = {}
    if over.any():
        for name in LIMIT_FLAGS:
            n = int((frame[f"limit_{name}"].to_numpy() & over).sum())
            if n:
                over_limits[name] = n
    follows = bool((err_s <= 2.0).all())
    exceeded = {}
    for name in ("mg1_speed", "mg2_speed", "engine_speed"):
        hit = frame[f"limit_{name}"].to_numpy()
        if hit.any():
            exceeded[name] = {"seconds": float(hit.sum() * dt), "first_time_s": float(seconds[int(np.argmax(hit))])}
    parts = []
    if follows:
        parts.append(f"follows {cycle.name} within 2 mph at every second (max {err_s.max():.2f} mph)")
    else:
        binding = ", ".join(f"{k} ({v} steps)" for k, v in sorted(over_limits.items(), key=lambda kv: -kv[1])) or "none flagged"
        parts.append(
            f"off {cycle.name} by more than 2 mph for {int((err_s > 2.0).sum())} s, worst {err_s.max():.2f} mph at "
            f"t = {seconds[worst]:.0f} s; limits active then: {binding}"
        )
    for name, info in exceeded.items():
        parts.append(f"{name.replace('_', ' ')} limit exceeded for {info['seconds']:.1f} s from t = {info['first_time_s']:.1f} s")
    return {
        "verdict": "; ".join(parts),
        "feasible": follows and not exceeded,
        "limits_exceeded": exceeded,
        "cycle": cycle.name,
        "vehicle": pt.vehicle.name,
        "design": pt.design.code,
        "mode2": pt.mode2.code if pt.mode2 else None,
        "step_s": dt,
        "distance_km": distance_m / 1000.0,
        "fuel_g": fuel_g,
        "fuel_l_per_100km": liters / (distance_m / 1e5) if distance_m > 0 else float("nan"),
        "fuel_economy_mpg": mpg,
        "soc_start": float(frame["soc"].iloc[0]),
        "soc_end": float(frame["soc"].iloc[-1]),
        "soc_corrected_fuel_g": fuel_corr_g,
        "soc_corrected_mpg": mpg_corr,
        "soc_correction": soc_correction.describe(e["battery_chem_j"], eta_engine, eta_gen),
        "max_speed_error_mph": float(err_s.max()),
        "max_speed_error_time_s": float(seconds[worst]),
        "follows_cycle_within_2mph": follows,
        "seconds_off_by_more_than_2mph": int((err_s > 2.0).sum()),
        "limits_when_off_cycle": over_limits,
        "limit_steps": limits,
        "engine_on_fraction": float(frame["engine_on"].mean()),
        "mode_shifts": shifts,
        "energy_audit_balanced": bool(audit["balanced"]),
        "energy_imbalance_relative": audit["imbalance_relative"],
        "energy_tolerance_relative": audit["tolerance_relative"],
    }
