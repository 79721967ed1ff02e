"""Typed jobs of the study layer: the main job's config (``splitsearch run --config``) and the job
objects of the DDP and simulation commands (one object instead of a dozen parameters)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, Optional

from pydantic import Field, StrictBool, StrictInt, ValidationError, field_validator

from splitsearch.config import Grid, Number, Strict, load_model
from splitsearch.dp import CHARGE_METHODS
from splitsearch.errors import ConfigError
from splitsearch.parallel import check_jobs
from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import load_vehicle_config
from splitsearch.screen.criteria import load_criteria
from splitsearch.screen.registry import STAGE_NAMES, StageName, get_stage




class RunSection(Strict):
    dir: str = Field("results/default", min_length=1, description="run folder for all outputs")
    jobs: StrictInt = Field(2, ge=-1, description="parallel workers (1: sequential, -1: all cores)")

    @field_validator("jobs")
    @classmethod
    def _jobs_not_zero(cls, value: int) -> int:
        if value == 0:
            raise ValueError("must be >= 1, or -1 for all cores")
        return value


class SearchSection(Strict):
    pgs: Literal[2] = Field(2, description="number of planetary gears (only 2 for now)")
    stages: list[StageName] = Field(
        default_factory=lambda: list(STAGE_NAMES), min_length=1,
        description="screening stages in the order they run; each reads the previous one's survivors",
    )
    criteria: str = Field("configs/screening.toml", description="screening criteria file")

    @field_validator("pgs", mode="before")
    @classmethod
    def _integer(cls, value):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError("must be the integer 2")
        return value

    @field_validator("stages")
    @classmethod
    def _unique(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError("each stage at most once")
        return value


class BenchmarkSection(Strict):
    """The DDP benchmark of the screening survivors (section 5.1)."""

    enabled: StrictBool = True
    vehicle: str = Field("configs/hmmwv.toml", description="vehicle file; its [ddp] section holds the grids")
    cycles: list[str] = Field(default_factory=lambda: ["FTP75", "HWFET"], min_length=1, description="every finalist on each")
    rating_step_kw: Number = Field(5.0, gt=0, le=100, description="a finalist's MGs: its required rating rounded up to this step (at most 100 kW)")
    mg1_control: Optional[Literal["torque_grid", "next_speed"]] = Field(None, description="the DDP's engine-on control; default the vehicle file's")
    end_s: Optional[Number] = Field(None, gt=1, description="stop the cycle early (short CI runs)")
    charge: Literal[CHARGE_METHODS] = "interpolate"
    engine_off: StrictBool = True
    grid_steps: dict[Literal["engine_speed_rpm", "soc", "throttle", "mg1_torque_nm"], Number] = Field(
        default_factory=dict, description="coarser grid steps than the vehicle file's (e.g. for CI)"
    )


    @field_validator("cycles")
    @classmethod
    def _distinct_cycles(cls, value: list[str]) -> list[str]:
        twice = cycles.repeated(value)  # the rule of --cycles (splitsearch.powertrain.cycles.check_distinct)
        if twice:
            raise ValueError(f"cycles {', '.join(map(repr, twice))} are listed twice (one cycle): each at most once")
        return value


class MainConfig(Strict):
    """The main job's config (``splitsearch run --config``)."""

    run: RunSection = RunSection()
    search: SearchSection = SearchSection()
    ddp: BenchmarkSection = BenchmarkSection()


