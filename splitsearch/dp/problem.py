"""The DP problem (thesis section 5.1): a design (one or two modes), a vehicle and a cycle
prepared as numbers — the grids of Table 5.2, each mode's step model, the cycle's speeds at the
step boundaries, the shift clutch and the thesis's mode rule."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from splitsearch.dp.kernel import battery_columns
from splitsearch.errors import ConfigError
from splitsearch.powertrain.step import StepModel
from splitsearch.units import RADPS_PER_RPM


@dataclass(frozen=True)
class Grids:
    engine_speed_radps: np.ndarray
    soc: np.ndarray
    throttle: np.ndarray
    mg1_torque_nm: np.ndarray
    engine_off: bool
    engine_accel_limit_radps2: float
    mg1_control: str = "next_speed"  # MG1 torque solved to land on each grid engine speed; or "torque_grid" (Table 5.2)

    @classmethod
    def from_config(cls, section) -> "Grids":
        grids = cls(
            engine_speed_radps=section.engine_speed_rpm.values() * RADPS_PER_RPM,
            soc=section.soc.values(),
            throttle=section.throttle.values(),
            mg1_torque_nm=section.mg1_torque_nm.values(),
            engine_off=section.engine_off,
            engine_accel_limit_radps2=section.engine_accel_limit_rpm_per_s * RADPS_PER_RPM,
            mg1_control=section.mg1_control,
        )
        for name in ("engine_speed_radps", "soc", "throttle", "mg1_torque_nm"):
            if len(getattr(grids, name)) < 2:
                raise ConfigError(f"[ddp.{name}] needs at least 2 grid points")
        return grids

    @property
    def n_on(self) -> int:
        return len(self.engine_speed_radps)

    @property
    def n_states(self) -> int:
        """Engine-speed states: the on grid, plus one off state (index n_on) when enabled."""
        return self.n_on + (1 if self.engine_off else 0)



@dataclass(frozen=True)
class DPProblem:
    """A design (one or two modes), a vehicle and a cycle prepared for the DP (numbers only)."""

    powertrain: object
    speeds_mps: np.ndarray  # cycle speed at each step boundary (N + 1)
    dt_s: float
    grids: Grids
    modes: tuple  # ModeMatrices per mode (numeric route)
    join_mg: int | None = None  # dual mode: the MG (0, 1) whose shaft the clutch joins
    shift_tolerance_radps: float = 10.0
    rule_modes: np.ndarray | None = None  # thesis rule: the prescribed mode (0/1) at each step boundary

    @cached_property
    def battery_cols(self) -> np.ndarray:
        """(5, n_soc) battery numbers at the SOC grid (:func:`splitsearch.dp.kernel.battery_columns`)."""
        return battery_columns(self.powertrain.battery, self.grids.soc)

    @cached_property
    def mg1_order(self) -> np.ndarray:
        """MG1 grid indices, smallest torque magnitude first, so that ties (e.g. at standstill, where
        every torque costs nothing) go to the smallest torque."""
        return np.argsort(np.abs(self.grids.mg1_torque_nm), kind="stable")

    @cached_property
    def grid_engine_torque_nm(self) -> np.ndarray:
        """(engine-speed state, throttle): engine torque at every on-grid speed and throttle."""
        g = self.grids
        return self.powertrain.engine.torque_from_throttle(g.throttle[None, :], g.engine_speed_radps[:, None])

    @cached_property
    def landing_fuel_gps(self) -> np.ndarray:
        """(engine-speed state, throttle, next engine-speed state): the fuel rate of an on -> on step
        that lands on a grid speed (``mg1_control = next_speed``), at the mid-step engine speed. It does
        not depend on the step, so it is evaluated once per problem."""
        w = self.grids.engine_speed_radps
        mid = 0.5 * (w[:, None, None] + w[None, None, :])
        return self.powertrain.engine.fuel_rate(mid, self.grid_engine_torque_nm[:, :, None])

    @property
    def dt_per_capacity(self) -> float:
        """Δt / Q_max: SOC change per ampere over a step (Eq. 2.12)."""
        return self.dt_s / self.powertrain.battery.capacity_c

    @classmethod
    def build(cls, powertrain, cycle, grids: Grids, dt_s: float = 1.0, shift_tolerance_radps: float | None = None) -> "DPProblem":
        if cycle.duration_s < 2 * dt_s:
            raise ConfigError(f"cycle {cycle.name}: {cycle.duration_s:g} s is shorter than two DP steps of {dt_s:g} s")
        n = int(np.floor(cycle.duration_s / dt_s + 1e-9))
        times = cycle.time_s[0] + dt_s * np.arange(n + 1)
        modes = powertrain.modes
        for mode in modes:
            if grids.mg1_control == "next_speed" and not StepModel(powertrain, mode).solvable(2, 3):
                raise ConfigError(f"[ddp.mg1_control] next_speed: in {mode.design.code!r} MG1 cannot set the engine speed independently of MG2; use torque_grid")
        join = powertrain.join_mg
        tol = shift_tolerance_radps if shift_tolerance_radps is not None else powertrain.config.controller.shift_speed_tolerance_radps
        speeds = cycle.speed_at(times)
        rule = None
        section = powertrain.config.ddp
        if join is not None and section.mode_rule == "thesis":
            rule = thesis_mode_rule(powertrain, speeds, dt_s, section.mode_rule_speed_mps, section.mode_rule_power_kw * 1e3)
        return cls(powertrain, speeds, dt_s, grids, tuple(modes), join, tol, rule)

    @cached_property
    def steps(self) -> tuple[StepModel, ...]:
        """The step model of each mode."""
        return tuple(StepModel(self.powertrain, m) for m in self.modes)

    @property
    def n_steps(self) -> int:
        return len(self.speeds_mps) - 1

    @property
    def n_modes(self) -> int:
        return len(self.modes)


def thesis_mode_rule(powertrain, speeds_mps, dt_s, speed_mps, power_w) -> np.ndarray:
    """Section 5.1.2: the mode from vehicle speed and power demand — mode 2 (index 1) at or above
    ``speed_mps`` unless the wheel power demand of the coming step exceeds ``power_w``. Under this
    rule the models are switched as the thesis does (section 2.3.2), without a synchronism check."""
    v = np.asarray(speeds_mps, dtype=float)
    v_next = np.r_[v[1:], v[-1]]
    v_mid = 0.5 * (v + v_next)
    demand = (powertrain.mass_kg * (v_next - v) / dt_s + powertrain.road_load_force_n(v_mid)) * v_mid
    return ((v >= speed_mps) & (demand <= power_w)).astype(int)
