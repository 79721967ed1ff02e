"""Library twins of the CLI commands: each reads and writes a run folder via :mod:`splitsearch.study.report`."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import get_args

import numpy as np
import pandas as pd
import sympy as sp

from splitsearch.design.catalog import identify
from splitsearch.design.codes import Design, D_to_text, gear_substitutions
from splitsearch.design.model import ev_speed_matrix, mechanical_points, mg_speed_matrix
from splitsearch.design.rank import check_design
from splitsearch.design.pg_space import check_pgs
from splitsearch.design.space import enumerate_designs, space_summary
from splitsearch.design.space_table import design_tables
from splitsearch.dp import TABLE_COLUMNS as DDP_COLUMNS
from splitsearch.dp import CHARGE_METHODS, DDPResult, Grids, solve
from splitsearch.dp.infeasibility import describe as describe_infeasibility
from splitsearch.errors import ConfigError, SingularDesignError, SplitsearchError
from splitsearch.memory import check_memory, ddp_bytes, launch_bytes
from splitsearch.parallel import WithProgress, make_runner, workers
from splitsearch.powertrain.sizing import with_mg_ratings
from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import DPGridSection, build_powertrain, load_vehicle_config
from splitsearch.screen.criteria import load_criteria
from splitsearch.screen.drivability import launch_info
from splitsearch.screen.registry import PREVIOUS, STAGE_NAMES, STEPS, get_stage
from splitsearch.sim import SimulationResult, sdp, simulate
from splitsearch.sim.factory import check_controller_options, make_controller
from splitsearch.study import report
from splitsearch.study.jobs import DDPJob, SimulationJob, regrid
from splitsearch.study.plots import plot_funnel

STAGES = STAGE_NAMES  # the registry's names, in pipeline order
BASE_COLUMNS = ("design_id", "design", "kind", "mirror")
# what a stage passes on besides the design: a second mode and its mechanical points (after the
# mode-shift stage), so a later drivability stage launches dual-mode and the finalists keep them
CARRIED_COLUMNS = ("mode2", "mp_mode1", "mp_mode2", "published")
REQUIRED_COLUMNS = ("design_id", "design", "kind")  # what a stage reads from its input table


def enumerate_run(run_dir: Path, pgs: int = 2) -> tuple[pd.DataFrame, dict]:
    """Enumerate the design space (section 4.1) into ``run_dir/enumerate.{parquet,csv}``.

    Three PGs (issue 16): the space of permanent connections, with its rank stage (two-DOF for
    generic K and the power split, decided exactly) run at once: ``enumerate.*`` and ``rank.*``
    (the columns of the two-PG rank table), the counts per step in ``summary.json``."""
    if check_pgs(pgs) == 3:
        return _enumerate_three_pg(run_dir)
    run_dir = report.prepare_run_dir(run_dir)
    start = time.perf_counter()
    table = enumerate_designs(pgs)
    summary = space_summary(table)
    summary["seconds"] = round(time.perf_counter() - start, 3)
    with report.Generation(run_dir) as gen:
        gen.write_table(table, "enumerate")
        gen.update_summary("enumerate", summary)
        _drop_downstream(gen)
    return table, summary


DOWNSTREAM_TABLES = (*STAGE_NAMES, "clutched", "modes")  # built on an enumeration: a new one replaces them
DOWNSTREAM_KEYS = (*STAGE_NAMES, "clutches", "funnel", "screening_criteria")


def _drop_downstream(gen: report.Generation) -> None:
    """A new enumeration replaces the run folder's screening: the stage tables, their summary
    entries and the funnel of the earlier one go with its commit (those this generation writes stay)."""
    gen.remove([f"{name}.{ext}" for name in DOWNSTREAM_TABLES for ext in ("parquet", "csv")] + ["funnel.png"], DOWNSTREAM_KEYS)


def _enumerate_three_pg(run_dir: Path) -> tuple[pd.DataFrame, dict]:
    run_dir = report.prepare_run_dir(run_dir)
    start = time.perf_counter()
    table, rank, summary = design_tables(3)
    info = _stage_info(rank, summary["seconds"]["rank_and_power_split"], 1, "enumerate")
    info.update({k: summary[k] for k in ("two_dof", "power_split", "reasons", "singular_at_screening_K", "screening_K")})
    info["passed_but_singular_at_some_ratios"] = int((rank.loc[rank["passed"], "singular_when"] != "").sum())
    with report.Generation(run_dir) as gen:
        gen.write_table(table, "enumerate")
        gen.write_table(rank, "rank")
        _drop_downstream(gen)
        summary["seconds"]["total_with_writing"] = round(time.perf_counter() - start, 3)
        gen.update_summary("enumerate", summary)
        gen.update_summary("rank", info)
        gen.update_summary("funnel", funnel_rows(gen.summary()))
    return table, summary


@dataclass
class ScreenResult:
    """The last stage's table and its summary entry; unpacks as ``(table, info)``."""

    stage: str
    table: pd.DataFrame
    info: dict
    run_dir: Path

    def to_pandas(self) -> pd.DataFrame:
        return self.table

    @property
    def survivors(self) -> pd.DataFrame:
        return self.table[self.table["passed"]]

    def plot(self, path: Path | None = None) -> Path:
        """The screening funnel so far (``funnel.png`` in the run folder by default)."""
        return plot_funnel(funnel(self.run_dir), Path(path) if path else self.run_dir / "funnel.png")

    def __iter__(self):
        return iter((self.table, self.info))


