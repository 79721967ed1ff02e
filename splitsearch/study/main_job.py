"""The main job (``splitsearch run --config``): enumerate, the configured screening stages in their
order, then the DDP benchmark of the finalists at their own ratings and the one-page report."""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

from splitsearch.powertrain.vehicle import load_vehicle_config
from splitsearch.screen.criteria import load_criteria
from splitsearch.study import report
from splitsearch.dp.prune import kernels_cached
from splitsearch.study.finalists import FINALIST_OUTPUTS, benchmark_finalists, select_finalists, write_study_report
from splitsearch.study.jobs import DDPJob, MainConfig, load_main_config
from splitsearch.study.pipeline import _ddp_solve, check_launch_memory, enumerate_run, screen_run
from splitsearch.study.plots import kw_range, plot_funnel


def main_run(config_path: Path, echo: Callable[[str], None] = print) -> dict:
    """Run the main job of ``config_path``; ``echo`` gets one progress line per stage and per DDP.
    Every input (the config, the criteria, the vehicle, the cycles) is checked before the first stage.
    A second main job on the same run folder is refused while one runs (:func:`report.sole_writer`).
    The finalists step (its table, ``finalists/``, ``report.md`` and summary entry) is one
    generation (:class:`report.Generation`): a kill leaves the earlier step's outputs whole."""
    start = time.perf_counter()
    cfg = load_main_config(Path(config_path))  # paths from the config's folder, every input checked
    criteria = load_criteria(Path(cfg.search.criteria))
    b = cfg.ddp
    template = DDPJob(Path(b.vehicle), b.cycles[0], Path(cfg.run.dir), charge=b.charge, engine_off=b.engine_off, end_s=b.end_s,
                      grid_steps=dict(b.grid_steps), mg1_control=b.mg1_control)
    if "drivability" in cfg.search.stages:  # the launch grid's memory too, before the first stage writes (it was checked only when drivability began)
        check_launch_memory(criteria, cfg.run.jobs)
    if b.enabled:
        for cycle in b.cycles:  # the vehicle, grids and cycles are checked before any work
            _ddp_solve(replace(template, cycle=cycle, design="C0 0C S0 RS"), validate_only=True)
    with report.sole_writer(report.prepare_run_dir(Path(cfg.run.dir)), "main job or stage"):
        return _main_run(cfg, criteria, template, start, echo)


def _main_run(cfg: MainConfig, criteria, template: DDPJob, start: float, echo: Callable[[str], None]) -> dict:
    run, b = Path(cfg.run.dir), cfg.ddp
    _, summary = enumerate_run(run, cfg.search.pgs)
    echo(f"enumerate         {summary['total_found']:>5} designs (thesis Eq. 4.5: {summary['thesis_total']})")
    previous = "enumerate"
    table = None
    for stage in cfg.search.stages:
        result = screen_run(run, stage, cfg.run.jobs, Path(cfg.search.criteria), previous)
        table, info = result.table, result.info
        carried = ": they go on at those ratings" if stage == "drivability" and sized_carried_on(info) else ""
        echo(f"{stage:<17} in {info['in']:>5}  passed {info['passed']:>5}  ({info['seconds']:.2f} s)" + sized_text(info) + carried)
        previous = stage
    plot_funnel(report.read_summary(run).get("funnel", []), run / "funnel.png")
    out = {"run_dir": str(run), "finalists": None}
    if not b.enabled or table is None or not {"mode-shift", "drivability"} & set(cfg.search.stages):
        if b.enabled and table is not None:
            echo("ddp               skipped: the finalists come from the mode-shift or drivability stage, and neither ran")
        with report.Generation(run) as gen:  # an earlier job's finalists are not of this screening
            gen.remove(FINALIST_OUTPUTS, ["finalists"])
        return out
    finalists = select_finalists(table)
    if "required_mg_kw" not in table.columns:  # no sizing: the vehicle file's machines
        finalists["required_mg_kw"] = float("nan")
    n = len(finalists) * len(b.cycles)
    echo(f"finalists         {len(finalists)} designs x {len(b.cycles)} cycles: DDP at each design's own rating")
    if n and not kernels_cached():
        echo("ddp               compiling the DP's kernels first (once after an install: a minute or two; cached afterwards)")
        # here, on the first finalist over the cycle's first seconds: the workers then load the compiled
        # kernels rather than each compiling them, and no finalist's solve_s counts the compilation
        first = finalists.iloc[0]
        _ddp_solve(replace(template, design=first["design"], mode2=first["mode2"], end_s=5.0))
        echo(f"ddp               compiled ({time.perf_counter() - start:.0f} s)")

    def progress(done: int, total: int) -> None:
        echo(f"ddp               {done}/{total} done ({time.perf_counter() - start:.0f} s)")

    with report.Generation(run) as gen:  # the step's files, all or none (module docstring)
        gen.remove(FINALIST_OUTPUTS)  # those this generation writes are kept
        frame = benchmark_finalists(finalists, template, list(b.cycles), b.rating_step_kw, cfg.run.jobs, gen, progress if n else None,
                                    lambda text: echo(f"ddp               {text}"))
        out["report"] = _finish(gen, frame, cfg, template, criteria, start, echo)
    echo(f"report            {out['report']} ({time.perf_counter() - start:.0f} s in all)")
    out["finalists"] = frame
    return out


