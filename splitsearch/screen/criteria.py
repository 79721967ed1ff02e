"""Screening criteria (``configs/screening.toml``), validated; defaults are the thesis's values."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Literal, Optional

from pydantic import Field, model_validator

from splitsearch.config import GEAR_RATIO_RULE, Grid, Strict, gear_ratio_ok, load_model, ratios_for
from splitsearch.errors import ConfigError
from splitsearch.units import MPS_PER_MPH


class Range(Strict):
    low: float
    high: float

    @model_validator(mode="after")
    def _ordered(self):
        if not self.low <= self.high:
            raise ValueError(f"empty range: low {self.low} > high {self.high}")
        return self


class DrivabilityCriteria(Strict):
    """Section 4.2 and Fig. 4.6: launch 0 -> final speed in ``duration_s`` at constant wheel power."""

    power_kw: float = Field(100.0, gt=0, description="constant wheel power of the launch")
    final_speed_mph: float = Field(50.0, gt=0)
    duration_s: float = Field(15.0, gt=0, description="the launch must reach final_speed_mph by then")
    start_speed_mps: float = Field(
        0.0, ge=0, description="0: constant power from rest (Fig. 4.6); > 0: constant force P/v_start below this speed (a gentler start)"
    )
    step_s: float = Field(0.5, gt=0, description="sample time along the launch")
    engine_speed_rpm: Grid = Grid(start=1000, stop=3000, step=50)
    throttle: Grid = Grid(start=0.0, stop=1.0, step=0.05)
    mg1_torque_nm: Grid = Grid(start=-300, stop=300, step=15)
    engine_accel_limit_rpm_per_s: float = Field(3000.0, gt=0, description="|dω_e/dt| bound of Eq. (4.11)")
    soc: float = Field(0.55, ge=0, le=1, description="battery SOC for its power limits")

    @model_validator(mode="after")
    def _start_below_final(self):
        final_mps = self.final_speed_mph * MPS_PER_MPH
        if not self.start_speed_mps < final_mps:
            raise ValueError(
                f"start_speed_mps {self.start_speed_mps} must be below the launch's final speed "
                f"{final_mps:.3f} m/s (final_speed_mph {self.final_speed_mph})"
            )
        if not self.step_s < self.duration_s:
            raise ValueError(f"step_s {self.step_s} must be below duration_s {self.duration_s}")
        return self


class MechanicalPointCriteria(Strict):
    """Section 4.3 ranges (after Grewe et al., 2007); the worked example's cruise range is 0.75-1."""

    launch: Range = Range(low=1.5, high=4.0)
    cruise: Range = Range(low=0.5, high=1.0)


class SizingCriteria(Strict):
    """Section 4.2's sizing: the smallest common MG rating that passes the launch (screen/sizing.py)."""

    enabled: bool = Field(True, description="report required_mg_kw for every design in the drivability stage")
    cap_kw: float = Field(300.0, gt=0, le=10000, description="largest common MG rating tried")
    resolution_kw: float = Field(1.0, gt=0, description="the rating is found to this step")
    battery: Literal["carry-mg-power", "fixed"] = Field(
        "carry-mg-power", description="carry-mg-power: parallel strings so the pack carries MG1 + MG2 both ways over its SOC window; fixed: the vehicle file's pack"
    )
    mg_splits: list[tuple[float, float]] = Field(default_factory=list, description="unequal MG1/MG2 ratings (kW) to check, e.g. [[10, 50], [20, 40]]")

    @model_validator(mode="after")
    def _steps(self):
        if self.cap_kw / self.resolution_kw > 100000:
            raise ValueError(f"cap_kw / resolution_kw = {self.cap_kw / self.resolution_kw:g}: at most 100000 ratings")
        if any(not (a > 0 and b > 0) for a, b in self.mg_splits):
            raise ValueError(f"mg_splits {self.mg_splits}: every rating must be > 0")
        return self


DEFAULT_VEHICLE = "configs/hmmwv.toml"
SHIPPED_VEHICLE = Path(__file__).resolve().parent.parent / "data" / "vehicles" / "hmmwv.toml"  # a copy of configs/hmmwv.toml


class ScreeningCriteria(Strict):
    vehicle: str = Field(DEFAULT_VEHICLE, description="vehicle file (relative to the working folder)")
    gear_ratios: list[float] = Field(
        default_factory=lambda: [2.0, 2.0], min_length=2, max_length=3,
        description="K = R/S per PG; a design with more PGs than entries uses the last entry for the rest (see ratios_for)",
    )
    mg1_power_kw: Optional[float] = Field(30.0, gt=0, description="MG1 size (overrides the vehicle file)")
    mg2_power_kw: Optional[float] = Field(30.0, gt=0, description="MG2 size (overrides the vehicle file)")
    drivability: DrivabilityCriteria = DrivabilityCriteria()
    mechanical_point: MechanicalPointCriteria = MechanicalPointCriteria()
    sizing: SizingCriteria = SizingCriteria()

    @model_validator(mode="after")
    def _ratios(self):
        if not all(gear_ratio_ok(k) for k in self.gear_ratios):
            raise ValueError(f"gear_ratios {self.gear_ratios}: every K must be {GEAR_RATIO_RULE}")
        return self

    def vehicle_path(self) -> Path:
        """The vehicle file: ``vehicle`` as given (a file from the working folder, or resolved beside a
        criteria file by :func:`load_criteria`); the default ``configs/hmmwv.toml`` is also shipped
        with the package (``splitsearch/data/vehicles/hmmwv.toml``, the same file), so the default
        criteria work outside the repository."""
        path = Path(self.vehicle)
        if not path.is_file() and self.vehicle == DEFAULT_VEHICLE:
            return SHIPPED_VEHICLE
        return path

    def ratios_for(self, n_pgs: int) -> list[float]:
        """The screening ratios of an ``n_pgs``-PG design: ``gear_ratios``, the last entry repeated
        for PGs beyond the list (the default K = 2 is one ratio for every PG, as in the thesis)."""
        return ratios_for(self.gear_ratios, n_pgs)

    def digest(self) -> str:
        """A hash of the criteria (recorded in summary.json)."""
        text = json.dumps(self.model_dump(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def load_criteria(path: Path | None) -> ScreeningCriteria:
    """Criteria from a TOML file (defaults without one). A relative ``vehicle`` path is taken from
    the criteria file's folder, or else (older files) from the working folder."""
    if path is None:
        return ScreeningCriteria()
    criteria = load_model(Path(path), ScreeningCriteria)
    vehicle = Path(criteria.vehicle)
    beside = Path(path).parent / vehicle
    if vehicle.is_absolute() or not beside.is_file():
        if not vehicle.is_file():
            raise ConfigError(
                f"{path}: [vehicle] {criteria.vehicle!r} not found (relative paths are taken from the criteria file's folder "
                f"{str(Path(path).parent)!r}, then from the working folder)"
            )
        return criteria
    return criteria.model_copy(update={"vehicle": str(beside)})