def check_launch_memory(criteria, jobs: int) -> None:
    """Refuse a drivability launch grid (criteria's engine speed x throttle x MG1 torque) whose workers
    would need more memory than the limit (:func:`splitsearch.memory.check_memory`)."""
    c = criteria.drivability
    n = (c.engine_speed_rpm.count, c.throttle.count, c.mg1_torque_nm.count)
    check_memory(launch_bytes(*n, workers(jobs)), f"the drivability launch grid ({' x '.join(map(str, n))} inputs per sample, {workers(jobs)} worker(s))")


def screen_run(
    run_dir: Path,
    stage: str = "rank",
    jobs: int = 1,
    config: Path | None = None,
    from_stage: str | None = None,
    progress=None,
) -> ScreenResult:
    """Run one screening stage (or ``all`` in order) on a run folder.

    Each stage reads the survivors of the previous stage (``from_stage`` to start from an earlier
    table; ``enumerate`` means every design) and writes ``STAGE.{parquet,csv}`` with every
    design it examined; ``summary.json`` gets the stage's counts, the criteria and their hash,
    and the funnel. ``progress(stage, done, total, source)``: called with done = 0 before a stage
    starts (its designs and the table they come from), then as designs are done.
    """
    runner = make_runner(jobs)  # validates jobs before any file is touched
    stages = [get_stage(name) for name in (STAGE_NAMES if stage == "all" else [stage])]
    first = stages[0].name
    source = from_stage or PREVIOUS[first]
    if source not in STEPS or source == first:
        allowed = ", ".join(s for s in STEPS if s != first)
        raise ConfigError(f"--from {source!r}: must be another step than {first} ({allowed})")
    criteria = load_criteria(config) if any(s.needs_criteria for s in stages) else None
    if criteria is not None and any(s.name == "drivability" for s in stages):
        check_launch_memory(criteria, jobs)
    table_in = report.read_table(run_dir, source, hint=f"run `splitsearch {'enumerate' if source == 'enumerate' else 'screen --stage ' + source} --run {run_dir}` first",
                                 columns=REQUIRED_COLUMNS if source == "enumerate" else (*REQUIRED_COLUMNS, "passed"))
    run_dir = report.prepare_run_dir(run_dir)
    done = []
    for spec in stages:
        designs = table_in if source == "enumerate" else table_in[table_in["passed"]]
        keep = BASE_COLUMNS + (CARRIED_COLUMNS if spec.name != "mode-shift" else ())
        designs = designs[[c for c in keep if c in designs.columns]].reset_index(drop=True)
        start = time.perf_counter()
        if progress is not None:
            progress(spec.name, 0, len(designs), source)
        reporting = WithProgress(runner, lambda d, n, name=spec.name, src=source: progress(name, d, n, src)) if progress is not None else runner
        table = spec.run(designs, criteria, reporting)
        info = _stage_info(table, time.perf_counter() - start, jobs, source)
        if spec.name == "rank":
            info["passed_but_singular_at_some_ratios"] = int((table.loc[table["passed"], "singular_when"] != "").sum())
        if spec.name == "drivability":
            info["launch"] = launch_info(criteria)
            info.update(sizing_info(table))
        if criteria is not None and spec.needs_criteria:
            info["criteria_hash"] = criteria.digest()
        done.append((spec.name, table, info))
        table_in, source = table, spec.name
    # every stage run here, its summary entries and the funnel: one generation (report.Generation)
    with report.Generation(run_dir) as gen:
        for name, stage_table, stage_info in done:
            gen.write_table(stage_table, name)
            gen.update_summary(name, stage_info)
        if criteria is not None:
            gen.update_summary("screening_criteria", {"hash": criteria.digest(), "file": str(config) if config else "(defaults)", **criteria.model_dump()})
        rows = funnel_rows(gen.summary())
        gen.update_summary("funnel", rows)
        named = (f"vehicle {Path(criteria.vehicle).name}, {criteria.drivability.power_kw:g} kW launch to {criteria.drivability.final_speed_mph:g} mph "
                 f"in {criteria.drivability.duration_s:g} s, K = {criteria.ratios_for(_n_pgs(table))}, criteria {criteria.digest()}") if criteria is not None else "rank check only"
        plot_funnel(rows, gen.folder / "funnel.png", named)
    return ScreenResult(stages[-1].name, table, info, run_dir)


