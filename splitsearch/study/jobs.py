"""Typed jobs of the study layer: the main job's config (``splitsearch run --config``) and the job
objects of the DDP and simulation commands (one object instead of a dozen parameters)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, Optional

from pydantic import Field, ValidationError, field_validator

from splitsearch.config import Grid, Strict, load_model
from splitsearch.dp import CHARGE_METHODS
from splitsearch.errors import ConfigError
from splitsearch.parallel import check_jobs
from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import load_vehicle_config
from splitsearch.screen.criteria import load_criteria
from splitsearch.screen.registry import STAGE_NAMES, StageName, get_stage


class RunSection(Strict):
    dir: str = Field("results/default", description="run folder for all outputs")
    jobs: int = Field(2, ge=-1, description="parallel workers (1: sequential, -1: all cores)")

    @field_validator("jobs")
    @classmethod
    def _jobs_not_zero(cls, value: int) -> int:
        if value == 0:
            raise ValueError("must be >= 1, or -1 for all cores")
        return value


class SearchSection(Strict):
    pgs: Literal[2] = Field(2, description="number of planetary gears (only 2 for now)")
    stages: list[StageName] = Field(default_factory=lambda: list(STAGE_NAMES), min_length=1)
    criteria: str = Field("configs/screening.toml", description="screening criteria file")


class BenchmarkSection(Strict):
    """The DDP benchmark of the screening survivors (section 5.1)."""

    enabled: bool = True
    vehicle: str = Field("configs/hmmwv.toml", description="vehicle file; its [ddp] section holds the grids")
    cycle: str = "FTP75"
    end_s: Optional[float] = Field(None, gt=1, description="stop the cycle early (short CI runs)")
    charge: Literal[CHARGE_METHODS] = "interpolate"
    engine_off: bool = True
    grid_steps: dict[Literal["engine_speed_rpm", "soc", "throttle", "mg1_torque_nm"], float] = Field(
        default_factory=dict, description="coarser grid steps than the vehicle file's (e.g. for CI)"
    )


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

    def resolved(section, key: str) -> str:
        value = Path(getattr(section, key))
        if value.is_absolute() or key not in section.model_fields_set:
            return str(value)
        return os.path.normpath(path.parent / value)

    run = cfg.run.model_copy(update={"dir": resolved(cfg.run, "dir")})
    search = cfg.search.model_copy(update={"criteria": resolved(cfg.search, "criteria")})
    ddp = cfg.ddp.model_copy(update={"vehicle": resolved(cfg.ddp, "vehicle")})
    try:
        check_jobs(run.jobs)
        if any(get_stage(name).needs_criteria for name in search.stages):
            if not Path(search.criteria).is_file():
                raise ConfigError(f"[search.criteria] {search.criteria!r} not found (relative paths are taken from {str(path.parent)!r})")
            load_criteria(Path(search.criteria))
        if ddp.enabled and "mode-shift" in search.stages:
            if not Path(ddp.vehicle).is_file():
                raise ConfigError(f"[ddp.vehicle] {ddp.vehicle!r} not found (relative paths are taken from {str(path.parent)!r})")
            section = load_vehicle_config(Path(ddp.vehicle)).ddp
            for key, step in ddp.grid_steps.items():
                regrid(getattr(section, key), key, step)
            trace = cycles.load(ddp.cycle)
            if ddp.end_s is not None:
                trace.truncated(ddp.end_s)
    except ConfigError as exc:
        raise ConfigError(f"{where} {exc}") from None
    return cfg.model_copy(update={"run": run, "search": search, "ddp": ddp})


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
    controller: str = "rule-based"
    step_s: float | None = None
    end_s: float | None = None
    plots: bool = True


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

    def for_design(self, design: str, mode2: str | None) -> "DDPJob":
        return replace(self, design=design, mode2=mode2)
