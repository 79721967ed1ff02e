"""The design study's last step: DDP benchmarks of the finalists at their own machine ratings, and
the one-page report (thesis ch. 4-5 end to end).

Finalists are the designs the last screening stage passed on to sizing: with the drivability
stage's sizing (:mod:`splitsearch.screen.sizing`) every design it examined with a finite
``required_mg_kw``; without it (a run that skips drivability) the last stage's survivors at the
vehicle file's ratings. Each finalist is benchmarked by the DDP (section 5.1) on every cycle at
``mg_kw_used`` — its required rating rounded up to ``rating_step_kw`` — for both machines, the
battery by the same rule as the sizing (:mod:`splitsearch.powertrain.sizing`), so the benchmark
is of the vehicle the launch was sized for.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from splitsearch.design.codes import Design
from splitsearch.dp.infeasibility import describe as describe_infeasibility
from splitsearch.parallel import make_runner
from splitsearch.powertrain.vehicle import load_vehicle_config
from splitsearch.study import ddp_cache, report
from splitsearch.study.jobs import DDPJob
from splitsearch.study.pipeline import _ddp_solve
from splitsearch.study.plots import plot_design

FINALIST_OUTPUTS = ("finalists", "finalists.parquet", "finalists.csv", "report.md")  # the step's outputs in the run folder
CARRIED = ("design_id", "design", "mode2", "published", "mp_mode1", "mp_mode2", "required_mg_kw", "required_binding")


def select_finalists(table: pd.DataFrame) -> pd.DataFrame:
    """The designs to benchmark from the last screening table (module docstring)."""
    if "required_mg_kw" in table.columns:
        chosen = table[np.isfinite(table["required_mg_kw"].astype(float))]
    else:
        chosen = table[table["passed"]]
    out = chosen.reset_index(drop=True).copy()
    for column in CARRIED:
        if column not in out.columns:
            out[column] = "" if column not in ("required_mg_kw",) else float("nan")
    out["mode2"] = [_mode2(m) for m in out["mode2"]]
    return out[list(CARRIED)]


def _mode2(value) -> str | None:
    """A text cell (a second-mode code, a name) or None where empty or missing (NaN)."""
    return value if isinstance(value, str) and value else None


def rating_used_kw(required_kw: float, step_kw: float) -> float:
    """The required rating rounded up to the next multiple of ``step_kw`` (the machine one would buy)."""
    return float(math.ceil(required_kw / step_kw * (1 - 1e-6)) * step_kw)


def _bench_one(item) -> dict:
    """One finalist on one cycle (module-level: sent to worker processes), kept in the run folder's
    DDP cache as it is done (:mod:`splitsearch.study.ddp_cache`)."""
    job, run_dir, key = item
    bench = _ddp_solve(job)
    frame = bench.to_pandas()
    folder = ddp_cache.staging(run_dir, key)
    plots = [p.name for p in bench.plot(folder, job.plot_prefix)] if job.plots else []
    on_share = float(frame["engine_on"].mean()) if len(frame) else float("nan")
    return ddp_cache.commit(run_dir, key, folder, bench.summary, frame, on_share, plots)


def benchmark_finalists(finalists: pd.DataFrame, template: DDPJob, cycles: list[str], rating_step_kw: float, jobs: int,
                        gen: report.Generation, progress=None, note=None) -> pd.DataFrame:
    """DDP of every finalist on every cycle at its rating; writes ``finalists.{parquet,csv}`` and, per
    finalist, ``finalists/<design_id>/`` (lever diagram, DDP plots and trajectories) into the
    generation ``gen`` (paths in the table relative to the run folder), which replaces the earlier
    ``finalists/`` whole at its commit. A DDP done by an earlier run with the same inputs is taken
    from ``RUN/ddp_cache/`` (:mod:`splitsearch.study.ddp_cache`; ``note`` is told how many), so a
    rerun or a run after a kill redoes only what is missing; ``progress(done, total)`` counts the rest."""
    run_dir = gen.folder
    runner = make_runner(jobs, pool=True)  # a DDP worker outgrows loky's memory-leak check
    config = load_vehicle_config(template.vehicle)
    ratios = list(config.design.gear_ratios)
    items, rows = [], []
    for _, f in finalists.iterrows():
        required = float(f["required_mg_kw"])
        used = rating_used_kw(required, rating_step_kw) if np.isfinite(required) else None
        folder = run_dir / "finalists" / str(f["design_id"])
        folder.mkdir(parents=True, exist_ok=True)
        for cycle in cycles:
            job = replace(template, cycle=cycle, design=f["design"], mode2=_mode2(f["mode2"]), mg1_kw=used, mg2_kw=used,
                          run_dir=folder, plot_prefix=f"ddp_{cycle.lower()}_")
            items.append((job, folder))
        rows.append((f, used, folder))
    _ddp_solve(items[0][0], validate_only=True) if items else None  # every input checked before the long work
    ddp_cache.clear_staging(gen.run_dir)
    keys = [ddp_cache.job_key(job) for job, _ in items]
    results = [ddp_cache.read(gen.run_dir, key) for key in keys]
    todo = [i for i, r in enumerate(results) if r is None]
    if note is not None and len(todo) < len(items):
        note(f"{len(items) - len(todo)} of {len(items)} taken from {gen.run_dir / ddp_cache.CACHE} (done by an earlier run with the same inputs)")
    done = runner.map(_bench_one, [(items[i][0], gen.run_dir, keys[i]) for i in todo], progress=progress) if todo else []
    for i, r in zip(todo, done):
        results[i] = r
    table, k = [], 0
    for f, used, folder in rows:
        row = {c: f[c] for c in ("design_id", "design", "published", "mp_mode1", "mp_mode2", "required_mg_kw")}
        row["mode2"] = _mode2(f["mode2"]) or ""
        row["mg_kw_used"] = used if used is not None else float("nan")
        row["required_binding"] = f["required_binding"]
        solve_s = 0.0
        second = _mode2(f["mode2"])
        lever = plot_design(Design.parse(f["design"]), ratios, folder / "lever.png", Design.parse(second) if second else None)
        row["lever_png"] = str(lever.relative_to(run_dir))
        for cycle in cycles:
            r = results[k]
            k += 1
            s = r["summary"]
            key = cycle.lower()
            row[f"{key}_mpg"] = float(s["soc_corrected_mpg"]) if s["feasible"] else float("nan")
            row[f"{key}_feasible"] = bool(s["feasible"])
            row[f"{key}_engine_on_share"] = r["engine_on_share"] if s["feasible"] else float("nan")
            row[f"{key}_reason"] = "" if s["feasible"] else _reason(s)
            plots = [shutil.copy2(p, folder / Path(p).name) for p in r["plots"]]
            row[f"{key}_plots"] = ";".join(str(Path(p).relative_to(run_dir)) for p in plots)
            solve_s += float(s["solve_s"])
            if len(r["trajectory"]):
                r["trajectory"].to_parquet(folder / f"ddp_trajectory_{key}.parquet", index=False)  # in the generation: no one sees it before the commit
        row["solve_s"] = round(solve_s, 2)
        table.append(row)
    frame = pd.DataFrame(table)
    gen.write_table(frame, "finalists")
    return frame


def _reason(summary: dict) -> str:
    d = summary.get("infeasibility") or {}
    return describe_infeasibility(d) if d else "infeasible"


# ----------------------------------------------------------------------------------- the report
def write_study_report(gen: report.Generation, finalists: pd.DataFrame, cycles: list[str], context: dict) -> Path:
    """``report.md`` in the generation ``gen``: the study in one page (vehicle, criteria, funnel, the
    verdict at the configured ratings, the finalists and their figures); returns its final path."""
    summary = gen.summary()
    drv = summary.get("drivability", {})
    lines = [f"# Design study: {context['vehicle']}", ""]
    lines += [f"Two-PG power-split designs (thesis ch. 4), screened for the {context['vehicle']} and benchmarked by DDP "
              f"(section 5.1) on {', '.join(cycles)}.", ""]
    lines += ["## Vehicle and criteria", ""]
    lines += [f"- {k}: {v}" for k, v in context["criteria"].items()]
    lines += ["", "## Funnel", "", "![funnel](funnel.png)", ""]
    lines += ["| step | in | passed |", "|---|---:|---:|"]
    lines += [f"| {r['stage']} | {r['in']} | {r['passed']} |" for r in summary.get("funnel", [])]
    if drv:
        lines += ["", f"## The launch at the configured ratings ({context['rating_text']})", ""]
        lines += [f"{drv.get('passed', 0)} of {drv.get('in', 0)} designs pass the launch at {context['rating_text']}. "
                  f"Limit binding most often: {context['most_binding'] or 'none'}. "
                  + ("Sizing finds, for every design, the smallest common MG rating that passes (`required_mg_kw` in drivability.csv)."
                     if context.get("sized", True) else "Sizing is off in the criteria (`[sizing] enabled = false`): the finalists keep the vehicle file's machines.")]
    lines += ["", "## Finalists", ""]
    if not len(finalists):
        lines += ["No design reached the benchmark."]
    else:
        heads = ["design", "mode 2", "published", "MPs", "required kW", "used kW", "binds below"]
        heads += [f"{c} mpg" for c in cycles] + [f"{c} engine on" for c in cycles] + ["solve s"]
        lines += ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
        for _, r in finalists.iterrows():
            cells = [f"`{r['design']}`", f"`{r['mode2']}`" if _mode2(r["mode2"]) else "", _mode2(r["published"]) or "", f"{r['mp_mode1']} / {r['mp_mode2']}",
                     _num(r["required_mg_kw"]), _num(r["mg_kw_used"]), _mode2(r["required_binding"]) or ""]
            cells += [_num(r[f"{c.lower()}_mpg"], 2) if r[f"{c.lower()}_feasible"] else "cannot follow" for c in cycles]
            cells += [_pct(r[f"{c.lower()}_engine_on_share"]) for c in cycles] + [_num(r["solve_s"], 0)]
            lines.append("| " + " | ".join(str(c) for c in cells) + " |")
        lines += ["", "mpg: SOC-corrected DDP fuel economy at the used rating (both MGs; battery by the sizing rule).", ""]
        if context.get("sized", True) and finalists["required_mg_kw"].notna().any():
            lines += ["required kW: the launch check (thesis section 4.2) scans MG1's torque on the criteria's grid and solves MG2's, so a "
                      "design and its MG-relabelled twin (MG1 and MG2 swapped, identical machines: one vehicle) are not searched alike "
                      "and can get different required ratings; the DDP treats both machines alike (twins agree within 0.5 % at one rating).", ""]
        for _, r in finalists.iterrows():
            lines += [f"### `{r['design']}`" + (f" / `{r['mode2']}`" if _mode2(r["mode2"]) else "") + (f" — {r['published']}" if _mode2(r["published"]) else ""), ""]
            lines += [f"![lever diagram]({r['lever_png']})", ""]
            for c in cycles:
                key = c.lower()
                if not r[f"{key}_feasible"]:
                    lines += [f"{c}: cannot follow ({r[f'{key}_reason']})", ""]
                for p in [p for p in str(r[f"{key}_plots"]).split(";") if p]:
                    lines += [f"![{c} {Path(p).stem}]({p})", ""]
    (gen.folder / "report.md").write_text("\n".join(lines) + "\n")
    return gen.path("report.md")


def _num(x, digits: int = 0) -> str:
    x = float(x)
    return "" if not np.isfinite(x) else f"{x:.{digits}f}"


def _pct(x) -> str:
    x = float(x)
    return "" if not np.isfinite(x) else f"{100 * x:.0f} %"
