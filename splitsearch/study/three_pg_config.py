"""The three-PG search's config (``splitsearch run --config configs/three_pg.toml``, issue 16 item 5).

The same ``[run]`` / ``[search]`` / ``[ddp]`` sections as the two-PG main job (:mod:`splitsearch.study.jobs`)
with ``[search] pgs = 3``, plus ``[run] scheduler`` (the DDP points on dask), ``[estimate]`` (the
estimator's cycles and grid, how many designs go on to the DDP) and ``[compare]`` (the two-PG
designs re-run at the best three-PG design's rating). Unknown keys are rejected; every input is
checked before the first stage writes (:func:`load_three_pg_config`).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal, Optional

from pydantic import Field, StrictBool, StrictInt, field_validator, model_validator

from splitsearch.config import Number, Strict, load_model, read_text
from splitsearch.design.codes import Design
from splitsearch.design.feasibility import check_space
from splitsearch.design.pg_space import canonical_code, enumerate_space
from splitsearch.errors import ConfigError
from splitsearch.parallel import check_jobs
from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import load_vehicle_config
from splitsearch.screen.criteria import load_criteria
from splitsearch.study.estimate_options import DEFAULT_ENGINE_SPEED_STEP_RPM, DEFAULT_MG1_TORQUE_STEP_NM, DEFAULT_THROTTLE_STEP
from splitsearch.study.jobs import BenchmarkSection, RunSection, regrid, resolved_paths
from splitsearch.study.sweep_engines import make_engine

THREE_PG_STAGES = ("rank", "mechanical-point", "drivability")  # the stages that run on three PGs, in this order
NOT_ON_THREE_PGS = {"mode-shift": "it pairs every survivor with every other as a second mode (millions of pairs for three PGs) "
                                  "and is untested on three-PG designs"}


class ThreePGRun(RunSection):
    dir: str = Field("results/three_pg", description="run folder for all outputs")
    scheduler: Optional[str] = Field(None, description="the DDP points on dask: 'tcp://HOST:PORT' or 'local:N' (default: a local pool of `jobs`)")


class ThreePGSearch(Strict):
    pgs: Literal[3] = Field(3, description="three planetary gears (a two-PG config runs the two-PG main job)")
    stages: list[str] = Field(default_factory=lambda: list(THREE_PG_STAGES), min_length=1,
                              description=f"screening stages, in this order: {', '.join(THREE_PG_STAGES)}")
    criteria: str = Field("configs/screening.toml", description="screening criteria file")
    designs: Optional[list[str]] = Field(None, min_length=1, description="only these power-split designs after the rank (a subset, e.g. for CI)")

    @field_validator("designs")
    @classmethod
    def _codes(cls, value):
        if value is None:
            return None
        for code in value:
            if Design.parse(code).n_pgs != 3:
                raise ValueError(f"{code!r} is not a three-PG design")
        return [canonical_code(code) for code in value]

    @field_validator("stages")
    @classmethod
    def _three_pg_stages(cls, value: list[str]) -> list[str]:
        for name in value:
            if name in NOT_ON_THREE_PGS:
                raise ValueError(f"{name!r} cannot run on three PGs: {NOT_ON_THREE_PGS[name]}; allowed: {', '.join(THREE_PG_STAGES)}")
            if name not in THREE_PG_STAGES:
                raise ValueError(f"{name!r}: allowed: {', '.join(THREE_PG_STAGES)}")
        if len(set(value)) != len(value) or value != [s for s in THREE_PG_STAGES if s in value]:
            raise ValueError(f"each stage at most once, in the order {', '.join(THREE_PG_STAGES)}")
        if "drivability" not in value:
            raise ValueError("the search needs 'drivability' (its sizing gives each design's machine rating)")
        return value


class EstimateSection(Strict):
    """The estimator (:mod:`splitsearch.study.estimate`) on every sized survivor, at its own rating."""

    cycles: list[str] = Field(default_factory=lambda: ["FTP75", "HWFET"], min_length=1, description="every survivor on each")
    end_s: Optional[Number] = Field(None, gt=1, description="stop the cycles early (short CI runs)")
    best: StrictInt = Field(20, ge=1, description="the best this many by the estimator go on to the DDP")
    one_per_vehicle: StrictBool = Field(True, description="designs that are one vehicle (mode matrices equal after relabelling or reversing the identical MGs) count once")
    engine_speed_step_rpm: Number = Field(DEFAULT_ENGINE_SPEED_STEP_RPM, gt=0)
    throttle_step: Number = Field(DEFAULT_THROTTLE_STEP, gt=0, le=1)
    mg1_torque_step_nm: Number = Field(DEFAULT_MG1_TORQUE_STEP_NM, gt=0)


class CompareDesign(Strict):
    name: str = Field(min_length=1)
    design: str
    mode2: Optional[str] = None


class CompareSection(Strict):
    """Two-PG designs re-run (estimator and DDP) at the best three-PG finalist's rating."""

    enabled: StrictBool = True
    designs: list[CompareDesign] = Field(default_factory=list)

    @model_validator(mode="after")
    def _two_pg(self):
        for d in self.designs:
            for code in [d.design] + ([d.mode2] if d.mode2 else []):
                if Design.parse(code).n_pgs != 2:
                    raise ValueError(f"{d.name}: {code!r} is not a two-PG design")
        return self


