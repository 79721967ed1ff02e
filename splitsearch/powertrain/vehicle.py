"""Vehicle configs (``configs/*.toml``) validated into typed objects, and the assembled powertrain.

A vehicle file names its component maps (shipped names or JSON paths) and sizes; the design may
be given in the file (``[design] code = ...``) or chosen by code at run time, so the same vehicle
runs with any design. Errors name the field, the value and what is allowed:
``configs/x.toml: [vehicle.mass_kg] -5: must be > 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Literal, Optional

import numpy as np
from pydantic import Field, StrictBool, StrictInt, model_validator

from splitsearch.powertrain.components import Battery, Engine, MotorGenerator
from splitsearch.config import GEAR_RATIO_RULE, Grid, Number, Strict, gear_ratio_ok, load_model, ratios_for
from splitsearch.design.codes import Design
from splitsearch.errors import ConfigError, DesignCodeError, SingularDesignError
from splitsearch.units import RADPS_PER_RPM
from splitsearch.design.model import D_at, ModeMatrices, UniversalModel, mechanical_points
from splitsearch.design.rank import check_design


class VehicleSection(Strict):
    name: str = "vehicle"
    mass_kg: Number = Field(gt=0, description="test mass; see mass_includes_components")
    mass_includes_components: StrictBool = Field(True, description="false: add the MG and battery masses (Table 4.1's mass excludes them)")
    drag_coefficient: Number = Field(gt=0, lt=3)
    frontal_area_m2: Number = Field(gt=0, lt=50)
    rolling_resistance_coefficient: Number = Field(ge=0, lt=0.5)
    wheel_radius_m: Number = Field(gt=0, lt=3)
    final_drive_ratio: Number = Field(gt=0, lt=50)
    wheel_inertia_kgm2: Number = Field(0.0, ge=0)
    air_density_kgpm3: Number = Field(1.2, gt=0, lt=5)
    gravity_mps2: Number = Field(9.81, gt=0, lt=30)
    accessory_power_w: Number = Field(0.0, ge=0)
    max_brake_force_n: Optional[Number] = Field(None, gt=0, description="friction brakes; default 1 g")


POWER_KW_MAX = 10000.0  # a component rating in kW: far beyond any vehicle's (1e300 used to end in overflow warnings and a traceback)
SPEED_RPM_MAX = 100000.0  # a shaft speed limit in rpm: far beyond any engine's or machine's


class EngineSection(Strict):
    map: str
    rated_power_kw: Optional[Number] = Field(None, gt=0, le=POWER_KW_MAX, description="torque-scale the map to this power")
    idle_speed_rpm: Optional[Number] = Field(None, gt=0, le=SPEED_RPM_MAX, description="lowest fuelled speed; default map minimum")
    max_speed_rpm: Optional[Number] = Field(None, gt=0, le=SPEED_RPM_MAX, description="default map maximum")


class MachineSection(Strict):
    map: str
    rated_power_kw: Optional[Number] = Field(None, gt=0, le=POWER_KW_MAX, description="torque-scale the map to this power")
    max_speed_rpm: Optional[Number] = Field(None, gt=0, le=SPEED_RPM_MAX, description="speed limit; default: the (scaled) map's top speed")
    scaled_max_speed_rpm: Optional[Number] = Field(
        None, gt=0, le=SPEED_RPM_MAX, description="stretch the map's speed axis to this top speed (ADVISOR mc_spd_scale), before rated_power_kw's torque scaling"
    )
    time_constant_s: Number = Field(0.05, gt=0, lt=5, description="first-order torque lag (simulation)")


class BatterySection(Strict):
    map: str
    modules: StrictInt = Field(ge=1, description="modules in series")
    strings: StrictInt = Field(1, ge=1, description="parallel strings")
    temperature_c: Number = Field(25.0, ge=-40, le=80)
    soc_min: Number = Field(0.4, ge=0, le=1)
    soc_max: Number = Field(0.8, ge=0, le=1)
    soc_initial: Number = Field(0.6, ge=0, le=1)

    @model_validator(mode="after")
    def _window(self):
        if not self.soc_min < self.soc_max:
            raise ValueError(f"soc_min {self.soc_min} must be < soc_max {self.soc_max}")
        if not self.soc_min <= self.soc_initial <= self.soc_max:
            raise ValueError(f"soc_initial {self.soc_initial} must lie in [soc_min, soc_max]")
        return self


class DesignSection(Strict):
    code: Optional[str] = Field(None, description="design code; omit to choose the design at run time")
    mode2: Optional[str] = Field(None, description="second-mode code of a dual-mode design")
    gear_ratios: list[Number] = Field(default_factory=lambda: [2.0, 2.0], min_length=1,
                                     description="K = R/S per PG; a design with more PGs than entries uses the last entry for the rest")

    @model_validator(mode="after")
    def _ratios(self):
        if not all(gear_ratio_ok(k) for k in self.gear_ratios):
            raise ValueError(f"gear_ratios {self.gear_ratios}: every K must be {GEAR_RATIO_RULE}")
        return self


class ControllerSection(Strict):
    type: Literal["rule-based", "ecms", "sdp"] = Field("rule-based", description="system controller (simulate --controller overrides)")
    ev_power_kw: Number = Field(12.0, ge=0, description="P_ev of Table 2.1: electric drive below it")
    ev_off_power_fraction: Number = Field(0.5, gt=0, le=1, description="hysteresis: a running engine stops below this fraction of P_ev")
    ev_speed_limit_mps: Number = Field(12.5, ge=0, description="engine on above this speed")
    braking_engine: Literal["off", "idle"] = Field(
        "off", description="Table 2.1 engine power 0 when braking: 'off' stops it, 'idle' keeps it idling above ev_speed_limit_mps"
    )
    engine_max_power_kw: Number = Field(40.0, gt=0, description="P_emax of Table 2.1")
    engine_min_power_kw: Number = Field(4.0, ge=0, description="least power once the engine runs")
    soc_target: Number = Field(0.6, ge=0, le=1)
    engine_on_below_soc: Number = Field(0.5, ge=0, le=1, description="charging demand switches the engine on")
    charge_power_kw: Number = Field(8.0, ge=0, description="P_ch at soc_min; falls linearly to 0 at soc_target")
    min_on_off_time_s: Number = Field(3.0, ge=0)
    engine_speed_bandwidth_radps: Number = Field(4.0, gt=0, description="engine-speed PI (Eq. 6.4) bandwidth")
    shift_speed_tolerance_radps: Number = Field(10.0, gt=0, description="synchronous-shift tolerance")
    shift_up_speed_mps: Number = Field(10.0, ge=0, description="dual-mode: seek the shift to mode 2 above this speed")
    shift_down_speed_mps: Number = Field(8.0, ge=0, description="dual-mode: seek the shift back to mode 1 below this speed")


class DriverSection(Strict):
    kp: Number = Field(2.0, ge=0, description="PI gain on the normalised speed error")
    ki: Number = Field(0.5, ge=0)
    speed_norm_mps: Number = Field(1.0, gt=0, description="speed error that gives full pedal from kp")
    max_accel_mps2: Number = Field(4.0, gt=0, description="acceleration at full pedal (normalisation)")
    feedforward: StrictBool = Field(True, description="add the cycle's acceleration and road load to the pedal")


class SimulationSection(Strict):
    step_s: Number = Field(0.05, ge=0.001, le=1.0, description="fixed integration step (resolve the MG torque lag; at least 1 ms)")


class DPGridSection(Strict):
    """Grids of the deterministic DP (Table 5.2 by default)."""

    engine_speed_rpm: Grid = Field(default_factory=lambda: Grid(start=1000, stop=3000, step=50))
    soc: Grid = Field(default_factory=lambda: Grid(start=0.4, stop=0.7, step=0.003))
    throttle: Grid = Field(default_factory=lambda: Grid(start=0.0, stop=1.0, step=0.025))
    mg1_torque_nm: Grid = Field(default_factory=lambda: Grid(start=-300, stop=300, step=15))
    engine_off: StrictBool = Field(True, description="engine off as a state (ω_e = 0, no fuel)")
    mg1_control: Literal["next_speed", "torque_grid"] = Field(
        "next_speed",
        description="engine on: the next grid engine speed as the decision, MG1's torque solved to land on it (default), or MG1's "
                    "torque from its grid (Table 5.2, the thesis's control)",
    )
    engine_accel_limit_rpm_per_s: Number = Field(3000.0, gt=0, description="|dω_e/dt| bound of Eq. (5.12)")
    soc_final: Optional[Number] = Field(None, ge=0, le=1, description="SOC_f of Eq. (5.11); default: the initial SOC")
    soc_weight: Number = Field(1e6, ge=0, description="α of Eq. (5.11), g per unit SOC²")
    mode_rule: Literal["optimal", "thesis"] = Field(
        "optimal", description="dual mode: the mode as a DP decision (synchronous shifts), or the thesis's rule from speed and power"
    )
    mode_rule_speed_mps: Number = Field(10.0, ge=0, description="thesis rule: mode 2 at or above this speed ...")
    mode_rule_power_kw: Number = Field(60.0, ge=0, description="... unless the wheel power demand exceeds this")


class SDPSection(Strict):
    """Stochastic DP controller (section 6.2). Defaults: the thesis's spirit (README: Real-time controllers)."""

    training_cycles: list[str] = Field(default_factory=lambda: ["WVUCITY", "WVUSUB", "WVUINTER", "UDDSHDV"], min_length=1,
                                       description="cycles the Markov chain of P_d is estimated from (Eq. 6.5)")
    speed_mps: Grid = Field(default_factory=lambda: Grid(start=0.0, stop=32.0, step=2.0), description="vehicle-speed states")
    power_demand_kw: Optional[Grid] = Field(None, description="P_d states; default: power_demand_points over the training demand's range")
    power_demand_points: StrictInt = Field(31, ge=3, le=200)
    soc_step: Number = Field(0.01, gt=0, le=0.1, description="SOC states from [battery] soc_min to soc_max")
    engine_power_points: StrictInt = Field(42, ge=4, le=400, description="controls: engine off, idling, and this many − 2 powers up to the rated power")
    soc_target: Optional[Number] = Field(None, ge=0, le=1, description="SOC_d of Eq. (6.6); default [battery] soc_initial")
    soc_weight: Number = Field(1000.0, ge=0, description="α of Eq. (6.6), g per unit SOC² per step")
    discount: Number = Field(0.99, gt=0, lt=1, description="γ of Eq. (6.6)")
    penalty_g: Number = Field(1000.0, gt=0, description="cost of a control that violates Eq. (6.7) or the battery window")
    tolerance_g: Number = Field(1e-3, gt=0, description="policy evaluation converged when no cost changes by more than this")
    max_iterations: StrictInt = Field(50, ge=1, description="policy-improvement iterations at most")
    smoothing_cells: Number = Field(1.5, gt=0, description="width (grid cells) of the smoothing of unvisited Markov rows")
    step_s: Number = Field(1.0, gt=0, le=5, description="time step of the Markov chain and the SDP model")


