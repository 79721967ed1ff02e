"""Library twins of the CLI commands: each reads and writes a run folder via :mod:`splitsearch.report`."""

from __future__ import annotations

import time
from pathlib import Path

import pandas as pd
import sympy as sp

from . import report
from .catalog import identify
from .design import Design, D_to_text, gear_substitutions
from .errors import SingularDesignError
from .model import mechanical_points, mg_speed_matrix, ev_speed_matrix
from .parallel import make_runner
from .screen.rank import check_design, rank_stage
from .space import enumerate_designs, space_summary

STAGE_INPUT = {"rank": "enumerate"}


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


def screen_run(run_dir: Path, stage: str = "rank", jobs: int = 1) -> tuple[pd.DataFrame, dict]:
    """Run one screening stage on the run folder's previous table; write ``STAGE.{parquet,csv}``."""
    runner = make_runner(jobs)  # validates jobs before any file is touched
    source = STAGE_INPUT[stage]
    designs = report.read_table(
        run_dir, source, hint=f"run `splitsearch {source} --run {run_dir}` first"
    )
    run_dir = report.prepare_run_dir(run_dir)
    start = time.perf_counter()
    table = rank_stage(designs, runner=runner)
    seconds = time.perf_counter() - start
    passed = table[table["passed"]]
    info = {
        "in": int(len(table)),
        "passed": int(len(passed)),
        "by_kind": {
            kind: {"in": int(len(group)), "passed": int(group["passed"].sum())}
            for kind, group in table.groupby("kind", sort=True)
        },
        "passed_but_singular_at_some_ratios": int((passed["singular_when"] != "").sum()),
        "seconds": round(seconds, 3),
        "jobs": jobs,
    }
    report.write_table(table, run_dir, stage)
    report.update_summary(run_dir, stage, info)
    return table, info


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
    from . import cycles
    from .simulate import RuleBasedController, simulate
    from .vehicle import build_powertrain, load_vehicle_config

    if controller != "rule-based":
        from .errors import ConfigError

        raise ConfigError(f"--controller {controller!r}: allowed: rule-based")
    config = load_vehicle_config(vehicle)
    powertrain = build_powertrain(config, design, mode2)
    trace = cycles.load(cycle)
    if end_s is not None:
        trace = trace.truncated(end_s)
    if step_s is not None and not 0 < step_s <= 1:
        from .errors import ConfigError

        raise ConfigError(f"--step {step_s}: must be in (0, 1] s")
    run_dir = report.prepare_run_dir(run_dir)
    start = time.perf_counter()
    result = simulate(powertrain, trace, RuleBasedController(powertrain), step_s, progress)
    seconds = time.perf_counter() - start
    info = {
        "summary": result.summary,
        "energy_audit": result.audit,
        "powertrain": powertrain.describe(),
        "vehicle_file": str(vehicle),
        "controller": controller,
        "seconds": round(seconds, 2),
    }
    report.write_frame(result.frame, run_dir, "simulate")
    report.write_json(info, run_dir, "simulate")
    if plots:
        info["plots"] = [str(p) for p in result.plot(run_dir)]
    return info
