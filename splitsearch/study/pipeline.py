"""Library twins of the CLI commands: each reads and writes a run folder via :mod:`splitsearch.report`."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pandas as pd
import sympy as sp

from splitsearch.study import report
from splitsearch.design.catalog import identify
from splitsearch.design.codes import Design, D_to_text, gear_substitutions
from splitsearch.errors import ConfigError, SingularDesignError
from splitsearch.design.model import mechanical_points, mg_speed_matrix, ev_speed_matrix
from splitsearch.parallel import make_runner
from splitsearch.screen.rank import check_design, rank_stage
from splitsearch.design.space import enumerate_designs, space_summary

STAGES = ("rank", "drivability", "mechanical-point", "mode-shift")
PREVIOUS = {"rank": "enumerate", "drivability": "rank", "mechanical-point": "drivability", "mode-shift": "mechanical-point"}
BASE_COLUMNS = ("design_id", "design", "kind", "mirror")


def enumerate_run(run_dir: Path, pgs: int = 2) -> tuple[pd.DataFrame, dict]:
    """Enumerate the design space (section 4.1) into ``run_dir/enumerate.{parquet,csv}``."""
    run_dir = report.prepare_run_dir(run_dir)
    start = time.perf_counter()
    table = enumerate_designs(pgs)
    summary = space_summary(table)
    summary["seconds"] = round(time.perf_counter() - start, 3)
    report.write_table(table, run_dir, "enumerate")
    report.update_summary(run_dir, "enumerate", summary)
    return table, summary


def screen_run(
    run_dir: Path,
    stage: str = "rank",
    jobs: int = 1,
    config: Path | None = None,
    from_stage: str | None = None,
) -> tuple[pd.DataFrame, dict]:
    """Run one screening stage (or ``all`` in order) on a run folder.

    Each stage reads the survivors of the previous stage (``from_stage`` to start from an earlier
    table; ``enumerate`` means every design) and writes ``STAGE.{parquet,csv}`` with every
    design it examined; ``summary.json`` gets the stage's counts, the criteria and their hash,
    and the funnel.
    """
    from splitsearch.screen.criteria import load_criteria

    runner = make_runner(jobs)  # validates jobs before any file is touched
    stages = list(STAGES) if stage == "all" else [stage]
    if stages[0] not in STAGES:
        raise ConfigError(f"--stage {stage!r}: allowed: {', '.join(STAGES)}, all")
    order = ["enumerate", *STAGES]
    source = from_stage or PREVIOUS[stages[0]]
    if source not in order or order.index(source) >= order.index(stages[0]):
        allowed = ", ".join(order[: order.index(stages[0])])
        raise ConfigError(f"--from {source!r}: must be a step before {stages[0]} ({allowed})")
    criteria = load_criteria(config) if any(s != "rank" for s in stages) else None
    table_in = report.read_table(run_dir, source, hint=f"run `splitsearch {'enumerate' if source == 'enumerate' else 'screen --stage ' + source} --run {run_dir}` first")
    run_dir = report.prepare_run_dir(run_dir)
    info = {}
    for name in stages:
        designs = table_in if source == "enumerate" else table_in[table_in["passed"]]
        designs = designs[[c for c in BASE_COLUMNS if c in designs.columns]].reset_index(drop=True)
        start = time.perf_counter()
        table = _run_stage(name, designs, criteria, runner)
        info = _stage_info(table, time.perf_counter() - start, jobs, source)
        if name == "rank":
            info["passed_but_singular_at_some_ratios"] = int((table.loc[table["passed"], "singular_when"] != "").sum())
        if name == "drivability":
            from splitsearch.screen.drivability import launch_info

            info["launch"] = launch_info(criteria)
        if criteria is not None and name != "rank":
            info["criteria_hash"] = criteria.digest()
        report.write_table(table, run_dir, name)
        report.update_summary(run_dir, name, info)
        if criteria is not None:
            report.update_summary(run_dir, "screening_criteria", {"hash": criteria.digest(), "file": str(config) if config else "(defaults)", **criteria.model_dump()})
        report.update_summary(run_dir, "funnel", funnel(run_dir))
        table_in, source = table, name
    return table, info


def _run_stage(name, designs, criteria, runner):
    if name == "rank":
        return rank_stage(designs, runner=runner)
    if name == "drivability":
        from splitsearch.screen.drivability import drivability_stage

        return drivability_stage(designs, criteria, runner)
    if name == "mechanical-point":
        from splitsearch.screen.mechanical_point import mechanical_point_stage

        return mechanical_point_stage(designs, criteria, runner)
    from splitsearch.screen.mode_shift import mode_shift_stage

    return mode_shift_stage(designs, criteria, runner)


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
    """Designs in and out of each step run so far, in pipeline order (from summary.json)."""
    summary = report.read_summary(run_dir)
    rows = []
    if "enumerate" in summary:
        rows.append({"stage": "enumerate", "in": summary["enumerate"]["total_found"], "passed": summary["enumerate"]["total_found"]})
    for name in STAGES:
        if name in summary:
            rows.append({"stage": name, "in": summary[name]["in"], "passed": summary[name]["passed"], "from": summary[name].get("from", "")})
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


def _load_cycle(cycle: str, end_s: float | None):
    """A shipped or user cycle, cut at ``end_s`` when given."""
    from splitsearch.powertrain import cycles

    trace = cycles.load(cycle)
    return trace if end_s is None else trace.truncated(end_s)


def _soc_target(soc_target, section, config, grids) -> float:
    """The DP's target/initial SOC: the argument, else [ddp] soc_final, else the battery's initial SOC."""
    target = soc_target if soc_target is not None else (section.soc_final or config.battery.soc_initial)
    if not grids.soc[0] < target < grids.soc[-1]:
        raise ConfigError(f"--soc-target {target}: must lie inside the SOC grid ({grids.soc[0]:g}, {grids.soc[-1]:g})")
    return target


def simulate_run(
    vehicle: Path,
    cycle: str,
    run_dir: Path,
    design: str | None = None,
    mode2: str | None = None,
    controller: str = "rule-based",
    step_s: float | None = None,
    plots: bool = True,
    progress=None,
    end_s: float | None = None,
) -> dict:
    """Forward-looking simulation (chapter 2): validates every input before anything is written,
    then writes ``simulate.parquet`` (time series), ``simulate.json`` (summary, energy audit,
    powertrain) and the ``simulate_*.png`` plots into ``run_dir``."""
    from splitsearch.sim.simulate import RuleBasedController, simulate
    from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

    if controller != "rule-based":
        raise ConfigError(f"--controller {controller!r}: allowed: rule-based")
    config = load_vehicle_config(vehicle) if not hasattr(vehicle, "ddp") else vehicle  # a file, or a config (CLI overrides)
    powertrain = build_powertrain(config, design, mode2)
    trace = _load_cycle(cycle, end_s)
    if step_s is not None and not 0 < step_s <= 1:
        raise ConfigError(f"--step {step_s}: must be in (0, 1] s")
    run_dir = report.prepare_run_dir(run_dir)
    start = time.perf_counter()
    result = simulate(powertrain, trace, RuleBasedController(powertrain), step_s, progress)
    seconds = time.perf_counter() - start
    info = {
        "summary": result.summary,
        "energy_audit": result.audit,
        "powertrain": powertrain.describe(),
        "vehicle_file": str(vehicle) if not hasattr(vehicle, "ddp") else "(vehicle file with command-line overrides)",
        "controller": controller,
        "seconds": round(seconds, 2),
    }
    report.write_frame(result.frame, run_dir, "simulate")
    report.write_json(info, run_dir, "simulate")
    if plots:
        info["plots"] = [str(p) for p in result.plot(run_dir)]
    return info


DDP_COLUMNS = ("design", "mode2", "vehicle", "cycle", "grid", "engine_off", "charge_sustaining", "feasible",
               "fuel_g", "fuel_economy_mpg", "soc_start", "soc_end", "soc_corrected_mpg", "solve_s")


def ddp_run(
    vehicle: Path | object,
    cycle: str,
    run_dir: Path,
    design: str | None = None,
    mode2: str | None = None,
    charge: str = "interpolate",
    engine_off: bool | None = None,
    soc_target: float | None = None,
    end_s: float | None = None,
    plots: bool = True,
    progress=None,
    mode_rule: str | None = None,
    mg1_control: str | None = None,
) -> dict:
    """DDP fuel benchmark of one design (section 5.1); validates before writing ``ddp.*``."""
    from splitsearch.dp.ddp import solve

    powertrain, config, section, grids = _ddp_setup(vehicle, design, mode2, engine_off, None, mode_rule, mg1_control)
    trace = _load_cycle(cycle, end_s)
    target = _soc_target(soc_target, section, config, grids)
    run_dir = report.prepare_run_dir(run_dir)
    bench = solve(powertrain, trace, grids, charge, target, weight=section.soc_weight, progress=progress)
    summary = bench.summary
    row = {k: summary[k] for k in DDP_COLUMNS}
    report.write_table(pd.DataFrame([row]), run_dir, "ddp")
    report.write_frame(bench.trajectory.frame, run_dir, "ddp_trajectory")
    report.write_json(summary, run_dir, "ddp")
    if plots and len(bench.trajectory.frame):
        from splitsearch.study.plots import plot_ddp

        summary["plots"] = [str(p) for p in plot_ddp(bench, powertrain, run_dir)]
    return summary




def _ddp_setup(vehicle, design, mode2, engine_off, grid_overrides: dict | None = None, mode_rule: str | None = None,
               mg1_control: str | None = None):
    from typing import get_args

    from splitsearch.dp.ddp import Grids
    from splitsearch.powertrain.vehicle import DPGridSection, build_powertrain, load_vehicle_config

    config = load_vehicle_config(vehicle) if not hasattr(vehicle, "ddp") else vehicle
    updates = {k: v for k, v in (("mode_rule", mode_rule), ("mg1_control", mg1_control)) if v is not None}
    for key, value in updates.items():
        allowed = get_args(DPGridSection.model_fields[key].annotation)  # the [ddp] field's Literal choices
        if value not in allowed:
            raise ConfigError(f"--{key.replace('_', '-')} {value!r}: allowed: {', '.join(allowed)}")
    if updates:
        config = config.model_copy(update={"ddp": config.ddp.model_copy(update=updates)})
    powertrain = build_powertrain(config, design, mode2)
    section = config.ddp if engine_off is None else config.ddp.model_copy(update={"engine_off": engine_off})
    if grid_overrides:
        section = section.model_copy(update={k: getattr(section, k).model_copy(update={"step": v}) for k, v in grid_overrides.items()})
    return powertrain, config, section, Grids.from_config(section)


def _ddp_one(item) -> dict:
    """One survivor's DDP (module-level: sent to worker processes)."""
    vehicle, cycle, design, mode2, charge, engine_off, soc_target, end_s, overrides, mode_rule, mg1_control = item
    from splitsearch.dp.ddp import solve

    powertrain, config, section, grids = _ddp_setup(vehicle, design, mode2, engine_off, overrides, mode_rule, mg1_control)
    trace = _load_cycle(cycle, end_s)
    target = _soc_target(soc_target, section, config, grids)
    bench = solve(powertrain, trace, grids, charge, target, weight=section.soc_weight)
    row = {k: bench.summary[k] for k in DDP_COLUMNS}
    row["infeasibility"] = json.dumps(bench.summary["infeasibility"]) if bench.summary["infeasibility"] else ""
    return {"row": row, "trajectory": bench.trajectory.frame}