class ECMSSection(Strict):
    """ECMS controller (section 6.3, Eqs. 6.10-6.13)."""

    equivalence_factor: Number = Field(1.0, gt=0, description="s: multiplies the average conversion factor FC/η_trans (1 = the thesis's average factor)")
    fuel_factor_g_per_kwh: Optional[Number] = Field(None, gt=0, description="FC of Eq. (6.11); default: mean BSFC of the optimal line from 20 % to 100 % of rated power")
    battery_efficiency: Number = Field(0.95, gt=0, le=1, description="η_batt of Eq. (6.11)")
    inverter_efficiency: Number = Field(1.0, gt=0, le=1, description="η_i (1: the ADVISOR MG maps include the inverter)")
    mg_efficiency: Number = Field(0.9, gt=0, le=1, description="η_MG of Eq. (6.11)")
    soc_target: Optional[Number] = Field(None, ge=0, le=1, description="centre of f(SOC) (Fig. 6.8); default [battery] soc_initial")
    speed_mps: Grid = Field(default_factory=lambda: Grid(start=0.0, stop=40.0, step=1.0))
    power_demand_points: StrictInt = Field(61, ge=3, le=400, description="P_d axis from −(MG2 rated) to engine + MG2 rated power")
    soc_points: StrictInt = Field(21, ge=3, le=400, description="SOC axis over [battery] soc_min..soc_max")
    engine_power_points: StrictInt = Field(82, ge=4, le=1000, description="candidates: engine off, idling, and this many − 2 powers up to rated")
    tune_tolerance: Number = Field(0.003, gt=0, description="bisection stops when |SOC_end − SOC_start| is below this")
    tune_max_iterations: StrictInt = Field(10, ge=1, description="bisection steps after the two bracket ends")
    tune_bracket: list[Number] = Field(default_factory=lambda: [0.5, 2.0], min_length=2, max_length=2,
                                      description="equivalence factors the bisection starts between")


