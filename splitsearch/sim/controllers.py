"""Supervisory controllers (thesis Table 2.1) behind one interface, :class:`SupervisoryController`:
each step the simulator gives a :class:`ControllerInput` and receives a :class:`ControllerOutput`.
The rule-based THS strategy is the one shipped; ECMS and SDP controllers implement the same Protocol."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from splitsearch.powertrain.vehicle import Powertrain


@dataclass
class ControllerInput:
    """The state a controller sees at a step: time, vehicle speed, demanded wheel power, SOC, engine speed, on/off, mode (0-based)."""

    time_s: float
    speed_mps: float
    demand_power_w: float
    soc: float
    engine_speed_radps: float
    engine_on: bool
    mode: int


@dataclass
class ControllerOutput:
    """A decision: engine on/off, the engine power command (W), the mode wanted (0-based)."""

    engine_on: bool
    engine_power_w: float
    mode: int


class SupervisoryController(Protocol):
    """What the simulator needs of a controller: a decision per step from the step's state."""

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

