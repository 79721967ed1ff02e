"""Component models (thesis section 2.2) on the shipped ADVISOR 2003 maps or a user JSON file.

* :class:`Engine` — max-torque and closed-throttle curves, fuel-rate map (g/s over speed × torque),
  torque from normalised throttle, inertia, optimal operating line (least fuel for each power).
* :class:`MotorGenerator` — efficiency over speed and torque in all four quadrants, motoring and
  generating torque limits versus speed, electrical power by Eq. (2.10).
* :class:`Battery` — Rint model: V_oc(SOC), R(SOC) for charge and discharge, current from
  P = V_oc·I − I²·R (Eq. 2.13, the physically right root), SOC by Eq. (2.12), power limits.

Sign convention (everywhere): a machine's torque ``torque_nm`` acts on its shaft; it is
*motoring* (draws electrical power) when torque and speed have the same sign. Electrical power
``> 0`` is drawn from the battery. Battery power ``> 0`` is discharge.

**Scaling** (ADVISOR's method, ``fc_trq_scale`` / ``mc_trq_scale``): a map is scaled to a new
rated power by multiplying its torque axis and torque curves by ``s = P_new / P_rated`` at
unchanged speeds. The engine's fuel-rate values are multiplied by ``s`` too, so its efficiency
map is unchanged; a machine's efficiency map is unchanged on the scaled torque axis. Inertia and
mass scale by ``s`` (a torque-scaled machine has proportionally more active material).
"""

from __future__ import annotations

import difflib
import json
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np

from splitsearch.powertrain.interp import bilinear, electrical_power as _electrical_power  # bilinear re-exported: the maps' interpolation

from splitsearch.config import read_text
from splitsearch.errors import ConfigError


ENGINES = ("FC_PRIUS_JPN", "FC_CI119", "FC_CI205", "FC_CI330")
MACHINES = ("GC_PRIUS_JPN", "MC_PRIUS_JPN", "MC_PM49", "MC_PM58", "MC_PM100_UQM", "MC_AC75")
BATTERIES = ("ESS_NIMH6", "ESS_LI7_temp")


def _closest(name: str, choices) -> str:
    match = difflib.get_close_matches(name.upper(), [c.upper() for c in choices], n=1, cutoff=0.0)
    return next(c for c in choices if c.upper() == match[0]) if match else choices[0]


class _Twice(Exception):
    """A JSON object names a key twice (json keeps the last silently)."""


def _once(pairs: list) -> dict:
    """``object_pairs_hook`` of a component file: an object whose keys are all distinct."""
    out = {}
    for key, value in pairs:
        if key in out:
            raise _Twice(key)
        out[key] = value
    return out


def _read_json(name_or_path: str, kind: str, choices: tuple[str, ...]) -> tuple[dict, str]:
    by_upper = {c.upper(): c for c in choices}
    if str(name_or_path).upper() in by_upper:
        name = by_upper[str(name_or_path).upper()]
        with resources.files("splitsearch.data").joinpath("components").joinpath(f"{name}.json").open("r") as fh:
            return json.load(fh), name
    path = Path(name_or_path)
    if path.suffix.lower() == ".json":
        text = read_text(path, f"{kind} file")
        try:
            data = json.loads(text, object_pairs_hook=_once)
        except _Twice as exc:
            raise ConfigError(f"{kind} file {str(path)!r}: key {exc.args[0]!r} is given twice (which value is meant cannot be told)") from None
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{kind} file {str(path)!r} is not valid JSON: {exc}") from None
        except RecursionError:
            raise ConfigError(f"{kind} file {str(path)!r}: JSON nested too deeply (a component map is a flat object of arrays)") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{kind} file {str(path)!r} must hold a JSON object, got {type(data).__name__} {text.strip()[:20]!r}")
        return data, str(path)
    raise ConfigError(
        f"unknown {kind} {name_or_path!r}; shipped: {', '.join(choices)} "
        f"(closest: {_closest(str(name_or_path), choices)}), or give a .json path in the same layout"
    )