def _n_pgs(table: pd.DataFrame) -> int:
    """The most PGs of a stage table's designs (a code's first group has one character per PG); 2 for an empty table."""
    return max((len(str(code).split()[0]) for code in table["design"] if str(code).split()), default=2)


def sizing_info(table: pd.DataFrame) -> dict:
    """A sized drivability table's count of designs that pass the launch once their machines are
    sized (a finite ``required_mg_kw``) and the range of those ratings (kW); {} without sizing."""
    if "required_mg_kw" not in table.columns:
        return {}
    need = table["required_mg_kw"].astype(float)
    need = need[np.isfinite(need)]
    return {"sized": int(len(need))} | ({"sized_kw": [float(need.min()), float(need.max())]} if len(need) else {})


def _stage_info(table: pd.DataFrame, seconds: float, jobs: int, source: str) -> dict:
    return {
        "in": int(len(table)),
        "passed": int(table["passed"].sum()) if len(table) else 0,
        "from": source,
        "by_kind": {
            kind: {"in": int(len(group)), "passed": int(group["passed"].sum())}
            for kind, group in table.groupby("kind", sort=True)
        } if len(table) else {},
        "seconds": round(seconds, 3),
        "jobs": jobs,
    }


def funnel(run_dir: Path) -> list[dict]:
    """Designs in and out of each step run so far (from summary.json), in the order they ran."""
    return funnel_rows(report.read_summary(run_dir))


def funnel_rows(summary: dict) -> list[dict]:
    """:func:`funnel` from a summary dict: each stage follows the step it read (``from``), so a run in
    another order than the thesis's (the main job runs drivability last) reads top to bottom as it
    ran; stages not on that chain follow in pipeline order."""
    rows = []
    if "enumerate" in summary:
        rows.append({"stage": "enumerate", "in": summary["enumerate"]["total_found"], "passed": summary["enumerate"]["total_found"]})
    present = [name for name in STAGE_NAMES if name in summary]
    ordered, current = [], "enumerate"
    while True:
        nxt = next((n for n in present if n not in ordered and summary[n].get("from") == current), None)
        if nxt is None:
            break
        ordered.append(nxt)
        current = nxt
    for name in ordered + [n for n in present if n not in ordered]:
        rows.append({"stage": name, "in": summary[name]["in"], "passed": summary[name]["passed"], "from": summary[name].get("from", "")}
                    | {k: summary[name][k] for k in ("sized", "sized_kw") if k in summary[name]})  # drivability's sizing, for the plot
    return rows


