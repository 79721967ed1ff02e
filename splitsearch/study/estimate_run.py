"""The library twin of ``splitsearch estimate``: the fuel estimator (:mod:`splitsearch.study.estimate`)
of one design or every survivor of a screening run, on one or more cycles, into a run folder."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from splitsearch.design.codes import Design
from splitsearch.design.pg_space import canonical_pair
from splitsearch.errors import ConfigError, InputTableError, SplitsearchError
from splitsearch.memory import check_memory, estimate_bytes
from splitsearch.parallel import make_runner, workers
from splitsearch.powertrain import cycles
from splitsearch.powertrain.sizing import with_mg_ratings
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.screen.registry import STAGE_NAMES
from splitsearch.sim.ecms import fuel_factor_g_per_j
from splitsearch.study import report
from splitsearch.study.estimate import TABLE_COLUMNS, EstimateResult, estimate
from splitsearch.study.estimate_options import DEFAULT_ENGINE_SPEED_STEP_RPM, DEFAULT_MG1_TORQUE_STEP_NM, DEFAULT_THROTTLE_STEP, EstimateGrid, step_pairs
from splitsearch.study.pipeline import load_cycle
from splitsearch.study.plots import plot_estimate

RUN_COLUMNS = ("design_id", *TABLE_COLUMNS, "infeasible_step", "binding_limit", "soc_min", "soc_max", "soc_window_ok", "mode_changes",
               "engine_starts", "distance_m", "design_as_given")
# the files an estimate run owns in its folder (a new run replaces all of them: no mix of two runs)
OWNED_PATTERNS = ("estimate.parquet", "estimate.csv", "estimate.json", "estimate_trajectory_*.parquet", "estimate_*_trace.png",
                  "estimate_*_engine_map.png")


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


def settings(job: EstimateJob, n_modes: int = 1, n_workers: int = 1):
    """(vehicle config, grid, start SOC, cycles) of a job, validated: everything but the design; the
    option table of ``n_modes`` modes checked against the memory limit before anything is allocated."""
    if not job.cycles:
        raise ConfigError("--cycles: give at least one cycle")
    cycles.check_distinct(job.cycles)
    config = _config(job)
    grid = EstimateGrid.from_section(config.ddp, job.engine_speed_step_rpm, job.throttle_step, job.mg1_torque_step_nm, job.engine_off)
    soc = job.soc_start if job.soc_start is not None else (config.ddp.soc_final or config.battery.soc_initial)
    if not (isinstance(soc, (int, float)) and config.battery.soc_min <= soc <= config.battery.soc_max):
        raise ConfigError(f"--soc-start {soc!r}: must lie in the battery's SOC window [{config.battery.soc_min:g}, {config.battery.soc_max:g}]")
    traces = [load_cycle(name, job.end_s) for name in job.cycles]
    _check_memory(job, grid, traces, n_modes, n_workers)
    return config, grid, float(soc), traces


def _check_memory(job: EstimateJob, grid: EstimateGrid, traces, n_modes: int, n_workers: int) -> None:
    """The option table's memory (:func:`splitsearch.memory.estimate_bytes`) before it is built, naming the grid options."""
    pairs = max(len(step_pairs(t.speed_at(t.time_s[0] + np.arange(int(np.floor(t.duration_s + 1e-9)) + 1)))[0]) for t in traces)
    options = n_modes * grid.options_per_mode
    check_memory(estimate_bytes(pairs, options, n_workers),
                 f"the estimate's option table ({options} options per step from --engine-speed-step-rpm {job.engine_speed_step_rpm:g}, "
                 f"--throttle-step {job.throttle_step:g}, --mg1-torque-step-nm {job.mg1_torque_step_nm:g}, x {pairs} distinct steps, "
                 f"{n_workers} worker(s))")


def estimate_one(job: EstimateJob) -> tuple[object, list[EstimateResult]]:
    """(powertrain, the estimate of the job's design on each of its cycles)."""
    powertrain, grid, soc, traces = prepared(job)
    factor = fuel_factor_g_per_j(powertrain)
    return powertrain, [estimate(powertrain, trace, grid, soc, fuel_factor=factor) for trace in traces]


def identity(design: str | None, mode2: str | None) -> dict:
    """The design's canonical code (PGs in canonical order, :func:`splitsearch.design.pg_space.canonical_pair`;
    its second mode's PGs in the same order), its id (as the enumerate table's: tables join on it) and the
    code as given when it differs."""
    first, second = canonical_pair(design, mode2)
    given = Design.parse(design).code
    return {"design_id": first.design_id, "design": first.code, "mode2": second.code if second is not None else None,
            "design_as_given": given if given != first.code else None}


def run_row(result: EstimateResult, design: str | None = None, mode2: str | None = None) -> dict:
    """One row of ``estimate.csv``: the summary's figures under the design's canonical code and id (:func:`identity`)."""
    s = result.summary
    return {**{k: s.get(k) for k in RUN_COLUMNS}, **identity(design or s["design"], mode2 if design else s["mode2"])}


def _rows(job: EstimateJob) -> dict:
    """One design's rows and summaries (module-level: sent to worker processes); a design that cannot
    be built (e.g. singular at the gear ratios) gets infeasible rows with the reason."""
    try:
        powertrain, results = estimate_one(job)
    except SplitsearchError as exc:
        vehicle = _config(job).vehicle.name
        rows = [{**{k: None for k in RUN_COLUMNS}, **identity(job.design, job.mode2), "vehicle": vehicle, "cycle": load_cycle(name, job.end_s).name,
                 "feasible": False, "balanced": False, "seconds": 0.0, "reason": f"cannot build the powertrain: {exc}"} for name in job.cycles]
        return {"rows": rows, "summaries": rows}
    return {"rows": [run_row(r, job.design, job.mode2) for r in results], "summaries": [r.summary for r in results]}


