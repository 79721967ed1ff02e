"""Forward-looking simulation of any two-DOF design (thesis sections 2.1, 2.4, 2.5, 6.1).

Per fixed step (``[simulation] step_s``, 0.05 s by default, which resolves the 0.05 s MG torque
lag; halving it changes fuel by < 1 %, ``tests/integration/test_simulate.py``), the
:class:`Stepper` advances a small :class:`SimState`:

1. **Driver** (:mod:`splitsearch.sim.driver`, section 2.5): the pedal and the demanded wheel force.
2. **Supervisory controller** (:mod:`splitsearch.sim.controllers`, Table 2.1): engine on/off and its
   power command; for dual-mode designs the simulator seeks the synchronous point.
3. **Engine optimisation** (section 6.1): the commanded power sets the engine speed on the optimal
   operating line; the engine delivers the line's torque. MG1 (the speeder) holds the speed by
   feed-forward plus PI, Eqs. (6.3)-(6.4), and MG2 (the torquer) supplies the rest of the demanded
   output torque: both MG torques are found together from the universal model so that the engine
   acceleration equals the PI's demand and the torque the gears deliver to the vehicle equals the
   driver's; at steady state this is the static torque split T = D F (Eq. 6.3).
4. MG torque limits, battery power limits (MG2 is trimmed first), friction brakes for the braking
   the MGs cannot take, first-order MG torque lag (exact discretisation).
5. **Dynamics**: Ω̇ = M T (Eq. 3.4) by explicit Euler on the two independent speeds; the engine
   cannot turn backwards (a one-way clutch reacts when it would).
6. Power terms at the step's mid-point speeds by the step model
   (:class:`splitsearch.powertrain.step.StepState`), so the discrete mechanical energy balance
   closes to rounding and no energy is created.

After the run :func:`splitsearch.sim.audit.energy_audit` checks fuel, battery, road, brake and component energies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
import pandas as pd

from splitsearch.errors import ConfigError
from splitsearch.powertrain.cycles import Cycle
from splitsearch.powertrain.step import StepModel, StepState, kinetic_energy_j, step_models
from splitsearch.powertrain.vehicle import Powertrain
from splitsearch.sim.audit import ENERGY_TERMS, LIMIT_FLAGS, energy_audit, summarize
from splitsearch.sim.controllers import ControllerInput, RuleBasedController, SupervisoryController
from splitsearch.sim.driver import Driver, saturate
from splitsearch.sim.result import SimulationResult

REGEN_MIN_SPEED_MPS = 0.5  # below this the friction brakes alone stop and hold the vehicle
FUEL_ON_SPEED_FRACTION = 0.6  # a cranked engine is fuelled from this fraction of its idle speed
SPEEDER_MARGIN = 0.9  # share of MG1's torque range the engine torque may load (the rest is for speed control)
SPEED_MARGIN = 0.9  # engine-speed commands keep the MGs this far inside their speed limits
COLUMNS = (
    "time_s", "speed_ref_mps", "speed_mps", "pedal", "demand_power_w", "engine_on", "mode",
    "engine_speed_radps", "output_speed_radps", "mg1_speed_radps", "mg2_speed_radps",
    "engine_torque_nm", "engine_speed_cmd_radps", "mg1_torque_nm", "mg2_torque_nm", "brake_torque_nm",
    "fuel_rate_gps", "mg1_elec_power_w", "mg2_elec_power_w", "battery_power_w", "battery_current_a", "soc",
)


@dataclass
class SimState:
    """What carries over from one step to the next."""

    mode: int
    output_speed_radps: float
    soc: float
    engine_speed_radps: float = 0.0
    mg_torque_nm: list = field(default_factory=lambda: [0.0, 0.0])  # actual (lagged) MG torques
    speed_integral: float = 0.0  # engine-speed PI
    engine_on: bool = False
    shifts: int = 0
    fuel_g: float = 0.0


@dataclass(slots=True)
class _Step:
    """One step's working values (the step's decisions and torques)."""

    k: int
    speed_mps: float
    mg_speeds: np.ndarray
    t_drive_dem: float = 0.0
    t_drive_pt: float = 0.0
    wanted_mode: int = 0
    w_cmd: float = 0.0
    fuelled: bool = False
    t_e: float = 0.0
    t_ext_out: float = 0.0
    t_brake: float = 0.0
    t_clutch: float = 0.0
    alpha: float = 0.0


class Stepper:
    """The simulation of one powertrain over one cycle: constants, recorders and the step functions."""

    def __init__(self, powertrain: Powertrain, cycle: Cycle, controller: SupervisoryController, dt: float):
        pt = self.pt = powertrain
        self.cycle, self.controller, self.dt = cycle, controller, dt
        self.steps: tuple[StepModel, ...] = step_models(pt, symbolic=True)
        self.modes = [s.mode for s in self.steps]
        self.join_row = pt.joining_row if len(self.modes) == 2 else None
        self.sync_ratio = 0.0
        if self.join_row is not None:
            n_row = self.modes[0].N[self.join_row - 2]
            if abs(n_row[0]) < 1e-12:
                raise ConfigError(f"mode shift of {pt.design.code!r}: the joining shaft's speed does not depend on the engine")
            self.sync_ratio = -n_row[1] / n_row[0]  # ω_e/ω_out at which the joining shaft stands still
        self.driver = Driver.for_powertrain(pt)
        self.ool = pt.engine.optimal_line()
        veh = pt.vehicle
        self.brake_cap = float(pt.output_torque_nm(veh.max_brake_force_n or pt.mass_kg * veh.gravity_mps2))
        self.w_idle, self.w_emax = pt.engine_idle_speed_radps, pt.engine_max_speed_radps
        self.w_mg_max = (pt.mg_max_speed_radps(1), pt.mg_max_speed_radps(2))
        bw = pt.config.controller.engine_speed_bandwidth_radps
        self.kp_w, self.ki_w = 2.0 * bw, bw * bw  # PI on engine speed: critically damped at the bandwidth
        self.lag = (1.0 - math.exp(-dt / pt.mg1.time_constant_s), 1.0 - math.exp(-dt / pt.mg2.time_constant_s))
        self.n_steps = int(math.floor(cycle.duration_s / dt + 1e-9))
        self.times = float(cycle.time_s[0]) + dt * np.arange(self.n_steps + 1)
        self.v_ref = cycle.speed_at(self.times)
        self.columns = {k: np.zeros(self.n_steps + 1) for k in COLUMNS}
        self.flags = {k: np.zeros(self.n_steps + 1, dtype=bool) for k in LIMIT_FLAGS}
        self.energy = dict.fromkeys(ENERGY_TERMS, 0.0)
        self.state = SimState(0, float(pt.output_speed_radps(self.v_ref[0])), pt.config.battery.soc_initial)
        self.kinetic0 = self._kinetic(self.state.engine_speed_radps, self.state.output_speed_radps, self._mg_speeds(0))

    def _mg_speeds(self, mode, w_e=None, w_out=None):
        s = self.state
        w_e = s.engine_speed_radps if w_e is None else w_e
        w_out = s.output_speed_radps if w_out is None else w_out
        return self.modes[mode].N @ np.array([w_e, w_out])

    def _kinetic(self, w_e, w_out, w_mg) -> float:
        return kinetic_energy_j(self.pt.inertias, w_e, w_out, w_mg[0], w_mg[1])

    # ---- the step
    def step(self, k: int) -> bool:
        """Advance one step; False after recording the last sample."""
        s = self.state
        v = float(self.pt.speed_mps(s.output_speed_radps))
        st = _Step(k, v, self._mg_speeds(s.mode))
        pedal, p_d = self._driver(st)
        out = self.controller.decide(ControllerInput(self.times[k], v, p_d, s.soc, s.engine_speed_radps, s.engine_on, s.mode))
        s.engine_on = out.engine_on
        self._engine_command(st, out.engine_power_w)
        self._mg_torques(st)
        t_vec = self._brakes(st)
        w_new = self._integrate(st, t_vec)
        w_mg_new = self._mg_speeds(s.mode, *w_new)
        # the step's speeds at both ends (MG speeds by Eq. 4.8 in matrix form), torques held over it
        result = StepState(self.steps[s.mode], None, s.engine_speed_radps, w_new[0], st.mg_speeds[0], w_mg_new[0], st.mg_speeds[1], w_mg_new[1],
                           st.t_e, s.mg_torque_nm[0], s.mg_torque_nm[1], st.t_brake)
        power = self._record(st, result, pedal, p_d)
        if k == self.n_steps:
            return False
        self._book(st, result, w_new, power)
        self._shift(st, w_mg_new)
        return True

    def _driver(self, st: _Step):
        k, v = st.k, st.speed_mps
        v_ref, v_next = self.v_ref[k], self.v_ref[min(k + 1, self.n_steps)]
        pedal = self.driver.pedal(v_ref, v_next, v, self.dt, self.pt.road_load_force_n)
        f_dem = pedal * self.driver.max_force_n
        st.t_drive_dem = float(self.pt.output_torque_nm(f_dem))
        st.t_drive_pt = st.t_drive_dem if (st.t_drive_dem >= 0 or v > REGEN_MIN_SPEED_MPS) else 0.0
        return pedal, f_dem * v

    def _engine_window(self, mm, w_out):
        """Engine speeds that keep both MGs inside SPEED_MARGIN of their speed limits (Eq. 4.8)."""
        lo, hi = 0.0, self.w_emax
        for i in range(2):
            a, b = mm.N[i, 0], mm.N[i, 1]
            if abs(a) > 1e-12:
                w_lim = SPEED_MARGIN * self.w_mg_max[i]
                bounds = sorted(((-w_lim - b * w_out) / a, (w_lim - b * w_out) / a))
                lo, hi = max(lo, bounds[0]), min(hi, bounds[1])
        return lo, hi

    def _engine_command(self, st: _Step, p_e: float):
        """Engine speed command, fuelling and torque (section 6.1), and the speeder's torque cap."""
        s, pt, k = self.state, self.pt, st.k
        mm = self.modes[s.mode]
        w_e, w_out, w_idle, w_emax = s.engine_speed_radps, s.output_speed_radps, self.w_idle, self.w_emax
        lo, hi = self._engine_window(mm, w_out)
        ctl = pt.config.controller
        st.wanted_mode = s.mode
        if self.join_row is not None:
            if s.mode == 0 and st.speed_mps >= ctl.shift_up_speed_mps:
                st.wanted_mode = 1
            elif s.mode == 1 and st.speed_mps <= ctl.shift_down_speed_mps:
                st.wanted_mode = 0
        if s.engine_on:
            w_cmd = float(self.ool.speed_for_power(p_e)) if p_e > 0 else w_idle
            if st.wanted_mode != s.mode:
                w_cmd = self.sync_ratio * w_out  # steer the engine to the synchronous point
            w_cmd = saturate(w_cmd, max(w_idle, lo), max(min(w_emax, hi), w_idle))
            fuelled = w_e >= FUEL_ON_SPEED_FRACTION * w_idle
            t_e = min(p_e / max(w_cmd, 1.0), float(pt.engine.max_torque(w_e))) if fuelled else 0.0
            self.flags["engine_torque"][k] = fuelled and p_e / max(w_cmd, 1.0) > float(pt.engine.max_torque(w_e)) + 1e-9
        elif lo >= FUEL_ON_SPEED_FRACTION * w_idle:
            # "off", but the MG speed limits keep the engine turning: idle it (zero torque) rather
            # than have MG1 drag it round unfuelled
            w_cmd = saturate(max(lo, w_idle), 0.0, max(min(w_emax, hi), w_idle))
            fuelled = w_e >= FUEL_ON_SPEED_FRACTION * w_idle
            t_e = 0.0
        else:
            w_cmd, fuelled, t_e = max(lo, 0.0), False, 0.0
        if not fuelled and w_e > 1.0:
            t_e = float(pt.engine.closed_throttle_torque(w_e)) * min(w_e / w_idle, 1.0)  # unfuelled drag
        elif fuelled:
            # the speeder (MG1) must be able to react the engine torque (static split, Eq. 6.3)
            lo1s, hi1s = (SPEEDER_MARGIN * float(x) for x in pt.mg1.torque_limits(st.mg_speeds[0]))
            a1, b1 = mm.static[0, 0], mm.static[0, 1] * -st.t_drive_dem
            if abs(a1) > 1e-12:
                bounds = sorted(((lo1s - b1) / a1, (hi1s - b1) / a1))
                t_cap = max(bounds[1], 0.0)
                if t_e > t_cap:
                    t_e = t_cap
                    self.flags["engine_torque"][k] = True
        st.w_cmd, st.fuelled, st.t_e = w_cmd, fuelled, t_e

    def _mg_torques(self, st: _Step):
        """MG torque commands (engine-speed PI, Eq. 6.4, and the torquer, via the model), their limits
        and lags, then the battery power limits on the actual torques (MG2 trimmed first)."""
        s, pt, k, dt = self.state, self.pt, st.k, self.dt
        mm = self.modes[s.mode]
        w_mg = st.mg_speeds
        e_w = st.w_cmd - s.engine_speed_radps
        st.alpha = self.kp_w * e_w + self.ki_w * s.speed_integral
        st.t_ext_out = self.steps[s.mode].output_torque_nm(st.speed_mps)  # minus the road load
        A = np.array([[mm.M[0, 2], mm.M[0, 3]], [mm.drive[2], mm.drive[3]]])
        rhs = np.array([st.alpha - mm.M[0, 0] * st.t_e - mm.M[0, 1] * st.t_ext_out, st.t_drive_pt - mm.drive[0] * st.t_e - mm.drive[1] * st.t_ext_out])
        lo1, hi1 = pt.mg1.torque_limits(w_mg[0])
        lo2, hi2 = pt.mg2.torque_limits(w_mg[1])
        if abs(np.linalg.det(A)) > 1e-12 * np.abs(A).max() ** 2:
            A_inv = np.linalg.inv(A)
            cmd = A_inv @ rhs
            # engine-speed control has priority: if the speeder (MG1) cannot supply its share,
            # give the driver less output torque rather than lose the engine speed
            slope = A_inv[0, 1]  # d T_MG1 / d T_drive
            if (cmd[0] > hi1 or cmd[0] < lo1) and abs(slope) > 1e-12:
                target = saturate(cmd[0], float(lo1), float(hi1))
                delta = (target - cmd[0]) / slope  # change of the output torque that frees MG1
                if min(-st.t_drive_pt, 0.0) <= delta <= max(-st.t_drive_pt, 0.0):  # only by reducing it
                    cmd = cmd + A_inv[:, 1] * delta
        else:
            cmd = mm.static @ np.array([st.t_e, -st.t_drive_pt])
        c1, c2 = saturate(cmd[0], float(lo1), float(hi1)), saturate(cmd[1], float(lo2), float(hi2))
        self.flags["mg1_torque"][k] = c1 != cmd[0]
        self.flags["mg2_torque"][k] = c2 != cmd[1]
        if abs(e_w) < 50.0 and not self.flags["mg1_torque"][k]:
            s.speed_integral += e_w * dt
        t_mg = s.mg_torque_nm
        t_mg[0] += (c1 - t_mg[0]) * self.lag[0]
        t_mg[1] += (c2 - t_mg[1]) * self.lag[1]
        p_acc = pt.vehicle.accessory_power_w
        p_lo, p_hi = (float(x) for x in pt.battery.power_limits(s.soc))
        p1 = float(pt.mg1.electrical_power(w_mg[0], t_mg[0]))
        p2 = float(pt.mg2.electrical_power(w_mg[1], t_mg[1]))
        if p1 + p2 + p_acc > p_hi or p1 + p2 + p_acc < p_lo:
            self.flags["battery_power"][k] = True
            target = saturate(p1 + p2 + p_acc, p_lo, p_hi) - p_acc
            t_mg[1] = _torque_for_power(pt.mg2, w_mg[1], target - p1, t_mg[1])
            p2 = float(pt.mg2.electrical_power(w_mg[1], t_mg[1]))
            if abs(p1 + p2 - target) > 1.0:
                t_mg[0] = _torque_for_power(pt.mg1, w_mg[0], target - p2, t_mg[0])

    def _brakes(self, st: _Step) -> np.ndarray:
        """The friction brakes take the braking the powertrain does not deliver; returns the node torques."""
        t_mg = self.state.mg_torque_nm
        t_vec = np.array([st.t_e, st.t_ext_out, t_mg[0], t_mg[1]])
        delivered = float(self.modes[self.state.mode].drive @ t_vec)
        st.t_brake = 0.0
        if st.t_drive_dem < delivered:
            st.t_brake = max(st.t_drive_dem - delivered, -self.brake_cap)
            self.flags["brake_force"][st.k] = st.t_brake <= -self.brake_cap + 1e-9
        t_vec[1] += st.t_brake
        return t_vec

    def _integrate(self, st: _Step, t_vec: np.ndarray) -> tuple[float, float]:
        """Eq. (3.4) by explicit Euler, with the governor, the one-way clutch and brakes that stop, not reverse."""
        s, dt, k = self.state, self.dt, st.k
        mm = self.modes[s.mode]
        w_e, w_out = s.engine_speed_radps, s.output_speed_radps
        acc = mm.M @ t_vec
        if st.fuelled and acc[0] > st.alpha and w_e > st.w_cmd and st.t_e > 0.0:
            # governor: the speeder is saturated and the engine would run away; cut its torque
            t_e_gov = max(st.t_e + (st.alpha - acc[0]) / mm.M[0, 0], 0.0)
            t_vec[0] += t_e_gov - st.t_e
            st.t_e = t_e_gov
            self.flags["engine_torque"][k] = True
            acc = mm.M @ t_vec
        w_e_new, w_out_new = w_e + dt * acc[0], w_out + dt * acc[1]
        t_clutch = 0.0
        if w_e_new < 0.0:  # one-way clutch: the engine cannot turn backwards
            t_clutch = -w_e_new / dt / mm.M[0, 0]
            t_vec[0] += t_clutch
            acc = mm.M @ t_vec
            w_e_new, w_out_new = w_e + dt * acc[0], w_out + dt * acc[1]
            w_e_new = max(w_e_new, 0.0)
        if w_out_new < 0.0 and (st.t_brake < 0.0 or self.v_ref[k] <= 0.0):
            # brakes stop the vehicle, they do not reverse it: the brake torque that lands exactly at rest
            st.t_brake = saturate(st.t_brake - w_out_new / (dt * mm.M[1, 1]), -self.brake_cap, self.brake_cap)
            t_vec[1] = st.t_ext_out + st.t_brake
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
        st.t_clutch = t_clutch
        return w_e_new, w_out_new

    def _record(self, st: _Step, result: StepState, pedal: float, p_d: float) -> tuple:
        """Mid-step power terms (the step model) and the battery; one row of the time series."""
        s, pt, k = self.state, self.pt, st.k
        fuel = float(result.fuel_rate_gps()) if st.fuelled else 0.0
        pe1, pe2 = (float(x) for x in result.electrical_power_w())
        p_batt = pe1 + pe2 + pt.vehicle.accessory_power_w
        i_batt = float(pt.battery.current(s.soc, p_batt))
        w_mg = st.mg_speeds
        row = self.columns
        row["time_s"][k], row["speed_ref_mps"][k], row["speed_mps"][k], row["pedal"][k] = self.times[k], self.v_ref[k], st.speed_mps, pedal
        row["demand_power_w"][k], row["engine_on"][k], row["mode"][k] = p_d, s.engine_on, s.mode + 1
        row["engine_speed_radps"][k], row["output_speed_radps"][k] = s.engine_speed_radps, s.output_speed_radps
        row["mg1_speed_radps"][k], row["mg2_speed_radps"][k] = w_mg[0], w_mg[1]
        row["engine_torque_nm"][k], row["engine_speed_cmd_radps"][k] = st.t_e, st.w_cmd
        row["mg1_torque_nm"][k], row["mg2_torque_nm"][k], row["brake_torque_nm"][k] = s.mg_torque_nm[0], s.mg_torque_nm[1], st.t_brake
        row["fuel_rate_gps"][k], row["mg1_elec_power_w"][k], row["mg2_elec_power_w"][k] = fuel, pe1, pe2
        row["battery_power_w"][k], row["battery_current_a"][k], row["soc"][k] = p_batt, i_batt, s.soc
        self.flags["mg1_speed"][k] = abs(w_mg[0]) > self.w_mg_max[0] * 1.001
        self.flags["mg2_speed"][k] = abs(w_mg[1]) > self.w_mg_max[1] * 1.001
        self.flags["engine_speed"][k] = s.engine_speed_radps > self.w_emax * 1.001
        return fuel, pe1, pe2, p_batt, i_batt

    def _book(self, st: _Step, result: StepState, w_new, power):
        """The step's energies (mid-step), the SOC update (Eq. 2.12) and the new speeds."""
        s, pt, dt, e = self.state, self.pt, self.dt, self.energy
        fuel, pe1, pe2, p_batt, i_batt = power
        t_mg = s.mg_torque_nm
        w_e_mid, w1_mid, w2_mid = result.engine_mid_radps, result.mg1_mid_radps, result.mg2_mid_radps
        w_out_mid = 0.5 * (s.output_speed_radps + w_new[1])
        e["fuel_j"] += fuel * pt.engine.fuel_lhv_j_per_g * dt
        s.fuel_g += fuel * dt
        e["engine_shaft_j"] += st.t_e * w_e_mid * dt
        e["clutch_j"] += st.t_clutch * w_e_mid * dt
        e["mg1_shaft_j"] += t_mg[0] * w1_mid * dt
        e["mg2_shaft_j"] += t_mg[1] * w2_mid * dt
        e["mg1_elec_j"] += pe1 * dt
        e["mg2_elec_j"] += pe2 * dt
        for pe, tq, w in ((pe1, t_mg[0], w1_mid), (pe2, t_mg[1], w2_mid)):
            if pe < 0:
                e["gen_elec_out_j"] += -pe * dt
                e["gen_mech_in_j"] += -tq * w * dt
        e["road_j"] += -st.t_ext_out * w_out_mid * dt
        e["brake_j"] += -st.t_brake * w_out_mid * dt
        e["battery_chem_j"] += float(pt.battery.voc(s.soc)) * i_batt * dt
        e["battery_loss_j"] += i_batt**2 * float(pt.battery.resistance(s.soc, p_batt)) * dt
        e["accessory_j"] += pt.vehicle.accessory_power_w * dt
        s.soc = s.soc - i_batt * dt / pt.battery.capacity_c  # Eq. (2.12)
        s.engine_speed_radps, s.output_speed_radps = w_new

    def _shift(self, st: _Step, w_mg_new):
        """Synchronous mode shift (dual-mode designs): only when the joining shaft is at rest."""
        s = self.state
        tol = self.pt.config.controller.shift_speed_tolerance_radps
        if self.join_row is None or st.wanted_mode == s.mode:
            return
        w_join_old, w_join_new = st.mg_speeds[self.join_row - 2], w_mg_new[self.join_row - 2]
        crossed = w_join_old * w_join_new <= 0.0 or abs(w_join_new) <= tol
        if crossed and abs(w_join_new) <= 2 * tol:
            before = self._kinetic(s.engine_speed_radps, s.output_speed_radps, w_mg_new)
            s.mode = st.wanted_mode
            s.engine_speed_radps, s.output_speed_radps = _project(self.modes[s.mode], self.pt.inertias, s.engine_speed_radps, s.output_speed_radps, w_mg_new)
            after = self._kinetic(s.engine_speed_radps, s.output_speed_radps, self._mg_speeds(s.mode))
            self.energy["shift_j"] += before - after
            s.shifts += 1

    def result(self) -> SimulationResult:
        frame = pd.DataFrame(self.columns)
        for name, values in self.flags.items():
            frame[f"limit_{name}"] = values
        s = self.state
        kinetic_end = self._kinetic(s.engine_speed_radps, s.output_speed_radps, self._mg_speeds(s.mode))
        audit = energy_audit(self.energy, kinetic_end - self.kinetic0)
        summary = summarize(self.pt, self.cycle, frame, self.energy, s.fuel_g, audit, self.dt, s.shifts)
        return SimulationResult(frame, summary, audit, self.pt, self.cycle)


def simulate(
    powertrain: Powertrain,
    cycle: Cycle,
    controller: Optional[SupervisoryController] = None,
    step_s: Optional[float] = None,
    progress: Optional[Callable[[float], None]] = None,
) -> SimulationResult:
    """Run the forward-looking simulation of ``powertrain`` over ``cycle`` (module docstring)."""
    dt = float(step_s or powertrain.config.simulation.step_s)
    if not 0 < dt <= 1.0:
        raise ConfigError(f"step_s {dt}: must be in (0, 1] s")
    stepper = Stepper(powertrain, cycle, controller or RuleBasedController(powertrain), dt)
    report_every = max(1, stepper.n_steps // 100)
    for k in range(stepper.n_steps + 1):
        if not stepper.step(k):
            break
        if progress and k % report_every == 0:
            progress(k / stepper.n_steps)
    if progress:
        progress(1.0)
    return stepper.result()


def _project(mm, J, w_e, w_out, w_mg) -> tuple[float, float]:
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
    return saturate(torque, float(lo), float(hi))