class VehicleConfig(Strict):
    vehicle: VehicleSection
    engine: EngineSection
    mg1: MachineSection
    mg2: MachineSection
    battery: BatterySection
    design: DesignSection = DesignSection()
    controller: ControllerSection = ControllerSection()
    driver: DriverSection = DriverSection()
    simulation: SimulationSection = SimulationSection()
    ddp: DPGridSection = DPGridSection()
    sdp: SDPSection = SDPSection()
    ecms: ECMSSection = ECMSSection()


def load_vehicle_config(path: Path) -> VehicleConfig:
    """A vehicle file; a component map given as a relative ``.json`` path is taken from the vehicle
    file's folder (or else, for older files, from the working folder)."""
    path = Path(path)
    config = load_model(path, VehicleConfig)
    updates = {}
    for key in ("engine", "mg1", "mg2", "battery"):
        section = getattr(config, key)
        beside = path.parent / section.map
        if section.map.lower().endswith(".json") and not Path(section.map).is_absolute() and beside.is_file():
            updates[key] = section.model_copy(update={"map": str(beside)})
    return config.model_copy(update=updates) if updates else config


@dataclass
class Powertrain:
    """A vehicle with its components and one design (two-DOF, any Table 3.1-style code)."""

    config: VehicleConfig
    design: Design
    gear_ratios: tuple[float, ...]
    engine: Engine
    mg1: MotorGenerator
    mg2: MotorGenerator
    battery: Battery
    mode2: Optional[Design] = None
    name: str = ""
    limits: dict = field(default_factory=dict)

    @cached_property
    def vehicle(self) -> VehicleSection:
        return self.config.vehicle

    @cached_property
    def mass_kg(self) -> float:
        m = self.vehicle.mass_kg
        if not self.vehicle.mass_includes_components:
            m += self.mg1.mass_kg + self.mg2.mass_kg + self.battery.mass_kg
        return m

    @cached_property
    def output_inertia_kgm2(self) -> float:
        """Vehicle inertia at the output node, m R_tire² / K² (Eq. 3.17), plus the wheels'."""
        v = self.vehicle
        return (self.mass_kg * v.wheel_radius_m**2 + v.wheel_inertia_kgm2) / v.final_drive_ratio**2

    @cached_property
    def inertias(self) -> np.ndarray:
        """Diagonal of J (Eq. 3.17): engine, output, MG1, MG2 (kg·m²); a zero map inertia gets a small floor."""
        floor = 1e-3
        return np.array(
            [
                max(self.engine.inertia_kgm2, floor),
                self.output_inertia_kgm2,
                max(self.mg1.inertia_kgm2, floor),
                max(self.mg2.inertia_kgm2, floor),
            ]
        )

    @cached_property
    def models(self) -> tuple[UniversalModel, ...]:
        return tuple(UniversalModel(d) for d in ([self.design] + ([self.mode2] if self.mode2 else [])))

    @cached_property
    def modes(self) -> tuple[ModeMatrices, ...]:
        """Each mode's numbers by the numeric route (:meth:`ModeMatrices.build`; the DP and the screening)."""
        return tuple(ModeMatrices.build(d, self.inertias, self.gear_ratios) for d in self.designs)

    @cached_property
    def symbolic_modes(self) -> tuple[ModeMatrices, ...]:
        """Each mode's numbers by the symbolic route (:meth:`ModeMatrices.from_model`; the simulation)."""
        return tuple(ModeMatrices.from_model(m, self.inertias, self.gear_ratios) for m in self.models)

    @property
    def designs(self) -> tuple[Design, ...]:
        return (self.design,) + ((self.mode2,) if self.mode2 is not None else ())

    @cached_property
    def joining_row(self) -> int | None:
        """Dual mode: the shaft row (2: MG1, 3: MG2) that mode 2 joins a formerly grounded node to
        (a synchronous shift, section 4.3); None for a single-mode design."""
        if self.mode2 is None:
            return None
        d1, d2 = self.design.D_kinematic(), self.mode2.D_kinematic()
        diff = [(i, j) for i in range(d1.rows) for j in range(d1.cols) if d1[i, j] != d2[i, j]]
        rows = sorted({i for i, _ in diff})
        if len(rows) != 1 or rows[0] < 2:
            raise ConfigError(
                f"mode2 {self.mode2.code!r} must differ from {self.design.code!r} by one node joined to an MG shaft "
                "(a synchronous shift, section 4.3)"
            )
        return rows[0]

    @property
    def join_mg(self) -> int | None:
        """Dual mode: the MG (0: MG1, 1: MG2) whose shaft the shift clutch joins."""
        return None if self.joining_row is None else self.joining_row - 2

    def speed_mps(self, output_speed_radps):
        """Vehicle speed from the output node's speed: ω_out R_tire / K (floats stay floats)."""
        return _numeric(output_speed_radps) * self.vehicle.wheel_radius_m / self.vehicle.final_drive_ratio

    def output_speed_radps(self, speed_mps):
        """The output node's speed (before the final drive) from the vehicle speed: v K / R_tire."""
        return _numeric(speed_mps) * self.vehicle.final_drive_ratio / self.vehicle.wheel_radius_m

    def output_torque_nm(self, wheel_force_n):
        """A force at the wheels as a torque at the output node (before the final drive): F R_tire / K."""
        return _numeric(wheel_force_n) * self.vehicle.wheel_radius_m / self.vehicle.final_drive_ratio

    def road_load_torque_nm(self, speed_mps):
        """The road load (:meth:`road_load_force_n`) as a torque at the output node."""
        return self.output_torque_nm(self.road_load_force_n(speed_mps))

    def road_load_force_n(self, speed_mps):
        """Rolling resistance plus aerodynamic drag on a flat road (Eq. 2.19 bracket, divided by R_tire)."""
        v = np.asarray(speed_mps, dtype=float)
        veh = self.vehicle
        rolling = self.mass_kg * veh.gravity_mps2 * veh.rolling_resistance_coefficient * np.clip(v / 0.05, 0.0, 1.0)
        return rolling + 0.5 * veh.air_density_kgpm3 * veh.frontal_area_m2 * veh.drag_coefficient * v * np.abs(v)

    @property
    def engine_idle_speed_radps(self) -> float:
        rpm = self.config.engine.idle_speed_rpm
        return rpm * RADPS_PER_RPM if rpm else self.engine.min_speed_radps

    @property
    def engine_max_speed_radps(self) -> float:
        rpm = self.config.engine.max_speed_rpm
        return rpm * RADPS_PER_RPM if rpm else self.engine.max_speed_radps

    def mg_max_speed_radps(self, which: int) -> float:
        section = self.config.mg1 if which == 1 else self.config.mg2
        machine = self.mg1 if which == 1 else self.mg2
        return section.max_speed_rpm * RADPS_PER_RPM if section.max_speed_rpm else machine.max_speed_radps

    def describe(self) -> dict:
        mp = mechanical_points(self.design, list(self.gear_ratios))
        return {
            "vehicle": self.vehicle.name,
            "design": self.design.code,
            "mode2": self.mode2.code if self.mode2 else None,
            "gear_ratios_K": list(self.gear_ratios),
            "mass_kg": round(self.mass_kg, 1),
            "engine": f"{self.engine.name} ({self.engine.rated_power_w / 1e3:.1f} kW)",
            "mg1": f"{self.mg1.name} ({self.mg1.rated_power_w / 1e3:.1f} kW)",
            "mg2": f"{self.mg2.name} ({self.mg2.rated_power_w / 1e3:.1f} kW)",
            "battery": f"{self.battery.name} {self.battery.modules}s{self.battery.strings}p "
            f"({self.battery.voc(0.5):.0f} V, {self.battery.capacity_ah:.1f} Ah)",
            "mechanical_points": [None if v is None else float(v) for v in (mp.mg1, mp.mg2)],
        }


