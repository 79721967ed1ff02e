"""Machine ratings and the battery that goes with them (thesis section 4.2, "component sizing").

The battery rule (``carry-mg-power``): the pack keeps its modules in series and gets the fewest parallel
strings with which it carries the machines' summed rated power both ways — discharge and charge
power limits (:meth:`splitsearch.powertrain.components.Battery.power_limits`) at least
MG1 + MG2 at every SOC of the window [soc_min, soc_max]. The shipped HMMWV pack (60 modules × 3
strings for 2 × 30 kW) follows this rule. ``fixed`` keeps the vehicle file's pack. Machines are
torque-scaled (ADVISOR ``mc_trq_scale``); their mass and inertia, and the pack's mass, scale with
them, and the vehicle mass counts them where the vehicle file says its mass excludes them.
"""

from __future__ import annotations

from typing import Literal

import math

import numpy as np

from splitsearch.errors import ConfigError
from splitsearch.powertrain.components import Battery
from splitsearch.powertrain.vehicle import build_machine

BatteryRule = Literal["carry-mg-power", "fixed"]
BATTERY_RULES = ("carry-mg-power", "fixed")
MAX_STRINGS = 1000


def window_power_limits_w(battery: Battery, soc_min: float, soc_max: float, extra_soc=()) -> tuple[float, float]:
    """(least charge power magnitude, least discharge power) in W (both ≥ 0) over the SOC window,
    sampled at 61 points and at ``extra_soc`` (the DP's SOC grid) inside it."""
    soc = np.union1d(np.linspace(soc_min, soc_max, 61), [x for x in extra_soc if soc_min <= x <= soc_max])
    lo, hi = battery.power_limits(soc)
    return float(np.min(-lo)), float(np.min(hi))


def strings_to_carry(config, power_w: float) -> int:
    """The fewest parallel strings with which the vehicle's pack carries ``power_w`` both ways over
    its SOC window (module docstring). The limits scale exactly with the strings (R / strings at the
    same voltages), so one string's limits decide."""
    if not (np.isfinite(power_w) and power_w >= 0):
        raise ConfigError(f"battery sizing: power {power_w} W must be finite and >= 0")
    b = config.battery
    one = Battery.load(b.map, b.modules, 1, b.temperature_c)
    per_string = min(window_power_limits_w(one, b.soc_min, b.soc_max, config.ddp.soc.values()))
    if not per_string > 0:
        raise ConfigError(f"[battery] {b.map} x {b.modules} modules: no power at some SOC in [{b.soc_min:g}, {b.soc_max:g}]")
    strings = max(1, math.ceil(power_w / per_string - 1e-9))
    if strings > MAX_STRINGS:
        raise ConfigError(f"battery sizing: {power_w / 1e3:g} kW needs {strings} strings of {b.modules} {b.map} modules (> {MAX_STRINGS})")
    return strings


def with_mg_ratings(config, mg1_kw: float | None = None, mg2_kw: float | None = None, battery: str = "carry-mg-power"):
    """A copy of a vehicle config with the machines rated ``mg1_kw`` / ``mg2_kw`` (None: as in the
    file) and the battery by ``battery`` (``carry-mg-power`` or ``fixed``, module docstring)."""
    if battery not in BATTERY_RULES:
        raise ConfigError(f"battery rule {battery!r}: allowed: {', '.join(BATTERY_RULES)}")
    updates = {}
    for name, kw in (("mg1", mg1_kw), ("mg2", mg2_kw)):
        if kw is None:
            continue
        if not (np.isfinite(kw) and kw > 0):
            raise ConfigError(f"[{name}.rated_power_kw] {kw}: must be finite and > 0")
        updates[name] = getattr(config, name).model_copy(update={"rated_power_kw": float(kw)})
    config = config.model_copy(update=updates)
    if battery == "carry-mg-power":
        total_w = sum(_rated_w(getattr(config, name)) for name in ("mg1", "mg2"))
        config = config.model_copy(update={"battery": config.battery.model_copy(update={"strings": strings_to_carry(config, total_w)})})
    return config


def _rated_w(section) -> float:
    """A machine section's rated power: the configured rating, else the map's."""
    return build_machine(section).rated_power_w
