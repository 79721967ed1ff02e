"""The sweep config (``splitsearch sweep --config FILE``, thesis section 5.2): vehicle, designs, MG
ratings, PG ratios, cycles and DDP options, validated (unknown keys rejected, one-line errors)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal, Optional, Union

from pydantic import Discriminator, Field, StrictBool, StrictInt, Tag, model_validator
from typing_extensions import Annotated

from splitsearch.config import GEAR_RATIO_RULE, Number, Strict, gear_ratio_ok, load_model
from splitsearch.errors import ConfigError
from splitsearch.powertrain.vehicle import POWER_KW_MAX
from splitsearch.screen.criteria import Grid

MG_KW_RANGE = (0.1, POWER_KW_MAX)  # an MG rating in kW: from a starter-sized machine to far beyond any vehicle's
MAX_POINTS = 100_000  # a sweep beyond this is refused before it is planned (about 10 days of one core at 10 s a point)


class SweepGrid(Grid):
    """An inclusive grid ``{start, stop, step}`` whose ``stop`` is one of its points (a step that
    does not divide ``stop - start`` would drop ``stop`` silently: refused)."""

    start: Number
    stop: Number

    @model_validator(mode="after")
    def _reaches_stop(self):
        if self.count > MAX_POINTS:  # before any value is made (a step of 1e-9 over 1.5..2.5 grew to 9 GB)
            raise ValueError(f"step {self.step:g} makes {self.count:,} points over {self.start:g}..{self.stop:g}: at most {MAX_POINTS:,}")
        last = float(self.start + self.step * (self.count - 1))  # the last of values(), without making them
        if abs(last - self.stop) > 1e-9 * max(1.0, abs(self.stop)):
            raise ValueError(f"step {self.step:g} from {self.start:g} does not reach stop {self.stop:g} (the last point would be "
                             f"{last:.12g}): give a step that divides stop - start, or a list")
        return self


# a list of numbers, or a {start, stop, step} table: the error is the one of the form given
# (the tags are dropped from the error's location by splitsearch.config.format_validation_error)
Values = Annotated[Union[Annotated[list[Number], Field(min_length=1), Tag("(list)")], Annotated[SweepGrid, Tag("(grid)")]],
                   Discriminator(lambda v: "(grid)" if isinstance(v, (dict, SweepGrid)) else "(list)")]


def grid_values(spec) -> list[float]:
    """A list as given, or an inclusive grid; values rounded to 12 significant digits (1.6 + 0.2 is 1.8)."""
    raw = spec.values() if isinstance(spec, Grid) else spec
    return [float(f"{float(v):.12g}") for v in raw]


# ----------------------------------------------------------------------------------- config
class SweepDesign(Strict):
    name: str = Field(min_length=1, max_length=64, description="short name used in tables, plots and file names, e.g. PT1")
    design: str = Field(description="mode-1 design code")
    mode2: Optional[str] = Field(None, description="second-mode code of a dual-mode design")


class RatingsSection(Strict):
    """MG ratings in kW: ``pairs = [[mg1, mg2], ...]``, or ``mg1_kw`` with ``total_kw``
    (MG2 = total - MG1, the thesis's MG1 + MG2 = 60 kW), or ``mg1_kw`` x ``mg2_kw`` (every pair)."""

    pairs: Optional[list[tuple[Number, Number]]] = Field(None, min_length=1)
    mg1_kw: Optional[Values] = None
    mg2_kw: Optional[Values] = None
    total_kw: Optional[Number] = Field(None, gt=0)

    @model_validator(mode="after")
    def _one_form(self):
        forms = [self.pairs is not None, self.mg1_kw is not None and self.total_kw is not None,
                 self.mg1_kw is not None and self.mg2_kw is not None]
        if sum(forms) != 1 or (self.pairs is not None and (self.mg1_kw or self.mg2_kw or self.total_kw)):
            raise ValueError("give exactly one of: pairs; mg1_kw with total_kw; mg1_kw with mg2_kw")
        for mg1, mg2 in self.values():
            if self.total_kw is not None and not mg2 > 0:
                raise ValueError(f"total_kw {self.total_kw:g} - mg1_kw {mg1:g} leaves MG2 {mg2:g} kW: every mg1_kw must be < total_kw")
            lo, hi = MG_KW_RANGE
            if not (lo <= mg1 <= hi and lo <= mg2 <= hi):
                raise ValueError(f"MG ratings ({mg1:g}, {mg2:g}) kW: both must be within {lo:g}-{hi:g} kW")
        return self

    def values(self) -> list[tuple[float, float]]:
        if self.pairs is not None:
            return [(float(f"{a:.12g}"), float(f"{b:.12g}")) for a, b in self.pairs]
        mg1 = grid_values(self.mg1_kw)
        if self.total_kw is not None:
            return [(a, float(f"{self.total_kw - a:.12g}")) for a in mg1]
        return [(a, b) for a in mg1 for b in grid_values(self.mg2_kw)]


class RatiosSection(Strict):
    """PG ratios K = R/S (Eq. 5.13) of PG1 and PG2: lists or ``{start, stop, step}`` grids."""

    k1: Values
    k2: Values

    @model_validator(mode="after")
    def _positive(self):
        for name in ("k1", "k2"):
            bad = [v for v in grid_values(getattr(self, name)) if not gear_ratio_ok(v)]
            if bad:
                raise ValueError(f"{name} {bad[0]:g}: must be {GEAR_RATIO_RULE}")
        return self


class SweepSection(Strict):
    vehicle: str = Field(description="vehicle file; its [ddp] section holds the DP grids")
    cycles: list[str] = Field(default_factory=lambda: ["FTP75"], min_length=1)
    end_s: Optional[Number] = Field(None, ge=2, description="stop every cycle at this time (s; short CI runs; more than one DP step of 1 s)")
    charge: Literal["interpolate", "hard", "penalty"] = "interpolate"
    soc_target: Optional[Number] = Field(None, gt=0, lt=1, description="default: [ddp] soc_final, else the battery's initial SOC")
    engine_off: Optional[StrictBool] = Field(None, description="default: the vehicle file's [ddp] engine_off")
    mg1_control: Optional[Literal["torque_grid", "next_speed"]] = Field(None, description="default: the vehicle file's")
    battery: Literal["carry-mg-power", "fixed"] = Field("carry-mg-power", description="how the battery scales with the machines")
    batch_size: StrictInt = Field(0, ge=0, description="points per task; 0: automatic (a few batches per worker)")


class SweepConfig(Strict):
    sweep: SweepSection
    designs: list[SweepDesign] = Field(min_length=1)
    ratings: RatingsSection
    ratios: RatiosSection

    @model_validator(mode="after")
    def _unique_names(self):
        names = [d.name for d in self.designs]
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup:
            raise ValueError(f"[designs] name {dup!r} is used twice; names must be unique")
        slugs = [slug(n) for n in names]  # the names in the plots' file names
        clash = next((n for n, s in zip(names, slugs) if slugs.count(s) > 1), None)
        if clash:
            other = next(n for n, s in zip(names, slugs) if s == slug(clash) and n != clash)
            raise ValueError(f"[designs] names {clash!r} and {other!r} give the same file name {slug(clash)!r}: use names that differ in letters or digits")
        r = self.ratings
        n_ratings = len(r.pairs) if r.pairs is not None else _count(r.mg1_kw) * (1 if r.total_kw is not None else _count(r.mg2_kw))
        n = len(self.designs) * len(self.sweep.cycles) * n_ratings * _count(self.ratios.k1) * _count(self.ratios.k2)
        if n > MAX_POINTS:
            raise ValueError(f"[ratings]/[ratios]: {n:,} points: at most {MAX_POINTS:,} per sweep (split it, or use coarser grids)")
        return self


def slug(text: str) -> str:
    """A name as it appears in the reports' file names (letters and digits; any other run is ``_``)."""
    return re.sub(r"[^A-Za-z0-9]+", "_", str(text)).strip("_") or "x"


def _count(spec) -> int:
    return spec.count if isinstance(spec, Grid) else len(spec)


def load_sweep_config(path: Path) -> SweepConfig:
    """The sweep config at ``path``; a relative vehicle path is taken from the config file's folder
    (as in a main-job config) and stored absolute, so the rerun commands work from any folder."""
    path = Path(path)
    config = load_model(path, SweepConfig)
    sweep = config.sweep
    vehicle = Path(sweep.vehicle)
    if not vehicle.is_absolute():
        vehicle = path.parent / vehicle
    if not vehicle.is_file():
        raise ConfigError(f"{path}: [sweep.vehicle] {sweep.vehicle!r} not found (relative paths are taken from {str(path.parent)!r})")
    return config.model_copy(update={"sweep": sweep.model_copy(update={"vehicle": str(vehicle.resolve())})})  # absolute: the rerun commands work from any folder