class ThreePGConfig(Strict):
    run: ThreePGRun = ThreePGRun()
    search: ThreePGSearch = ThreePGSearch()
    estimate: EstimateSection = EstimateSection()
    ddp: BenchmarkSection = BenchmarkSection()
    compare: CompareSection = CompareSection()


def config_pgs(path: Path) -> int:
    """``[search] pgs`` of a main-job config (2 when not given), to pick the job; the loaders check the rest."""
    try:
        data = tomllib.loads(read_text(Path(path), "config file"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    pgs = data.get("search", {}).get("pgs", 2) if isinstance(data.get("search", {}), dict) else 2
    if pgs not in (2, 3) or isinstance(pgs, bool):
        raise ConfigError(f"{path}: [search.pgs] {pgs!r}: allowed: 2 (the thesis's study) or 3 (the three-PG search)")
    return pgs


def load_three_pg_config(path: Path) -> ThreePGConfig:
    """The config with relative paths taken from the file's folder and every input checked (the
    criteria, the vehicle and its grids, the cycles, the scheduler) before any work."""
    path = Path(path)
    cfg = load_model(path, ThreePGConfig)
    run, search, ddp = resolved_paths(cfg, path)
    try:
        check_jobs(run.jobs)
        if run.scheduler is not None:
            make_engine(None, run.scheduler)  # the form of the address (connecting waits for the DDP stage)
        for key, value in (("search.criteria", search.criteria), ("ddp.vehicle", ddp.vehicle)):
            if not Path(value).is_file():
                raise ConfigError(f"[{key}] {value!r} not found (relative paths are taken from {str(path.parent)!r})")
        load_criteria(Path(search.criteria))
        section = load_vehicle_config(Path(ddp.vehicle)).ddp
        for key, step in ddp.grid_steps.items():
            regrid(getattr(section, key), key, step)
        for where, names, end_s in (("ddp.cycles", ddp.cycles, ddp.end_s), ("estimate.cycles", cfg.estimate.cycles, cfg.estimate.end_s)):
            for name in names:
                trace = cycles.load(name)
                if end_s is not None:
                    trace.truncated(end_s)
        if [c.lower() for c in cfg.estimate.cycles] != [c.lower() for c in ddp.cycles]:
            raise ConfigError(f"[estimate.cycles] {cfg.estimate.cycles}: must be the DDP's cycles {ddp.cycles} (the scatter compares them)")
        if cfg.estimate.end_s != ddp.end_s:
            raise ConfigError(f"[estimate.end_s] {cfg.estimate.end_s}: must be the DDP's end_s {ddp.end_s} (the scatter compares them)")
        if search.designs is not None:
            search = search.model_copy(update={"designs": power_split_subset(search.designs)})
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return cfg.model_copy(update={"run": run, "search": search, "ddp": ddp})


def power_split_subset(codes: list[str]) -> list[str]:
    """``[search] designs`` in canonical form (the enumerate table's), each checked to be a power-split
    three-PG design (the exact rank and power-split check of the whole space, about 0.6 s), so that a
    bad subset fails before anything is written."""
    space = enumerate_space(3)
    verdict = check_space(space)
    power_split = {c for c, ok in zip(space.codes, verdict.passed) if ok}
    out = []
    for code in codes:
        canonical = canonical_code(code)
        if canonical not in power_split:
            raise ConfigError(f"[search.designs] {code!r}: not a power-split three-PG design (two-DOF for generic K, with a mechanical point)")
        out.append(canonical)
    return out