def last_stage(run_dir: Path) -> str:
    """The last screening stage (pipeline order) whose table the run folder holds; :class:`ConfigError` naming
    the tables present when there is none."""
    report.recover(run_dir)
    present = [name for name in STAGE_NAMES if (Path(run_dir) / f"{name}.parquet").is_file()]
    if not present:
        there = sorted(p.stem for p in Path(run_dir).glob("*.parquet")) if Path(run_dir).is_dir() else []
        raise ConfigError(f"--from-screen {str(run_dir)!r}: no stage table ({', '.join(STAGE_NAMES)}) in it"
                          + (f" (it has {', '.join(there)})" if there else "") + "; run `splitsearch screen` first")
    return present[-1]


def survivors_of(from_screen: Path, from_stage: str) -> pd.DataFrame:
    """The passed rows of a stage table, validated as ``screen`` validates its input (:func:`report.read_table`:
    columns, a boolean ``passed``, no repeated id) and further: every code parses, and no design (canonical
    code and second mode) appears twice; :class:`InputTableError` naming the table, the row and the code."""
    if from_stage not in STAGE_NAMES:
        raise ConfigError(f"--from-stage {from_stage!r}: allowed: {', '.join(STAGE_NAMES)}")
    stage = report.read_table(Path(from_screen), from_stage, hint=f"run `splitsearch screen --stage {from_stage} --run {from_screen}` first",
                              columns=("design_id", "design", "passed"))
    survivors = stage[stage["passed"]]
    path = Path(from_screen) / f"{from_stage}.parquet"
    second = survivors["mode2"] if "mode2" in survivors.columns else pd.Series([None] * len(survivors), index=survivors.index)
    seen: dict = {}
    for row, design, mode2 in zip(survivors.index, survivors["design"], second):
        mode2 = mode2 if isinstance(mode2, str) and mode2 else None
        try:
            key = tuple(identity(design, mode2)[k] for k in ("design", "mode2"))
        except SplitsearchError as exc:
            raise InputTableError(f"input table {str(path)!r}, row {row}: {exc}") from None
        if key in seen:
            raise InputTableError(f"input table {str(path)!r}: rows {seen[key]} and {row} are the same design {key[0]!r}"
                                  + (f" / {key[1]!r}" if key[1] else "") + "; rerun the stage that wrote it")
        seen[key] = row
    return pd.DataFrame({"design": survivors["design"], "mode2": [m if isinstance(m, str) and m else None for m in second]})


def estimate_run(job: EstimateJob, from_screen: Path | None = None, jobs: int = 1, progress=None, from_stage: str | None = None) -> pd.DataFrame:
    """The estimate of one design (``job.design``) or of every survivor of ``from_screen``'s
    ``from_stage`` table (default: the last stage present, :func:`last_stage`; with its second mode
    where the table has one: mode-shift and later), on every cycle of the job. Validates before
    writing, then writes ``estimate.{parquet,csv}`` (one row per design and cycle), ``estimate.json``
    (the summaries) and, for one design, ``estimate_trajectory_<cycle>.parquet`` (one row per step)
    and its plots into ``job.run_dir``, replacing every estimate file of an earlier run there
    (:data:`OWNED_PATTERNS`) in one commit. The table does not depend on ``jobs``; ``table.attrs``
    holds ``written`` (the files written) and ``from_stage``."""
    runner = make_runner(jobs)
    if from_screen is not None:
        from_stage = from_stage or last_stage(Path(from_screen))
        survivors = survivors_of(Path(from_screen), from_stage)
        items = [job.for_design(d, m) for d, m in zip(survivors["design"], survivors["mode2"])]
        settings(job, 2 if survivors["mode2"].notna().any() else 1, workers(jobs))  # validate before any work (a design that cannot be built is a row)
        results = runner.map(_rows, items, progress) if items else []
    else:  # one design: in this process (the per-step results and plots stay here)
        powertrain, single = estimate_one(job)
        results = [{"rows": [run_row(r, job.design or powertrain.design.code, job.mode2 if job.design else (powertrain.mode2.code if powertrain.mode2 else None))
                             for r in single], "summaries": [r.summary for r in single]}]
    table = pd.DataFrame([row for r in results for row in r["rows"]], columns=list(RUN_COLUMNS))
    with report.Generation(job.run_dir) as gen:
        written = gen.write_table(table, "estimate")
        written.append(gen.write_json({"from_screen": str(from_screen) if from_screen else None, "from_stage": from_stage if from_screen else None,
                                       "estimates": [s for r in results for s in r["summaries"]]}, "estimate"))
        if from_screen is None:
            for name, result in zip(job.cycles, single):
                stem = Path(name).stem
                if result.columns:
                    written.append(gen.write_frame(result.to_pandas(), f"estimate_trajectory_{stem}"))
                    if job.plots:
                        written += plot_estimate(result, powertrain, gen.folder, f"estimate_{stem}_") or []
        gen.remove([p.name for pattern in OWNED_PATTERNS for p in gen.run_dir.glob(pattern)])
    table.attrs.update(written=[gen.path(Path(p).name) for p in written], from_stage=from_stage if from_screen else None)
    return table