def _array(data: dict, key: str, where: str, ndim: int = 1) -> np.ndarray:
    if key not in data:
        raise ConfigError(f"{where}: missing key {key!r}")
    try:
        a = np.asarray(data[key], dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: [{key}] must be numbers") from None
    if a.ndim != ndim:
        raise ConfigError(f"{where}: [{key}] must be {ndim}-D, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ConfigError(f"{where}: [{key}] has NaN or infinite values")
    return a


def _axis(data: dict, key: str, where: str) -> np.ndarray:
    a = _array(data, key, where)
    if len(a) < 2 or (np.diff(a) <= 0).any():
        raise ConfigError(f"{where}: map axis [{key}] must be strictly increasing with at least 2 points")
    return a


def _scalar(data: dict, key: str, where: str, minimum: float | None = 0.0, strict: bool = True) -> float:
    if key not in data:
        raise ConfigError(f"{where}: missing key {key!r}")
    if isinstance(data[key], bool) or not isinstance(data[key], (int, float)):  # true read as 1 kg·m², "0.1" parsed: refused
        raise ConfigError(f"{where}: [{key}] {data[key]!r} must be a number")
    value = float(data[key])
    if not np.isfinite(value):
        raise ConfigError(f"{where}: [{key}] {value}: must be a finite number")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ConfigError(f"{where}: [{key}] {value}: must be {'>' if strict else '>='} {minimum}")
    return value


def _shape(a: np.ndarray, shape: tuple[int, ...], key: str, where: str) -> None:
    if a.shape != shape:
        raise ConfigError(f"{where}: [{key}] has shape {a.shape}, the axes need {shape}")


# ----------------------------------------------------------------------------------- engine
@dataclass(frozen=True)
class Engine:
    """An engine map (thesis section 2.2.2). Speeds in rad/s, torques in N·m, fuel in g/s."""

    name: str
    speed_radps: np.ndarray
    torque_nm: np.ndarray
    fuel_rate_gps: np.ndarray  # [speed, torque]
    max_torque_nm_vs_speed: np.ndarray
    closed_throttle_torque_nm_vs_speed: np.ndarray
    inertia_kgm2: float
    mass_kg: float
    fuel_lhv_j_per_g: float
    fuel_density_g_per_l: float
    source: str = ""

    @classmethod
    def load(cls, name_or_path: str) -> "Engine":
        data, name = _read_json(name_or_path, "engine", ENGINES)
        return cls.from_dict(data, name)

    @classmethod
    def from_dict(cls, data: dict, name: str = "engine") -> "Engine":
        where = f"engine {name}"
        speed = _axis(data, "speed_radps", where)
        torque = _axis(data, "torque_nm", where)
        fuel = _array(data, "fuel_rate_gps", where, 2)
        _shape(fuel, (len(speed), len(torque)), "fuel_rate_gps", where)
        if (fuel < 0).any():
            raise ConfigError(f"{where}: [fuel_rate_gps] must be >= 0")
        tmax = _array(data, "max_torque_nm_vs_speed", where)
        tct = _array(data, "closed_throttle_torque_nm_vs_speed", where)
        _shape(tmax, speed.shape, "max_torque_nm_vs_speed", where)
        if not (speed * tmax).max() > 0 or (tmax < 0).any():
            raise ConfigError(f"{where}: [max_torque_nm_vs_speed] must be >= 0, and > 0 at some speed above 0 (the engine's rated power is its peak)")
        _shape(tct, speed.shape, "closed_throttle_torque_nm_vs_speed", where)
        return cls(
            name=str(data.get("name", name)),
            speed_radps=speed,
            torque_nm=torque,
            fuel_rate_gps=fuel,
            max_torque_nm_vs_speed=tmax,
            closed_throttle_torque_nm_vs_speed=tct,
            inertia_kgm2=_scalar(data, "inertia_kgm2", where),
            mass_kg=_scalar(data, "mass_kg", where),
            fuel_lhv_j_per_g=_scalar(data, "fuel_lhv_J_per_g", where),
            fuel_density_g_per_l=_scalar(data, "fuel_density_g_per_l", where),
            source=json.dumps(data.get("source", {})),
        )

    @property
    def min_speed_radps(self) -> float:
        return float(self.speed_radps[0])

    @property
    def max_speed_radps(self) -> float:
        return float(self.speed_radps[-1])

    @property
    def rated_power_w(self) -> float:
        """Peak power on the max-torque curve (at the map's speed points)."""
        return float(np.max(self.speed_radps * self.max_torque_nm_vs_speed))

    def scaled(self, power_w: float) -> "Engine":
        """The map torque-scaled to a new rated power (ADVISOR ``fc_trq_scale``; module docstring)."""
        if not power_w > 0:
            raise ConfigError(f"engine {self.name}: scaled power {power_w} W must be > 0")
        s = power_w / self.rated_power_w
        return replace(
            self,
            name=f"{self.name}x{s:.4f}",
            torque_nm=self.torque_nm * s,
            fuel_rate_gps=self.fuel_rate_gps * s,
            max_torque_nm_vs_speed=self.max_torque_nm_vs_speed * s,
            closed_throttle_torque_nm_vs_speed=self.closed_throttle_torque_nm_vs_speed * s,
            inertia_kgm2=self.inertia_kgm2 * s,
            mass_kg=self.mass_kg * s,
        )

    def max_torque(self, speed_radps):
        return np.interp(speed_radps, self.speed_radps, self.max_torque_nm_vs_speed)

    def closed_throttle_torque(self, speed_radps):
        return np.interp(speed_radps, self.speed_radps, self.closed_throttle_torque_nm_vs_speed)

    def torque_from_throttle(self, throttle, speed_radps):
        """Brake torque for normalised throttle in [0, 1]: closed-throttle torque at 0, max at 1."""
        thr = np.clip(throttle, 0.0, 1.0)
        ct = self.closed_throttle_torque(speed_radps)
        return ct + thr * (self.max_torque(speed_radps) - ct)

    def throttle_for_torque(self, torque_nm, speed_radps):
        ct = self.closed_throttle_torque(speed_radps)
        return np.clip((torque_nm - ct) / (self.max_torque(speed_radps) - ct), 0.0, 1.0)

    def fuel_rate(self, speed_radps, torque_nm):
        """Fuel rate in g/s (section 2.2.2).

        Bilinear on the map for torques ≥ 0, speed clamped to the map, torque below the lowest
        mapped torque extrapolated linearly (a Willans line; FC_CI119's map starts at 120 N·m) and
        kept ≥ 0. Between zero torque and the closed-throttle torque the fuel falls linearly to
        zero: closed throttle is fuel cut-off.
        """
        speed = np.asarray(speed_radps, dtype=float)
        torque = np.asarray(torque_nm, dtype=float)
        positive = np.maximum(bilinear(self.speed_radps, self.torque_nm, self.fuel_rate_gps, speed, np.maximum(torque, 0.0), True), 0.0)
        ct = self.closed_throttle_torque(speed)
        idle_fraction = np.clip((torque - ct) / np.maximum(-ct, 1e-9), 0.0, 1.0)
        return np.where(torque >= 0, positive, positive * idle_fraction)

    def efficiency(self, speed_radps, torque_nm):
        fuel = self.fuel_rate(speed_radps, torque_nm)
        power = np.asarray(speed_radps) * np.asarray(torque_nm)
        return np.where(fuel > 0, power / np.maximum(fuel * self.fuel_lhv_j_per_g, 1e-12), 0.0)

    def optimal_line(self, n_speeds: int = 301, n_powers: int = 200) -> "OperatingLine":
        """For each power, the speed (on a fine grid) and torque of least fuel rate: the OOL."""
        speeds = np.linspace(self.min_speed_radps, self.max_speed_radps, n_speeds)
        p_max = float(np.max(speeds * self.max_torque(speeds)))
        powers = np.linspace(p_max / n_powers, p_max, n_powers)
        torque = powers[:, None] / speeds[None, :]
        feasible = torque <= self.max_torque(speeds)[None, :] + 1e-9
        fuel = np.where(feasible, self.fuel_rate(speeds[None, :], torque), np.inf)
        best = np.argmin(fuel, axis=1)
        w = speeds[best]
        return OperatingLine(powers, w, powers / w, fuel[np.arange(n_powers), best])


@dataclass(frozen=True)
class OperatingLine:
    """The engine's optimal operating line: least fuel rate for each power."""

    power_w: np.ndarray
    speed_radps: np.ndarray
    torque_nm: np.ndarray
    fuel_rate_gps: np.ndarray

    def speed_for_power(self, power_w):
        return np.interp(power_w, self.power_w, self.speed_radps)


# ----------------------------------------------------------------------------------- motor
@dataclass(frozen=True)
class MotorGenerator:
    """An electric machine with its inverter (section 2.2.3), four quadrants.

    ``speed_radps`` may cover only speeds ≥ 0 (ADVISOR motor maps): the map is then mirrored,
    η(ω, T) = η(−ω, −T). Torques follow the module's sign convention.
    """

    name: str
    speed_radps: np.ndarray
    torque_nm: np.ndarray
    efficiency_map: np.ndarray  # [speed, torque]
    max_torque_nm_vs_speed: np.ndarray  # motoring limit, > 0
    max_gen_torque_nm_vs_speed: np.ndarray  # generating limit, > 0 (magnitude)
    inertia_kgm2: float
    mass_kg: float
    time_constant_s: float = 0.05
    source: str = ""

    @classmethod
    def load(cls, name_or_path: str) -> "MotorGenerator":
        data, name = _read_json(name_or_path, "motor/generator", MACHINES)
        return cls.from_dict(data, name)

    @classmethod
    def from_dict(cls, data: dict, name: str = "machine") -> "MotorGenerator":
        where = f"motor/generator {name}"
        speed = _axis(data, "speed_radps", where)
        torque = _axis(data, "torque_nm", where)
        eff = _array(data, "efficiency", where, 2)
        _shape(eff, (len(speed), len(torque)), "efficiency", where)
        if (eff <= 0).any() or (eff > 1).any():
            raise ConfigError(f"{where}: [efficiency] must be in (0, 1]")
        tmax = np.abs(_array(data, "max_torque_nm_vs_speed", where))
        _shape(tmax, speed.shape, "max_torque_nm_vs_speed", where)
        if not (np.abs(speed) * tmax).max() > 0:
            raise ConfigError(f"{where}: [max_torque_nm_vs_speed] must be > 0 at some speed other than 0 (the machine's rated power is its peak)")
        if "max_gen_torque_nm_vs_speed" in data:
            tgen = np.abs(_array(data, "max_gen_torque_nm_vs_speed", where))
            _shape(tgen, speed.shape, "max_gen_torque_nm_vs_speed", where)
        else:
            tgen = tmax.copy()
        if str(data.get("name", name)).upper().startswith("GC_"):
            # ADVISOR generator maps use input torque (> 0 generating): flip to the shaft torque.
            torque = -torque[::-1]
            eff = eff[:, ::-1]
        return cls(
            name=str(data.get("name", name)),
            speed_radps=speed,
            torque_nm=torque,
            efficiency_map=eff,
            max_torque_nm_vs_speed=tmax,
            max_gen_torque_nm_vs_speed=tgen,
            inertia_kgm2=_scalar(data, "inertia_kgm2", where, 0.0, strict=False),
            mass_kg=_scalar(data, "mass_kg", where),
            source=json.dumps(data.get("source", {})),
        )

    @property
    def max_speed_radps(self) -> float:
        return float(np.max(np.abs(self.speed_radps)))

    @property
    def rated_power_w(self) -> float:
        """Peak motoring power on the max-torque curve."""
        return float(np.max(np.abs(self.speed_radps) * self.max_torque_nm_vs_speed))

    def scaled(self, power_w: float) -> "MotorGenerator":
        """Torque-scaled to a new rated power (ADVISOR ``mc_trq_scale``; module docstring)."""
        if not power_w > 0:
            raise ConfigError(f"motor/generator {self.name}: scaled power {power_w} W must be > 0")
        s = power_w / self.rated_power_w
        return replace(
            self,
            name=f"{self.name}x{s:.4f}",
            torque_nm=self.torque_nm * s,
            max_torque_nm_vs_speed=self.max_torque_nm_vs_speed * s,
            max_gen_torque_nm_vs_speed=self.max_gen_torque_nm_vs_speed * s,
            inertia_kgm2=self.inertia_kgm2 * s,
            mass_kg=self.mass_kg * s,
        )

    def speed_scaled(self, max_speed_radps: float) -> "MotorGenerator":
        """The map stretched along its speed axis to a new top speed (ADVISOR ``mc_spd_scale``).

        Speed axis and the torque curves' speed points scale by ``s = ω_new / ω_map``; the torque
        axis, the torque curves' values and the efficiency map stay, so the efficiency map moves
        with the speed axis and the power at each point scales by ``s``. Inertia and mass stay
        (they follow the torque capacity; apply :meth:`scaled` after this for a power rating).
        """
        if not (np.isfinite(max_speed_radps) and max_speed_radps > 0):
            raise ConfigError(f"motor/generator {self.name}: scaled top speed {max_speed_radps} rad/s must be finite and > 0")
        s = max_speed_radps / self.max_speed_radps
        return replace(self, name=f"{self.name}w{s:.4f}", speed_radps=self.speed_radps * s)

    def _curve(self, curve, speed_radps):
        return np.interp(np.abs(speed_radps) if self.speed_radps[0] >= 0 else speed_radps, self.speed_radps, curve)

    def torque_limits(self, speed_radps):
        """(min, max) shaft torque at a speed: motoring up to the motor curve, generating down to the generator curve."""
        motor = self._curve(self.max_torque_nm_vs_speed, speed_radps)
        gen = self._curve(self.max_gen_torque_nm_vs_speed, speed_radps)
        forward = np.asarray(speed_radps) >= 0
        return np.where(forward, -gen, -motor), np.where(forward, motor, gen)

    def efficiency(self, speed_radps, torque_nm):
        speed = np.asarray(speed_radps, dtype=float)
        torque = np.asarray(torque_nm, dtype=float)
        if self.speed_radps[0] >= 0:
            flip = speed < 0
            speed, torque = np.where(flip, -speed, speed), np.where(flip, -torque, torque)
        return bilinear(self.speed_radps, self.torque_nm, self.efficiency_map, speed, torque)

    def electrical_power(self, speed_radps, torque_nm):
        """Eq. (2.10): P = T·ω·η^k, k = −1 motoring (T·ω > 0), +1 generating. W, > 0 drawn."""
        return _electrical_power(self.speed_radps, self.torque_nm, self.efficiency_map, speed_radps, torque_nm, self.speed_radps[0] >= 0)


# ----------------------------------------------------------------------------------- battery
@dataclass(frozen=True)
class Battery:
    """Rint battery (section 2.2.4): ``strings`` parallel strings of ``modules`` modules in series.

    Pack values: V_oc × modules, R × modules / strings, capacity × strings (ADVISOR's
    ``ess_module_num`` and ``ess_cap_scale``), all at one temperature (the thesis's constant-
    temperature assumption).
    """

    name: str
    soc: np.ndarray
    voc_v: np.ndarray  # pack
    r_dis_ohm: np.ndarray  # pack
    r_chg_ohm: np.ndarray  # pack
    capacity_ah: float
    min_voltage_v: float  # pack
    max_voltage_v: float  # pack
    modules: int
    strings: int
    module_mass_kg: float
    temperature_c: float
    source: str = ""

    @classmethod
    def load(cls, name_or_path: str, modules: int, strings: int = 1, temperature_c: float = 25.0) -> "Battery":
        data, name = _read_json(name_or_path, "battery", BATTERIES)
        return cls.from_dict(data, modules, strings, temperature_c, name)

    @classmethod
    def from_dict(
        cls, data: dict, modules: int, strings: int = 1, temperature_c: float = 25.0, name: str = "battery"
    ) -> "Battery":
        where = f"battery {name}"
        for label, value in (("modules", modules), ("strings", strings)):
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"{where}: {label} {value!r}: must be an integer >= 1")
        soc = _axis(data, "soc", where)
        if soc[0] < 0 or soc[-1] > 1:
            raise ConfigError(f"{where}: [soc] axis must lie within [0, 1]")
        temps = _axis(data, "temperature_c", where) if len(data.get("temperature_c", [])) > 1 else _array(data, "temperature_c", where)
        tables = {}
        for key in ("voc_v_per_module", "r_dis_ohm_per_module", "r_chg_ohm_per_module"):
            a = _array(data, key, where, 2)
            _shape(a, (len(temps), len(soc)), key, where)
            if (a <= 0).any():
                raise ConfigError(f"{where}: [{key}] must be > 0")
            tables[key] = np.array([np.interp(temperature_c, temps, a[:, j]) for j in range(len(soc))])
        cap = _array(data, "capacity_ah_vs_temperature", where)
        _shape(cap, temps.shape, "capacity_ah_vs_temperature", where)
        if (cap <= 0).any():
            raise ConfigError(f"{where}: [capacity_ah_vs_temperature] must be > 0")
        return cls(
            name=str(data.get("name", name)),
            soc=soc,
            voc_v=tables["voc_v_per_module"] * modules,
            r_dis_ohm=tables["r_dis_ohm_per_module"] * modules / strings,
            r_chg_ohm=tables["r_chg_ohm_per_module"] * modules / strings,
            capacity_ah=float(np.interp(temperature_c, temps, cap)) * strings,
            min_voltage_v=_scalar(data, "min_voltage_v_per_module", where) * modules,
            max_voltage_v=_scalar(data, "max_voltage_v_per_module", where) * modules,
            modules=modules,
            strings=strings,
            module_mass_kg=_scalar(data, "module_mass_kg", where),
            temperature_c=temperature_c,
            source=json.dumps(data.get("source", {})),
        )

    @property
    def capacity_c(self) -> float:
        """Q_max in coulombs."""
        return self.capacity_ah * 3600.0

    @property
    def mass_kg(self) -> float:
        return self.module_mass_kg * self.modules * self.strings

    def voc(self, soc):
        return np.interp(soc, self.soc, self.voc_v)

    def resistance(self, soc, power_w):
        return np.where(np.asarray(power_w) >= 0, np.interp(soc, self.soc, self.r_dis_ohm), np.interp(soc, self.soc, self.r_chg_ohm))

    def current(self, soc, power_w):
        """Battery current (A, > 0 discharging) for output power P: the root of P = V_oc·I − I²·R
        (Eq. 2.13) that tends to P/V_oc as R → 0, I = (V_oc − sqrt(V_oc² − 4·P·R)) / (2·R).
        Beyond the matched-load power V_oc²/(4R) there is no real root; the current is capped there.
        """
        voc = self.voc(soc)
        r = self.resistance(soc, power_w)
        disc = np.maximum(voc**2 - 4.0 * np.asarray(power_w) * r, 0.0)
        return (voc - np.sqrt(disc)) / (2.0 * r)

    def soc_rate(self, soc, power_w):
        """Eq. (2.12): dSOC/dt = −I / Q_max (1/s)."""
        return -self.current(soc, power_w) / self.capacity_c

    def power_limits(self, soc):
        """(min, max) battery output power in W at a SOC: terminal voltage within [V_min, V_max]
        and below the matched-load maximum V_oc²/(4R)."""
        voc = self.voc(soc)
        r_dis = np.interp(soc, self.soc, self.r_dis_ohm)
        r_chg = np.interp(soc, self.soc, self.r_chg_ohm)
        i_max = np.minimum((voc - self.min_voltage_v) / r_dis, voc / (2 * r_dis))
        p_max = voc * i_max - i_max**2 * r_dis
        i_min = -(self.max_voltage_v - voc) / r_chg
        p_min = voc * i_min - i_min**2 * r_chg
        return np.minimum(p_min, 0.0), np.maximum(p_max, 0.0)

    def internal_loss(self, soc, power_w):
        i = self.current(soc, power_w)
        return i**2 * self.resistance(soc, power_w)