def load_main_config(path: Path) -> MainConfig:
    """The main job's config with every path made absolute and every input checked, so that a bad
    value fails before the first stage writes anything.

    A relative path written in the file (``[run] dir``, ``[search] criteria``, ``[ddp] vehicle``)
    is taken from the config file's folder, so the job runs the same from any working folder; a
    default (a key left out) keeps its meaning relative to the working folder.
    """
    path = Path(path)
    cfg = load_model(path, MainConfig)
    where = f"{path}:"
    run, search, ddp = resolved_paths(cfg, path)
    try:
        check_jobs(run.jobs)
        if any(get_stage(name).needs_criteria for name in search.stages):
            if not Path(search.criteria).is_file():
                raise ConfigError(f"[search.criteria] {search.criteria!r} not found (relative paths are taken from {str(path.parent)!r})")
            load_criteria(Path(search.criteria))
        if ddp.enabled and {"mode-shift", "drivability"} & set(search.stages):
            if not Path(ddp.vehicle).is_file():
                raise ConfigError(f"[ddp.vehicle] {ddp.vehicle!r} not found (relative paths are taken from {str(path.parent)!r})")
            section = load_vehicle_config(Path(ddp.vehicle)).ddp
            for key, step in ddp.grid_steps.items():
                regrid(getattr(section, key), key, step)
            for name in ddp.cycles:
                trace = cycles.load(name)
                if ddp.end_s is not None:
                    trace.truncated(ddp.end_s)
    except ConfigError as exc:
        raise ConfigError(f"{where} {exc}") from None
    return cfg.model_copy(update={"run": run, "search": search, "ddp": ddp})


def resolved_paths(cfg, path: Path) -> tuple:
    """(run, search, ddp) sections of a main or three-PG config with ``[run] dir``, ``[search] criteria``
    and ``[ddp] vehicle`` taken from the config file's folder where the file gives them as relative
    paths (a default keeps its meaning relative to the working folder)."""

    def resolved(section, key: str) -> str:
        value = Path(getattr(section, key))
        if value.is_absolute() or key not in section.model_fields_set:
            return str(value)
        return os.path.normpath(path.parent / value)

    return (cfg.run.model_copy(update={"dir": resolved(cfg.run, "dir")}),
            cfg.search.model_copy(update={"criteria": resolved(cfg.search, "criteria")}),
            cfg.ddp.model_copy(update={"vehicle": resolved(cfg.ddp, "vehicle")}))


def regrid(grid: Grid, name: str, step: float) -> Grid:
    """``grid`` with another step, validated like a grid read from a file (model_copy would skip that)."""
    try:
        return Grid.model_validate({**grid.model_dump(), "step": step})
    except ValidationError as exc:
        raise ConfigError(f"[ddp.grid_steps.{name}] {step!r}: {exc.errors()[0]['msg'].removeprefix('Value error, ')}") from None


@dataclass(frozen=True)
class SimulationJob:
    """One forward simulation (``splitsearch simulate``)."""

    vehicle: Path
    cycle: str
    run_dir: Path
    design: str | None = None
    mode2: str | None = None
    controller: str | None = None  # rule-based, ecms or sdp; None: the vehicle file's [controller] type
    step_s: float | None = None
    end_s: float | None = None
    plots: bool = True
    policy: Path | None = None  # sdp: a saved policy (RUN/sdp_policy.npz of an earlier run)
    equivalence_factor: float | None = None  # ecms: the factor (default [ecms] equivalence_factor)
    tune_equivalence: str | None = None  # ecms: tune the factor on this cycle by bisection


@dataclass(frozen=True)
class DDPJob:
    """One DDP benchmark (``splitsearch ddp``); ``design`` None: the vehicle file's. The ``[ddp]``
    section of the vehicle file holds the grids; the fields here override it where given."""

    vehicle: Path | str
    cycle: str
    run_dir: Path
    design: str | None = None
    mode2: str | None = None
    charge: str = "interpolate"
    engine_off: bool | None = None
    soc_target: float | None = None
    end_s: float | None = None
    plots: bool = True
    mode_rule: str | None = None
    mg1_control: str | None = None
    grid_steps: dict = field(default_factory=dict)  # coarser grid steps than the vehicle file's
    mg1_kw: float | None = None  # MG ratings (torque-scaled); None: the vehicle file's
    mg2_kw: float | None = None
    battery_rule: str = "carry-mg-power"  # with mg1_kw/mg2_kw: powertrain.sizing's rule for the pack
    plot_prefix: str = "ddp_"

    def for_design(self, design: str, mode2: str | None) -> "DDPJob":
        return replace(self, design=design, mode2=mode2)