def _numeric(x):
    """Numbers and arrays as they are (the scalar path stays cheap), sequences as arrays."""
    return x if isinstance(x, (float, int, np.ndarray, np.generic)) else np.asarray(x, dtype=float)


def build_machine(section: MachineSection) -> MotorGenerator:
    """A motor/generator from its vehicle-file section: the map, speed-scaled to
    ``scaled_max_speed_rpm`` and then torque-scaled to ``rated_power_kw`` where given."""
    machine = MotorGenerator.load(section.map)
    if section.scaled_max_speed_rpm:
        machine = machine.speed_scaled(section.scaled_max_speed_rpm * RADPS_PER_RPM)
    if section.rated_power_kw:
        machine = machine.scaled(section.rated_power_kw * 1e3)
    return replace(machine, time_constant_s=section.time_constant_s)


def _check_regular_at(design: Design, ratios: list[float], singular_when: str) -> None:
    """Eqs. (4.8)-(4.9) need D_EV and D_MG regular at the vehicle's gear ratios, not only for generic
    ones (section 4.1): raise :class:`SingularDesignError` naming the block and the ratios."""
    D = D_at(design, ratios)
    for name, block in (("D_EV (engine, output rows)", D[0:2]), ("D_MG (MG1, MG2 rows)", D[2:4])):
        if abs(np.linalg.det(block)) <= 1e-9 * max(1.0, float(np.abs(block).max()) ** 2):
            when = f" (singular when {singular_when})" if singular_when else ""
            raise SingularDesignError(
                f"design {design.code!r} is singular at [design.gear_ratios] {list(ratios)}: {name} has no inverse{when}; "
                "choose other gear ratios or another design"
            )