def _finish(gen: report.Generation, frame, cfg: MainConfig, template: DDPJob, criteria, start: float, echo) -> Path:
    """The finalists' lines, ``report.md`` and the summary entry, into the finalists' generation."""
    run, b = Path(cfg.run.dir), cfg.ddp
    for _, r in frame.iterrows():
        cells = [f"{c}: " + (f"{r[f'{c.lower()}_mpg']:.2f} mpg" if r[f"{c.lower()}_feasible"] else "cannot follow") for c in b.cycles]
        name = f"{r['design']} / {r['mode2']}" if r["mode2"] else r["design"]
        rating = f"{r['mg_kw_used']:g} kW" if np.isfinite(r["mg_kw_used"]) else "the vehicle file's ratings"
        echo(f"finalist          {name} at {rating}: " + ", ".join(cells))
    # the drivability table (sized or not; not always the last stage: configs/thesis.toml runs it second)
    drv = report.read_table(run, "drivability", columns=("binding_constraint", "passed")) if "drivability" in cfg.search.stages else None
    context = {
        "vehicle": _vehicle_name(template),
        "criteria": _criteria_lines(criteria, cfg),
        "rating_text": f"MG1 {criteria.mg1_power_kw:g} kW, MG2 {criteria.mg2_power_kw:g} kW",
        "most_binding": _most_binding(drv),
        "sized": drv is not None and "required_mg_kw" in drv.columns,
    }
    path = write_study_report(gen, frame, list(b.cycles), context)
    gen.update_summary("finalists", {"designs": int(len(frame)), "cycles": list(b.cycles),
                                     "feasible_on_every_cycle": int(frame[[f"{c.lower()}_feasible" for c in b.cycles]].all(axis=1).sum()) if len(frame) else 0,
                                     "seconds": round(time.perf_counter() - start, 1)})
    return path


def sized_text(info: dict) -> str:
    """The drivability line's sizing: how many designs pass once their machines are sized, and at what rating."""
    if "sized" not in info:
        return ""
    at = kw_range(*info.get("sized_kw", (None, None)))
    return f"; sized: {info['sized']} pass the launch with larger machines{' at ' + at if at else ''} (required_mg_kw)"


def sized_carried_on(info: dict) -> bool:
    """Whether drivability passed none at the vehicle file's machines but some designs pass once sized:
    the main job carries those on at their ratings (a plain ``screen`` funnel stops there)."""
    return bool(info.get("sized")) and not info.get("passed")


def _vehicle_name(job: DDPJob) -> str:
    return load_vehicle_config(job.vehicle).vehicle.name


def _most_binding(table) -> str:
    if table is None or not len(table):
        return ""
    counts = Counter(b for b, p in zip(table["binding_constraint"], table["passed"]) if not p and b)
    return ", ".join(f"{name} ({n})" for name, n in counts.most_common(3))


def _criteria_lines(criteria, cfg: MainConfig) -> dict:
    d = criteria.drivability
    s = criteria.sizing
    return {
        "vehicle file": criteria.vehicle,
        "gear ratios K": ", ".join(f"{k:g}" for k in criteria.gear_ratios),
        "machines (screening)": f"MG1 {criteria.mg1_power_kw:g} kW, MG2 {criteria.mg2_power_kw:g} kW",
        "launch (Fig. 4.6)": f"{d.power_kw:g} kW at the wheels, 0-{d.final_speed_mph:g} mph in {d.duration_s:g} s",
        "mechanical points": f"launch {criteria.mechanical_point.launch.low:g}-{criteria.mechanical_point.launch.high:g}, "
                             f"cruise {criteria.mechanical_point.cruise.low:g}-{criteria.mechanical_point.cruise.high:g}",
        "sizing": (f"MG1 = MG2 up to {s.cap_kw:g} kW in {s.resolution_kw:g} kW steps, battery rule '{s.battery}'" if s.enabled else "off"),
        "stages": " -> ".join(cfg.search.stages),
        "DDP": f"{cfg.ddp.charge} charge sustaining, engine-off state {'on' if cfg.ddp.engine_off else 'off'}"
               + (f", first {cfg.ddp.end_s:g} s of each cycle" if cfg.ddp.end_s else "")
               + (f", coarser grid steps {cfg.ddp.grid_steps}" if cfg.ddp.grid_steps else ""),
    }