def describe_design(code: str, ratios: list[float]) -> dict:
    """What ``splitsearch show`` prints: D, kinematic relations (4.8), mechanical points, rank verdict."""
    design = Design.parse(code)
    ratios = list(ratios)[: design.n_pgs]
    subs = gear_substitutions(design, ratios)
    D = design.D_kinematic()
    rank = check_design(design)
    out: dict = {
        "design": design.code,
        "kind": design.kind,
        "n_pgs": design.n_pgs,
        "gear_ratios_K": [float(k) for k in ratios],
        "D_rules_1_4": D_to_text(design.D_full()),
        "D": D_to_text(design.D()),
        "D_at_K": D_to_text(design.D().subs(subs)),
        "rank_passed": rank["passed"],
        "rank_reason": rank["reason"],
        "singular_when": rank["singular_when"],
        "published": [f"{p.name} ({p.source}), mode {m}" for p, m in identify(design.code)],
    }
    w_e, w_out, w_mg1, w_mg2 = sp.symbols("w_e w_out w_MG1 w_MG2")
    relations, relations_at_k = {}, {}
    try:
        N = mg_speed_matrix(D)
        for i, name in enumerate(("w_MG1", "w_MG2")):
            rhs = sp.factor(N[i, 0]) * w_e + sp.factor(N[i, 1]) * w_out
            relations[name] = str(rhs)
            relations_at_k[name] = str(sp.nsimplify(N[i, 0].subs(subs)) * w_e + sp.nsimplify(N[i, 1].subs(subs)) * w_out)
    except SingularDesignError as exc:
        relations["error"] = str(exc)
    try:
        Nev = ev_speed_matrix(D)
        for i, name in enumerate(("w_e", "w_out")):
            relations[name] = str(sp.factor(Nev[i, 0]) * w_mg1 + sp.factor(Nev[i, 1]) * w_mg2)
    except SingularDesignError:
        pass
    out["kinematics_eq_4_8_4_9"] = relations
    out["kinematics_at_K"] = relations_at_k
    try:
        mp = mechanical_points(design, ratios)
        out["mechanical_points"] = {
            "MG1_standstill": None if mp.mg1 is None else str(mp.mg1),
            "MG2_standstill": None if mp.mg2 is None else str(mp.mg2),
        }
        out["mechanical_points_float"] = dict(zip(("MG1_standstill", "MG2_standstill"), mp.as_floats()))
    except SingularDesignError as exc:
        out["mechanical_points"] = {"error": f"singular at these gear ratios: {exc}"}
    return out


def load_cycle(cycle: str, end_s: float | None):
    """A shipped or user cycle, cut at ``end_s`` when given."""
    if end_s is not None and not (math.isfinite(end_s) and end_s > 0):
        raise ConfigError(f"--end {end_s}: must be a finite time > 0 s")
    trace = cycles.load(cycle)
    return trace if end_s is None else trace.truncated(end_s)


def _soc_target(soc_target, section, config, grids) -> float:
    """The DP's target/initial SOC: the argument, else [ddp] soc_final, else the battery's initial SOC."""
    target = soc_target if soc_target is not None else (section.soc_final or config.battery.soc_initial)
    if not grids.soc[0] < target < grids.soc[-1]:
        raise ConfigError(f"--soc-target {target}: must lie inside the SOC grid ({grids.soc[0]:g}, {grids.soc[-1]:g})")
    return target


def simulate_run(job: SimulationJob, progress=None) -> dict:
    """Forward-looking simulation (chapter 2): validates every input before anything is written,
    then writes ``simulate.parquet`` (time series), ``simulate.json`` (summary, energy audit,
    powertrain) and the ``simulate_*.png`` plots into ``job.run_dir``."""
    config = load_vehicle_config(job.vehicle) if not hasattr(job.vehicle, "ddp") else job.vehicle  # a file, or a config (CLI overrides)
    controller = job.controller or config.controller.type
    trace = load_cycle(job.cycle, job.end_s)  # the options in the order given: a cycle typo is named before a missing design
    tune_trace = load_cycle(job.tune_equivalence, None) if job.tune_equivalence else None
    powertrain = build_powertrain(config, job.design, job.mode2)
    if job.step_s is not None and not 0 < job.step_s <= 1:
        raise ConfigError(f"--step {job.step_s}: must be in (0, 1] s")
    if job.policy is not None and not Path(job.policy).is_file():
        raise ConfigError(f"--policy {job.policy}: no such file")
    check_controller_options(controller, job.policy, job.equivalence_factor, tune_trace)
    if controller == "sdp" and job.policy is None:
        sdp.check_size(powertrain)
    run_dir = report.prepare_run_dir(job.run_dir)
    system, record = make_controller(powertrain, controller, run_dir, job.policy, job.equivalence_factor, tune_trace, job.step_s)
    start = time.perf_counter()
    result: SimulationResult = simulate(powertrain, trace, system, job.step_s, progress)
    info = {
        "summary": result.summary,
        "energy_audit": result.audit,
        "powertrain": powertrain.describe(),
        "vehicle_file": str(job.vehicle) if not hasattr(job.vehicle, "ddp") else "(vehicle file with command-line overrides)",
        "controller": controller,
        "controller_record": record,
        "seconds": round(time.perf_counter() - start, 2),
    }
    with report.Generation(run_dir) as gen:
        if job.plots:
            info["plots"] = [str(gen.path(p.name)) for p in result.plot(gen.folder)]
        gen.write_frame(result.to_pandas(), "simulate")
        gen.write_json(info, "simulate")
    return info


