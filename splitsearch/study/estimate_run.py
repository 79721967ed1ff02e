"""The library twin of ``splitsearch estimate``: the fuel estimator (:mod:`splitsearch.study.estimate`)
of one design or every survivor of a screening run, on one or more cycles, into a run folder."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import pandas as pd

from splitsearch.errors import ConfigError, SplitsearchError
from splitsearch.parallel import make_runner
from splitsearch.powertrain.sizing import with_mg_ratings
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.screen.registry import STAGE_NAMES
from splitsearch.sim.ecms import fuel_factor_g_per_j
from splitsearch.study import report
from splitsearch.study.estimate import TABLE_COLUMNS, EstimateResult, estimate
from splitsearch.study.estimate_options import DEFAULT_ENGINE_SPEED_STEP_RPM, DEFAULT_MG1_TORQUE_STEP_NM, DEFAULT_THROTTLE_STEP, EstimateGrid
from splitsearch.study.pipeline import load_cycle
from splitsearch.study.plots import plot_estimate

RUN_COLUMNS = ("design_id", *TABLE_COLUMNS, "infeasible_step", "binding_limit", "soc_min", "soc_max", "soc_window_ok", "mode_changes",
               "engine_starts")


@dataclass(frozen=True)
class EstimateJob:
    """One ``splitsearch estimate``: a design (None: the vehicle file's) on each of ``cycles``; the
    grid steps apply to the vehicle file's ``[ddp]`` ranges."""

    vehicle: object  # a vehicle file, or a VehicleConfig (command-line overrides applied)
    cycles: tuple[str, ...]
    run_dir: Path
    design: str | None = None
    mode2: str | None = None
    soc_start: float | None = None
    end_s: float | None = None
    engine_speed_step_rpm: float = DEFAULT_ENGINE_SPEED_STEP_RPM
    throttle_step: float = DEFAULT_THROTTLE_STEP
    mg1_torque_step_nm: float = DEFAULT_MG1_TORQUE_STEP_NM
    engine_off: bool | None = None
    mg1_kw: float | None = None
    mg2_kw: float | None = None
    battery_rule: str = "carry-mg-power"
    plots: bool = True  # one design: RUN/estimate_CYCLE_{trace,engine_map}.png

    def for_design(self, design: str, mode2: str | None) -> "EstimateJob":
        return replace(self, design=design, mode2=mode2)


def _config(job: EstimateJob):
    config = job.vehicle if hasattr(job.vehicle, "ddp") else load_vehicle_config(Path(job.vehicle))
    if job.mg1_kw is not None or job.mg2_kw is not None:
        config = with_mg_ratings(config, job.mg1_kw, job.mg2_kw, job.battery_rule)
    return config


def prepared(job: EstimateJob):
    """(powertrain, grid, start SOC, cycles) of a job, every input validated."""
    config, grid, soc, traces = settings(job)
    return build_powertrain(config, job.design, job.mode2), grid, soc, traces


def settings(job: EstimateJob):
    """(vehicle config, grid, start SOC, cycles) of a job, validated: everything but the design."""
    if not job.cycles:
        raise ConfigError("--cycles: give at least one cycle")
    config = _config(job)
    grid = EstimateGrid.from_section(config.ddp, job.engine_speed_step_rpm, job.throttle_step, job.mg1_torque_step_nm, job.engine_off)
    soc = job.soc_start if job.soc_start is not None else (config.ddp.soc_final or config.battery.soc_initial)
    if not (isinstance(soc, (int, float)) and config.battery.soc_min <= soc <= config.battery.soc_max):
        raise ConfigError(f"--soc-start {soc!r}: must lie in the battery's SOC window [{config.battery.soc_min:g}, {config.battery.soc_max:g}]")
    traces = [load_cycle(name, job.end_s) for name in job.cycles]
    return config, grid, float(soc), traces


def estimate_one(job: EstimateJob) -> tuple[object, list[EstimateResult]]:
    """(powertrain, the estimate of the job's design on each of its cycles)."""
    powertrain, grid, soc, traces = prepared(job)
    factor = fuel_factor_g_per_j(powertrain)
    return powertrain, [estimate(powertrain, trace, grid, soc, fuel_factor=factor) for trace in traces]


def run_row(result: EstimateResult, design_id: str) -> dict:
    s = result.summary
    return {"design_id": design_id, **{k: s.get(k) for k in RUN_COLUMNS if k != "design_id"}}


def _rows(job: EstimateJob) -> dict:
    """One design's rows and summaries (module-level: sent to worker processes); a design that cannot
    be built (e.g. singular at the gear ratios) gets infeasible rows with the reason."""
    try:
        powertrain, results = estimate_one(job)
    except SplitsearchError as exc:
        rows = [{**{k: None for k in RUN_COLUMNS}, "design": job.design, "mode2": job.mode2, "cycle": name, "feasible": False,
                 "balanced": False, "reason": f"cannot build the powertrain: {exc}"} for name in job.cycles]
        return {"rows": rows, "summaries": rows}
    design_id = powertrain.design.design_id
    return {"rows": [run_row(r, design_id) for r in results], "summaries": [r.summary for r in results]}


def estimate_run(job: EstimateJob, from_screen: Path | None = None, jobs: int = 1, progress=None, from_stage: str = "mode-shift") -> pd.DataFrame:
    """The estimate of one design (``job.design``) or of every survivor of ``from_screen``'s
    ``from_stage`` table (with its second mode where the table has one: mode-shift and later), on
    every cycle of the job. Validates before writing, then writes
    ``estimate.{parquet,csv}`` (one row per design and cycle), ``estimate.json`` (the summaries) and,
    for one design, ``estimate_trajectory_<cycle>.parquet`` (one row per step) into ``job.run_dir``.
    The table does not depend on ``jobs``."""
    runner = make_runner(jobs)
    if from_screen is not None:
        if from_stage not in STAGE_NAMES:
            raise ConfigError(f"--from-stage {from_stage!r}: allowed: {', '.join(STAGE_NAMES)}")
        stage = report.read_table(Path(from_screen), from_stage, hint=f"run `splitsearch screen --stage {from_stage} --run {from_screen}` first",
                                  columns=("design_id", "design", "passed"))
        survivors = stage[stage["passed"]]
        second = survivors["mode2"] if "mode2" in survivors.columns else pd.Series([None] * len(survivors), index=survivors.index)
        items = [job.for_design(d, m if isinstance(m, str) and m else None) for d, m in zip(survivors["design"], second)]
        settings(job)  # validate the options before any work (a design that cannot be built is a row, not an error)
        results = runner.map(_rows, items, progress) if items else []
    else:  # one design: in this process (the per-step results and plots stay here)
        powertrain, single = estimate_one(job)
        results = [{"rows": [run_row(r, powertrain.design.design_id) for r in single], "summaries": [r.summary for r in single]}]
    table = pd.DataFrame([row for r in results for row in r["rows"]], columns=list(RUN_COLUMNS))
    with report.Generation(job.run_dir) as gen:
        gen.write_table(table, "estimate")
        gen.write_json({"from_screen": str(from_screen) if from_screen else None, "estimates": [s for r in results for s in r["summaries"]]},
                       "estimate")
        if from_screen is None:
            for name, result in zip(job.cycles, single):
                stem = Path(name).stem
                if result.columns:
                    gen.write_frame(result.to_pandas(), f"estimate_trajectory_{stem}")
                    if job.plots:
                        plot_estimate(result, powertrain, gen.folder, f"estimate_{stem}_")
    return table