def ddp_screen_run(
    vehicle: Path,
    cycle: str,
    screen_dir: Path,
    run_dir: Path,
    jobs: int = 1,
    charge: str = "interpolate",
    engine_off: bool | None = None,
    soc_target: float | None = None,
    end_s: float | None = None,
    grid_overrides: dict | None = None,
    mode_rule: str | None = None,
    mg1_control: str | None = None,
) -> pd.DataFrame:
    """DDP of every survivor of a screening run (``mode-shift`` survivors with their second
    modes), in parallel; writes ``run_dir/ddp.{parquet,csv}`` and one trajectory per design."""
    runner = make_runner(jobs)
    shift = report.read_table(screen_dir, "mode-shift", hint=f"run `splitsearch screen --stage all --run {screen_dir}` first")
    survivors = shift[shift["passed"]]
    _ddp_setup(vehicle, survivors["design"].iloc[0] if len(survivors) else "C0 0C S0 RS", None, engine_off, grid_overrides,
               mode_rule, mg1_control)  # validate first
    run_dir = report.prepare_run_dir(run_dir)
    items = [(str(vehicle), cycle, r["design"], r["mode2"] or None, charge, engine_off, soc_target, end_s, grid_overrides, mode_rule, mg1_control)
             for _, r in survivors.iterrows()]
    results = runner.map(_ddp_one, items)
    table = pd.DataFrame([r["row"] for r in results], columns=[*DDP_COLUMNS, "infeasibility"])
    for (_, survivor), result in zip(survivors.iterrows(), results):
        if len(result["trajectory"]):
            report.write_frame(result["trajectory"], run_dir, f"ddp_trajectory_{survivor['design_id']}")
    report.write_table(table, run_dir, "ddp")
    report.update_summary(run_dir, "ddp", {"in": int(len(survivors)), "feasible": int(table["feasible"].sum()) if len(table) else 0,
                                           "cycle": cycle, "charge": charge})
    return table