def build_powertrain(
    config: VehicleConfig,
    design: str | None = None,
    mode2: str | None = None,
    gear_ratios: list[float] | None = None,
) -> Powertrain:
    """Assemble components and a design (the argument wins over the config's ``[design]``)."""
    code = design or config.design.code
    if not code:
        raise ConfigError("no design: give --design CODE or set [design] code in the vehicle file")
    d = Design.parse(code)
    second = mode2 if mode2 is not None else (config.design.mode2 if design is None else None)
    d2 = Design.parse(second) if second else None
    ratios = ratios_for(gear_ratios or config.design.gear_ratios, max(d.n_pgs, d2.n_pgs if d2 else 0))  # the last K repeated, as the screens
    for item in [d] + ([d2] if d2 else []):
        verdict = check_design(item)
        if not verdict["passed"]:
            raise DesignCodeError(f"design {item.code!r} fails the rank check: {verdict['reason']}")
        _check_regular_at(item, ratios[: item.n_pgs], verdict["singular_when"])
    engine = Engine.load(config.engine.map)
    if config.engine.rated_power_kw:
        engine = engine.scaled(config.engine.rated_power_kw * 1e3)
    machines = [build_machine(section) for section in (config.mg1, config.mg2)]
    b = config.battery
    battery = Battery.load(b.map, b.modules, b.strings, b.temperature_c)
    return Powertrain(config, d, tuple(ratios[: d.n_pgs] if d2 is None else ratios), engine, machines[0], machines[1], battery, d2, config.vehicle.name)