def ddp_run(job: DDPJob, progress=None) -> DDPResult:
    """DDP fuel benchmark of one design (section 5.1); validates before writing ``ddp.*`` into ``job.run_dir``."""
    bench = _ddp_solve(job, progress, validate_only=False, before_writing=lambda: report.prepare_run_dir(job.run_dir))
    run_dir = Path(job.run_dir)
    summary = bench.summary
    with report.Generation(run_dir) as gen:
        gen.remove(_ddp_outputs(run_dir), ["ddp"])  # a `ddp --from-screen` run's files here go (those written now stay)
        if job.plots and len(bench.trajectory.frame):
            summary["plots"] = [str(gen.path(p.name)) for p in bench.plot(gen.folder)]
        gen.write_table(pd.DataFrame([ddp_row(bench)], columns=list(DDP_TABLE_COLUMNS)), "ddp")
        gen.write_frame(bench.to_pandas(), "ddp_trajectory")
        gen.write_json(summary, "ddp")
    return bench


def _ddp_outputs(run_dir: Path) -> list[str]:
    """The files of the run folder a DDP run writes, one design's (``ddp.*``, ``ddp_trajectory.parquet``,
    ``ddp_*.png``) or a screening run's (``ddp.*``, ``ddp_trajectory_<design_id>.parquet``): the next
    DDP run into the folder replaces them all, so a reader never mixes two runs."""
    found = [p.name for pattern in ("ddp_trajectory_*.parquet", "ddp_*.png") for p in Path(run_dir).glob(pattern)]
    return ["ddp.parquet", "ddp.csv", "ddp.json", "ddp_trajectory.parquet", *sorted(found)]


def _ddp_solve(job: DDPJob, progress=None, validate_only: bool = False, before_writing=None, n_workers: int = 1):
    """Build the powertrain, grids and cycle of ``job`` (every input validated), then solve."""
    if job.charge not in CHARGE_METHODS:
        raise ConfigError(f"--charge {job.charge!r}: allowed: {', '.join(CHARGE_METHODS)}")
    trace = load_cycle(job.cycle, job.end_s)
    powertrain, config, section, grids = _ddp_setup(job, trace, n_workers)
    target = _soc_target(job.soc_target, section, config, grids)
    if validate_only:
        return None
    if before_writing is not None:
        before_writing()
    return solve(powertrain, trace, grids, job.charge, target, weight=section.soc_weight, progress=progress)


def _ddp_setup(job: DDPJob, trace=None, n_workers: int = 1):
    config = load_vehicle_config(job.vehicle) if not hasattr(job.vehicle, "ddp") else job.vehicle
    if job.mg1_kw is not None or job.mg2_kw is not None:
        config = with_mg_ratings(config, job.mg1_kw, job.mg2_kw, job.battery_rule)
    updates = {k: v for k, v in (("mode_rule", job.mode_rule), ("mg1_control", job.mg1_control)) if v is not None}
    for key, value in updates.items():
        allowed = get_args(DPGridSection.model_fields[key].annotation)  # the [ddp] field's Literal choices
        if value not in allowed:
            raise ConfigError(f"--{key.replace('_', '-')} {value!r}: allowed: {', '.join(allowed)}")
    if updates:
        config = config.model_copy(update={"ddp": config.ddp.model_copy(update=updates)})
    powertrain = build_powertrain(config, job.design, job.mode2)
    section = config.ddp if job.engine_off is None else config.ddp.model_copy(update={"engine_off": job.engine_off})
    if job.grid_steps:
        section = section.model_copy(update={k: regrid(getattr(section, k), k, v) for k, v in job.grid_steps.items()})
    if trace is not None:
        _check_ddp_memory(section, len(powertrain.designs), trace, n_workers)
    return powertrain, config, section, Grids.from_config(section)


