"""Sizing and gear-ratio sweep (thesis section 5.2, Appendix C): many DDP runs, content-addressed.

A sweep config names a vehicle file, designs (name, design, mode2), MG ratings (pairs, or a
grid of MG1 with a fixed total, or two grids), PG ratios K1 and K2 (Eq. 5.13, K = R/S), cycles
and the DDP settings. Every point (design x cycle x rating x K1 x K2) is one DDP benchmark
(section 5.1, charge-sustained as the thesis's Figs. 5.3-5.4 by default).

* **Overrides** (:func:`apply_overrides`): the point's ratings and ratios are written into the
  vehicle config (a new frozen pydantic model), with the battery rule below; `splitsearch ddp
  --k1 --k2 --mg1-kw --mg2-kw` uses the same function, so every point can be rerun by hand.
* **Battery rule** ``carry-mg-power`` (default): the pack keeps the vehicle file's modules in
  series and gets the fewest parallel strings with which it carries the machines' summed rated
  power MG1 + MG2 both ways, discharge and charge power limits at least that sum everywhere on
  the battery's SOC window [soc_min, soc_max] and on the DP's SOC grid. The pack mass follows
  (module mass x modules x strings) and is added to the vehicle mass as ``vehicle.py`` does when
  ``mass_includes_components = false``; torque-scaled machines carry their scaled mass too.
  ``fixed`` keeps the vehicle file's pack.
* **Content keys** (:func:`point_key`): sha256 of a canonical JSON of everything that determines
  a point's result: the vehicle config after overrides (component maps replaced by the sha256 of
  their file contents), the design codes, the cycle's name and samples, the DDP grids and options
  (in the config's [ddp]), the charge-sustaining mode and SOC target, the solver constants and
  the package version. One small JSON file per point under ``DIR/points/KEY.json`` (atomic);
  rerunning skips points already there (an error record is retried), ``force`` recomputes.
* **Engines**: in this process (``jobs=1``), a local process pool (``jobs=N``), or
  dask.distributed (``scheduler="tcp://HOST:PORT"`` or ``"local:N"`` for a ``LocalCluster``).
  Points go out in batches; the driver writes each record as its batch completes; a raising point
  is recorded (``status = error``, ``reason``) and the sweep goes on; a batch whose worker died is
  run again (dask ``retries``, a fresh process pool).
* **Merge**: ``DIR/sweep.parquet`` and ``.csv`` hold the config's points in config order (design,
  cycle, rating, K1, K2), read back from the point files, so the table does not depend on the
  engine, the number of workers or on resumption.

The DDP is called through one adapter, :func:`ddp_point`. The config models live in
:mod:`splitsearch.study.sweep_config`, the engines in :mod:`splitsearch.study.sweep_engines`, the
reports in :mod:`splitsearch.study.sweep_report`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import shlex
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
import pandas as pd

from splitsearch import __version__
from splitsearch.design.codes import Design
from splitsearch.dp import Grids, solve
from splitsearch.dp.infeasibility import describe as describe_infeasibility
from splitsearch.config import GEAR_RATIO_RULE, gear_ratio_ok, ratios_for
from splitsearch.errors import ConfigError, OutputError
from splitsearch.powertrain import cycles as cycle_registry
from splitsearch.powertrain.components import BATTERIES, ENGINES, MACHINES
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.powertrain.sizing import BATTERY_RULES, with_mg_ratings
from splitsearch.study import report
from splitsearch.study.pipeline import _check_ddp_memory
from splitsearch.study.sweep_config import MG_KW_RANGE, SweepConfig, SweepSection, grid_values, load_sweep_config
from splitsearch.study.sweep_engines import make_engine
from splitsearch.study.sweep_report import is_report, write_reports
from splitsearch.study.sweep_store import POINTS, point_identity, read_point, sweep_lock

KEY_SCHEMA = 2  # 2: records carry interpolated_mpg. Bump when what goes into a key, or a point record's fields, change
SOC_SPREAD = 0.03  # interpolate: initial SOCs soc_target ± SOC_SPREAD ...
N_TRACES = 5  # ... in this many forward traces (the solver's defaults, stated so they enter the key)



COLUMNS = (
    "design_name", "design", "mode2", "mg1_kw", "mg2_kw", "k1", "k2", "cycle", "feasible", "soc_corrected_mpg",
    "fuel_economy_mpg", "fuel_g", "soc_start", "soc_end", "engine_on_share", "solve_s", "reason", "key",
    "status", "battery_strings", "mass_kg", "infeasible_step", "infeasible_time_s", "binding_constraint", "command",
    "interpolated_mpg",
)


# ----------------------------------------------------------------------------------- overrides
def apply_overrides(config, k1: float | None = None, k2: float | None = None, mg1_kw: float | None = None,
                    mg2_kw: float | None = None, battery: str = "carry-mg-power", k3: float | None = None):
    """A new VehicleConfig with PG ratios K1, K2, K3 (Eq. 5.13) and MG ratings set (pure: ``model_copy``);
    PGs before a K given and not in the file take the file's last K (:func:`splitsearch.config.ratios_for`).

    When an MG rating is given and ``battery == "carry-mg-power"``, the pack's parallel strings
    follow the battery rule (:func:`splitsearch.powertrain.sizing.strings_to_carry` with MG1 + MG2
    rated power; the same rule as the drivability stage's sizing). Raises
    :class:`ConfigError` naming the option, the value and what is allowed.
    """
    for name, value in (("--k1", k1), ("--k2", k2), ("--k3", k3)):
        if value is not None and not (isinstance(value, (int, float)) and gear_ratio_ok(value)):
            raise ConfigError(f"{name} {value!r}: must be {GEAR_RATIO_RULE}")
    lo, hi = MG_KW_RANGE
    for name, value in (("--mg1-kw", mg1_kw), ("--mg2-kw", mg2_kw)):
        if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
            raise ConfigError(f"{name} {value!r}: must be within {lo:g}-{hi:g} kW")
    if battery not in BATTERY_RULES:
        raise ConfigError(f"--battery-rule {battery!r}: allowed: {', '.join(BATTERY_RULES)}")
    update = {}
    if k1 is not None or k2 is not None or k3 is not None:
        n = 3 if k3 is not None else 2
        ratios = ratios_for(config.design.gear_ratios, max(n, len(config.design.gear_ratios)))
        for j, value in enumerate((k1, k2, k3)):
            if value is not None:
                ratios[j] = float(value)
        update["design"] = config.design.model_copy(update={"gear_ratios": ratios})
    return with_mg_ratings(config.model_copy(update=update), mg1_kw, mg2_kw, battery)


# ----------------------------------------------------------------------------------- points and keys
@dataclass(frozen=True)
class SweepPoint:
    design_name: str
    design: str
    mode2: Optional[str]
    mg1_kw: float
    mg2_kw: float
    k1: float
    k2: float
    cycle: str  # as named in the config (shipped name or CSV path)


@dataclass(frozen=True)
class PointTask:
    """Everything a worker needs for one point (no file names but the component maps')."""

    point: SweepPoint
    key: str
    vehicle: object  # VehicleConfig after overrides
    trace: object  # the Cycle (samples travel with the task)
    charge: str
    soc_target: Optional[float]
    command: str


def _component_file_sha256(name_or_path: str, choices: tuple[str, ...]) -> str:
    by_upper = {c.upper(): c for c in choices}
    if str(name_or_path).upper() in by_upper:
        data = resources.files("splitsearch.data").joinpath("components").joinpath(f"{by_upper[str(name_or_path).upper()]}.json").read_bytes()
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ConfigError(f"component file {str(path)!r} not found")
        data = path.read_bytes()
    return hashlib.sha256(data).hexdigest()


def _trace_sha256(trace) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(trace.time_s, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(trace.speed_mps, dtype="<f8").tobytes())
    return h.hexdigest()


def key_document(vehicle, trace, charge: str, soc_target: float | None) -> dict:
    """The canonical inputs of one point (what :func:`point_key` hashes)."""
    doc = vehicle.model_dump(mode="json")
    for section, choices in (("engine", ENGINES), ("mg1", MACHINES), ("mg2", MACHINES), ("battery", BATTERIES)):
        doc[section]["map"] = {"sha256": _component_file_sha256(doc[section]["map"], choices)}
    return {
        "schema": KEY_SCHEMA,
        "splitsearch": __version__,
        "vehicle": doc,
        "cycle": {"name": trace.name, "samples_sha256": _trace_sha256(trace)},
        "charge": charge,
        "soc_target": soc_target,
        "solver": {"soc_spread": SOC_SPREAD, "n_traces": N_TRACES},
    }


def point_key(vehicle, trace, charge: str, soc_target: float | None) -> str:
    """sha256 of the canonical JSON (sorted keys, no spaces) of :func:`key_document`."""
    text = json.dumps(key_document(vehicle, trace, charge, soc_target), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def rerun_command(sweep: SweepSection, point: SweepPoint) -> str:
    """The ``splitsearch ddp`` command that computes this point alone."""
    _shell = lambda text: shlex.quote(str(text))  # noqa: E731
    parts = ["splitsearch ddp", f"--vehicle {_shell(sweep.vehicle)}", f"--cycle {_shell(point.cycle)}",
             f"--design {_shell(point.design)}"]
    if point.mode2:
        parts.append(f"--mode2 {_shell(point.mode2)}")
    parts += [f"--mg1-kw {point.mg1_kw:g}", f"--mg2-kw {point.mg2_kw:g}", f"--k1 {point.k1:g}", f"--k2 {point.k2:g}"]
    if sweep.battery != "carry-mg-power":
        parts.append(f"--battery-rule {sweep.battery}")
    if sweep.end_s is not None:
        parts.append(f"--end {sweep.end_s:g}")
    if sweep.charge != "interpolate":
        parts.append(f"--charge {sweep.charge}")
    if sweep.soc_target is not None:
        parts.append(f"--soc-target {sweep.soc_target:g}")
    if sweep.engine_off is False:
        parts.append("--no-engine-off")
    if sweep.mg1_control is not None:
        parts.append(f"--mg1-control {sweep.mg1_control}")
    return " ".join(parts)


def _base_vehicle(sweep: SweepSection):
    config = load_vehicle_config(Path(sweep.vehicle))
    ddp_update = {k: v for k, v in (("engine_off", sweep.engine_off), ("mg1_control", sweep.mg1_control)) if v is not None}
    if ddp_update:
        config = config.model_copy(update={"ddp": config.ddp.model_copy(update=ddp_update)})
    return config


def _soc_target(sweep: SweepSection, base) -> float:
    """The sweep's SOC target: its own, else the vehicle file's [ddp] soc_final, else the battery's initial SOC."""
    return sweep.soc_target if sweep.soc_target is not None else (base.ddp.soc_final or base.battery.soc_initial)


def _grid_text(grid) -> str:
    return f"{grid.start:g}:{grid.step:g}:{grid.stop:g}"


def sweep_setup(config: SweepConfig) -> list[str]:
    """What a sweep's report states of its setup: vehicle, cycles, charge rule, battery rule, the
    DP's control and grids, and the points' axes (one markdown bullet each)."""
    sweep, base = config.sweep, _base_vehicle(config.sweep)
    d = base.ddp
    target = _soc_target(sweep, base)
    charge = {"interpolate": f"interpolate (thesis Sec. 5.2, Figs. 5.3-5.4: {N_TRACES} traces from SOC {target:g} ± {SOC_SPREAD:g})",
              "hard": f"hard (end SOC within one grid step of {target:g})", "penalty": f"penalty (end SOC {target:g}, weight {d.soc_weight:g})"}
    grids = (f"engine speed {_grid_text(d.engine_speed_rpm)} rpm{' + engine off' if d.engine_off else ''}, SOC {_grid_text(d.soc)}, "
             f"throttle {_grid_text(d.throttle)}" + (f", MG1 torque {_grid_text(d.mg1_torque_nm)} N·m" if d.mg1_control == "torque_grid" else ""))
    ends = f" (first {sweep.end_s:g} s)" if sweep.end_s is not None else ""
    return [f"- vehicle: {base.vehicle.name} (`{sweep.vehicle}`)", f"- cycles: {', '.join(sweep.cycles)}{ends}",
            f"- charge: {charge[sweep.charge]}", f"- battery: {sweep.battery}",
            f"- DP: mg1_control {d.mg1_control}; grid: {grids}",
            f"- MG1/MG2 kW: {', '.join(f'{a:g}/{b:g}' for a, b in config.ratings.values())}",
            f"- K1: {', '.join(f'{k:g}' for k in grid_values(config.ratios.k1))}; K2: {', '.join(f'{k:g}' for k in grid_values(config.ratios.k2))}"]


def plan_sweep(config: SweepConfig) -> list[PointTask]:
    """Every point of the sweep in config order (design, cycle, rating, K1, K2), validated and keyed.

    Validates everything before any work: design codes (and their rank check), cycles, overrides,
    the battery rule, the SOC target against the DP's SOC grid.
    """
    sweep = config.sweep
    base = _base_vehicle(sweep)
    soc_grid = base.ddp.soc.values()
    target = _soc_target(sweep, base)
    if not soc_grid[0] < target < soc_grid[-1]:
        raise ConfigError(f"[sweep.soc_target] {target:g}: must lie inside the SOC grid ({soc_grid[0]:g}, {soc_grid[-1]:g})")
    traces = {}
    for name in sweep.cycles:
        trace = cycle_registry.load(name)
        traces[name] = trace.truncated(sweep.end_s) if sweep.end_s is not None else trace
    ratings, k1s, k2s = config.ratings.values(), grid_values(config.ratios.k1), grid_values(config.ratios.k2)
    tasks, seen = [], {}
    for i, entry in enumerate(config.designs):
        try:  # design codes, the mode pairing, rank check and maps, once per design
            code = Design.parse(entry.design).code
            mode2 = Design.parse(entry.mode2).code if entry.mode2 else None
            with_design = base.model_copy(update={"design": base.design.model_copy(update={"code": code, "mode2": mode2})})
            powertrain = build_powertrain(with_design)
            powertrain.join_mg, powertrain.modes  # noqa: B018 (a dual mode's shift and every mode's matrices, checked now)
        except (ConfigError, ValueError) as exc:
            raise ConfigError(f"[designs.{i}] {entry.name!r}: {exc}") from None
        for cycle_name in sweep.cycles:
            for mg1_kw, mg2_kw in ratings:
                sized = apply_overrides(with_design, mg1_kw=mg1_kw, mg2_kw=mg2_kw, battery=sweep.battery)
                for k1 in k1s:
                    for k2 in k2s:
                        vehicle = apply_overrides(sized, k1=k1, k2=k2)
                        point = SweepPoint(entry.name, code, mode2, mg1_kw, mg2_kw, k1, k2, cycle_name)
                        key = point_key(vehicle, traces[cycle_name], sweep.charge, target)
                        if key in seen:
                            q = seen[key]
                            raise ConfigError(f"[ratings]/[ratios]: the point {entry.name} on {cycle_name} at MG1/MG2 {mg1_kw:g}/{mg2_kw:g} kW, "
                                              f"K1 {k1:g}, K2 {k2:g} is the same DDP run as {q.design_name} at MG1/MG2 {q.mg1_kw:g}/{q.mg2_kw:g} kW, "
                                              f"K1 {q.k1:g}, K2 {q.k2:g}: every point must be different (a value listed twice?)")
                        seen[key] = point
                        tasks.append(PointTask(point, key, vehicle, traces[cycle_name], sweep.charge, target, rerun_command(sweep, point)))
    return tasks


# ----------------------------------------------------------------------------------- the DDP adapter
def ddp_point(vehicle, trace, charge: str, soc_target: float) -> dict:
    """One DDP benchmark (section 5.1) of a vehicle config with its design: the one call into the DP.

    Returns the per-point result fields of the sweep table (SI and mpg; ``reason`` empty when feasible).
    """
    powertrain = build_powertrain(vehicle)
    grids = Grids.from_config(vehicle.ddp)
    bench = solve(powertrain, trace, grids, charge, soc_target, soc_spread=SOC_SPREAD, n_traces=N_TRACES, weight=vehicle.ddp.soc_weight)
    s, frame = bench.summary, bench.trajectory.frame
    feasible = bool(s["feasible"])
    d = s["infeasibility"] or {}
    reason = "" if feasible else (describe_infeasibility(d) if d else "infeasible")
    return {
        "feasible": feasible,
        "soc_corrected_mpg": float(s["soc_corrected_mpg"]) if feasible else float("nan"),
        "interpolated_mpg": float(s["interpolated_mpg"]) if feasible else float("nan"),  # the thesis's Figs. 5.3-5.4 (charge = interpolate)
        "fuel_economy_mpg": float(s["fuel_economy_mpg"]),
        "fuel_g": float(s["fuel_g"]) if feasible else float("nan"),
        "soc_start": float(s["soc_start"]),
        "soc_end": float(s["soc_end"]) if feasible else float("nan"),
        "engine_on_share": float(frame["engine_on"].mean()) if feasible and len(frame) else float("nan"),
        "solve_s": float(s["solve_s"]),
        "reason": reason,
        "mass_kg": float(powertrain.mass_kg),
        "infeasible_step": None if feasible else d.get("step"),
        "infeasible_time_s": None if feasible else d.get("time_s"),
        "binding_constraint": "" if feasible else str(d.get("binding_constraint", "")),
    }


Compute = Callable[[object, object, str, float], dict]


def run_point(task: PointTask, compute: Compute | None = None) -> dict:
    """One point's record; an exception inside the computation becomes ``status = error``."""
    start = time.perf_counter()
    p = task.point
    record = {
        "design_name": p.design_name, "design": p.design, "mode2": p.mode2 or "", "mg1_kw": p.mg1_kw, "mg2_kw": p.mg2_kw,
        "k1": p.k1, "k2": p.k2, "cycle": task.trace.name, "key": task.key,
        "battery_strings": int(task.vehicle.battery.strings), "command": task.command,
    }
    try:
        values = (compute or ddp_point)(task.vehicle, task.trace, task.charge, task.soc_target)
        status = "ok" if values["feasible"] else "infeasible"
    except Exception as exc:  # recorded, the sweep goes on
        values = {"feasible": False, "reason": f"error: {type(exc).__name__}: {exc}", "solve_s": round(time.perf_counter() - start, 2)}
        status = "error"
    record.update(values)
    record["status"] = status
    return {c: record.get(c) for c in COLUMNS}


def run_batch(tasks: Sequence[PointTask], compute: Compute | None = None) -> list[dict]:
    """A batch of points (one task of an engine), in order."""
    return [run_point(task, compute) for task in tasks]


def _lost(task: PointTask, why: str) -> dict:
    p = task.point
    record = {"design_name": p.design_name, "design": p.design, "mode2": p.mode2 or "", "mg1_kw": p.mg1_kw, "mg2_kw": p.mg2_kw,
              "k1": p.k1, "k2": p.k2, "cycle": task.trace.name, "key": task.key, "feasible": False, "status": "error",
              "reason": f"error: {why}", "battery_strings": int(task.vehicle.battery.strings), "command": task.command}
    return {c: record.get(c) for c in COLUMNS}


def submission_order(tasks: list[PointTask]) -> list[PointTask]:
    """The order points are handed to the engine (the table keeps config order whatever it is):
    round robin over the (design, cycle, rating) groups, and in each group the coarse ratio grid
    first (every other K1 and K2), so a sweep stopped early still covers every design and rating."""
    groups: dict = {}
    for task in tasks:
        p = task.point
        groups.setdefault((p.design_name, p.cycle, p.mg1_kw, p.mg2_kw), []).append(task)
    ranked = []
    for members in groups.values():
        k1s = sorted({t.point.k1 for t in members})
        k2s = sorted({t.point.k2 for t in members})
        ranked.append(sorted(members, key=lambda t: (k1s.index(t.point.k1) % 2 + k2s.index(t.point.k2) % 2,)))
    return [group[i] for i in range(max((len(g) for g in ranked), default=0)) for group in ranked if i < len(group)]


def batches_of(tasks: list[PointTask], batch_size: int, workers: int) -> list[list[PointTask]]:
    """Contiguous batches; ``batch_size`` 0 picks about four batches per worker, at most 4 points each."""
    if not tasks:
        return []
    size = batch_size or max(1, min(4, len(tasks) // (4 * max(1, workers))))
    return [tasks[i : i + size] for i in range(0, len(tasks), size)]


# ----------------------------------------------------------------------------------- the driver
Progress = Callable[[int, int, int], None]  # (done, failed, total)


@dataclass
class SweepResult:
    table: pd.DataFrame
    run_dir: Path
    computed: int
    skipped: int
    failed: int
    seconds: float
    engine: str
    files: list = field(default_factory=list)

    def to_pandas(self) -> pd.DataFrame:
        return self.table


def merge(tasks: list[PointTask], run_dir: Path) -> pd.DataFrame:
    """The sweep table: one row per configured point, in config order, from the point files."""
    rows = []
    for task in tasks:
        record = read_point(run_dir, task.key, point_identity(task))
        if record is None:
            record = _lost(task, "not computed")
            record["status"] = "missing"
        # the result is the key's; the name and the rerun command are this config's (another
        # sweep may have computed the same point under another name or vehicle path)
        record.update({"design_name": task.point.design_name, "command": task.command})
        rows.append({c: record.get(c) for c in COLUMNS})
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    for column in ("mg1_kw", "mg2_kw", "k1", "k2", "soc_corrected_mpg", "interpolated_mpg", "fuel_economy_mpg", "fuel_g", "soc_start", "soc_end",
                   "engine_on_share", "solve_s", "mass_kg", "infeasible_time_s"):
        table[column] = pd.to_numeric(table[column], errors="coerce").astype(float)
    table["feasible"] = table["feasible"].astype(bool)
    table["infeasible_step"] = pd.array(table["infeasible_step"], dtype="Int64")
    table["battery_strings"] = pd.array(table["battery_strings"], dtype="Int64")
    for column in ("design_name", "design", "mode2", "cycle", "reason", "key", "status", "binding_constraint", "command"):
        table[column] = table[column].fillna("").astype(str)
    return table


def run_sweep(config: SweepConfig | Path, run_dir: Path, jobs: int | None = None, scheduler: str | None = None,
              force: bool = False, progress: Progress | None = None, compute: Compute | None = None,
              engine=None, reports: bool = True) -> SweepResult:
    """Run (or resume) a sweep into ``run_dir``: point files, ``sweep.{parquet,csv}``, reports.

    Everything is validated before any file is written. ``compute`` replaces the DDP adapter
    (tests inject faults through it); ``engine`` replaces the one chosen by ``jobs``/``scheduler``.
    """
    start = time.perf_counter()
    cfg = load_sweep_config(config) if not isinstance(config, SweepConfig) else config
    engine = engine or make_engine(jobs, scheduler)
    tasks = plan_sweep(cfg)
    for task in {(t.point.design, t.point.mode2, t.point.cycle): t for t in tasks}.values():  # the memory guard per design and cycle
        _check_ddp_memory(task.vehicle.ddp, 2 if task.point.mode2 else 1, task.trace, engine.workers)
    run_dir, new_dir = Path(run_dir), not Path(run_dir).exists()
    run_dir = report.prepare_run_dir(run_dir)
    points_dir = report.prepare_run_dir(run_dir / POINTS)
    with sweep_lock(run_dir):
        return _run_locked(cfg, tasks, run_dir, points_dir, new_dir, engine, force, progress, compute, reports, start)


def _run_locked(cfg, tasks, run_dir, points_dir, new_dir, engine, force, progress, compute, reports, start) -> SweepResult:
    """:func:`run_sweep` under the run folder's sweep lock."""
    for task in tasks:
        place = points_dir / f"{task.key}.json"
        if place.exists() and not place.is_file():
            raise OutputError(f"{str(place)!r} is not a file (the place of a point's record): remove it")
    pending, done = [], 0
    for task in tasks:
        record = None if force else read_point(run_dir, task.key, point_identity(task))
        if record is not None and record.get("status") in ("ok", "infeasible"):
            done += 1
        else:
            pending.append(task)
    skipped, failed, total = done, 0, len(tasks)
    if progress:
        progress(done, failed, total)

    def on_batch(batch, records):
        nonlocal done, failed
        for record in records:
            report.write_json(record, points_dir, record["key"])
            done += 1
            failed += record["status"] == "error"
        if progress:
            progress(done, failed, total)

    if pending:
        try:
            engine.run(batches_of(submission_order(pending), cfg.sweep.batch_size, engine.workers), functools.partial(run_batch, compute=compute),
                       on_batch, lambda batch, why: on_batch(batch, [_lost(task, why) for task in batch]))
        except ConfigError:  # e.g. no scheduler at the address: a folder this call made and nothing put in is removed again
            if new_dir:
                (run_dir / ".sweep.lock").unlink(missing_ok=True)
                for folder in (points_dir, run_dir):
                    try:
                        folder.rmdir()  # only if empty
                    except OSError:
                        pass
            raise
    table = merge(tasks, run_dir)
    seconds = time.perf_counter() - start
    summary = {
        "points": total, "computed": total - skipped, "skipped_existing": skipped,
        "feasible": int(table["feasible"].sum()), "infeasible": int((table["status"] == "infeasible").sum()),
        "errors": int((table["status"] == "error").sum()), "engine": engine.describe(), "seconds": round(seconds, 1),
        "point_solve_s_mean": round(float(table.loc[table["status"] != "error", "solve_s"].mean()), 2) if len(table) else None,
        "vehicle": cfg.sweep.vehicle, "cycles": cfg.sweep.cycles, "charge": cfg.sweep.charge, "battery_rule": cfg.sweep.battery,
        "splitsearch": __version__,
    }
    # the table, the reports and the summary as one generation: a kill leaves the old set or the new
    # one, never a mix; files of an earlier sweep in this folder that this one does not write are removed
    with report.Generation(run_dir) as gen:
        gen.write_table(table, "sweep")
        written = write_reports(table, gen.folder, setup=sweep_setup(cfg)) if reports else []
        gen.update_summary("sweep", summary)
        mine = {p.name for p in gen.folder.iterdir()}
        gen.remove([p.name for p in run_dir.iterdir() if p.name not in mine and p.is_file() and is_report(p.name)])
    files = [run_dir / n for n in ("sweep.parquet", "sweep.csv")] + [run_dir / Path(p).name for p in written]
    return SweepResult(table, run_dir, total - skipped, skipped, summary["errors"], seconds, engine.describe(), files)