def _check_ddp_memory(section, n_modes: int, trace, n_workers: int) -> None:
    """The memory guard (:mod:`splitsearch.memory`) on the DP's grids, before any is allocated."""
    n_on, n_soc, n_thr, n_mg1 = (getattr(section, k).count for k in ("engine_speed_rpm", "soc", "throttle", "mg1_torque_nm"))
    n_states = n_on + (1 if section.engine_off else 0)
    candidates = n_modes * n_states * n_thr * (n_on if section.mg1_control == "next_speed" else n_mg1)
    n_steps = int(trace.duration_s)
    check_memory(ddp_bytes(n_steps, n_modes, n_states, n_soc, candidates, n_workers, grid_points=n_on + n_soc + n_thr + n_mg1),
                 f"the DDP ({n_steps} steps, {n_modes} mode(s) x {n_states} engine states x {n_soc} SOC points, "
                 f"{candidates} candidates per step, {n_on + n_soc + n_thr + n_mg1:,} grid points in all, {n_workers} worker(s))")


def _ddp_one(job: DDPJob) -> dict:
    """One survivor's DDP (module-level: sent to worker processes)."""
    bench = _ddp_solve(job)
    return {"row": ddp_row(bench), "trajectory": bench.to_pandas()}


DDP_TABLE_COLUMNS = ("design_id", *DDP_COLUMNS, "reason", "infeasibility")


def ddp_row(bench: DDPResult) -> dict:
    """One row of ``ddp.csv``: ``design_id`` (the trajectory files are named by it), the benchmark's
    figures, and for an infeasible design empty fuel figures (not 0 g) with the reason."""
    row = {"design_id": bench.powertrain.design.design_id, **bench.row(), "reason": "", "infeasibility": ""}
    d = bench.summary["infeasibility"]
    if not bench.feasible:
        row.update(fuel_g=float("nan"), fuel_economy_mpg=float("nan"), soc_corrected_mpg=float("nan"))
        if d:
            row["reason"] = f"cannot follow the cycle: {describe_infeasibility(d)}"
            row["infeasibility"] = json.dumps(d)
    return row


def ddp_screen_run(job: DDPJob, screen_dir: Path, jobs: int = 1, progress=None) -> pd.DataFrame:
    """DDP of every survivor of a screening run (``mode-shift`` survivors with their second
    modes), in parallel; writes ``job.run_dir/ddp.{parquet,csv}`` and one trajectory per design.
    ``progress(fraction)`` after each design."""
    runner = make_runner(jobs, pool=True)  # a DDP worker outgrows loky's memory-leak check
    shift = report.read_table(screen_dir, "mode-shift", hint=f"run `splitsearch screen --stage all --run {screen_dir}` first",
                              columns=("design_id", "design", "mode2", "passed"))
    survivors = shift[shift["passed"]]
    items = [job.for_design(r["design"], r["mode2"] or None) for _, r in survivors.iterrows()]
    n_workers = min(workers(jobs), max(1, len(survivors)))
    for i, item in enumerate(items or [job.for_design("C0 0C S0 RS", None)]):  # every survivor's codes, before any DDP (a bad row 2 used to fail after 6 s)
        try:
            _ddp_solve(item, validate_only=True, n_workers=n_workers)
        except SplitsearchError as exc:
            if not items:
                raise
            raise type(exc)(f"{str(screen_dir / 'mode-shift.parquet')!r} row {survivors.index[i]} ({item.design} / {item.mode2}): {exc}") from None
    run_dir = report.prepare_run_dir(job.run_dir)
    results = runner.map(_ddp_one, items, progress=(lambda done, total: progress(done / total)) if progress else None)
    table = pd.DataFrame([r["row"] for r in results], columns=list(DDP_TABLE_COLUMNS))
    with report.Generation(run_dir) as gen:
        gen.remove(_ddp_outputs(run_dir))  # an earlier run's (one design's, or other survivors') files go
        for (_, survivor), result in zip(survivors.iterrows(), results):
            if len(result["trajectory"]):
                gen.write_frame(result["trajectory"], f"ddp_trajectory_{survivor['design_id']}")
        gen.write_table(table, "ddp")
        gen.update_summary("ddp", {"in": int(len(survivors)), "feasible": int(table["feasible"].sum()) if len(table) else 0,
                                   "cycle": job.cycle, "charge": job.charge})
    return table
