"""The three-PG search end to end (issue 16, item 5): ``splitsearch run --config configs/three_pg.toml``.

1. **enumerate + rank** (:func:`splitsearch.study.pipeline.enumerate_run`, three PGs): every design
   of permanent connections, two-DOF for generic K and power split, decided exactly.
2. **mechanical point** (section 4.3, Appendix B), then **drivability with sizing** (section 4.2):
   the order of chapter 4's filters does not change who survives (each verdict is the design's own,
   the survivors are the intersection), so the exact, cheap kinematic filter goes first and the
   launch (about 0.15 s a design with its sizing) runs on its survivors only.
3. **estimate** (:mod:`splitsearch.study.estimate`) every design the sizing gave a finite rating, at
   that rating rounded up to ``[ddp] rating_step_kw`` (the vehicle the DDP benchmarks), on every
   cycle; ranked by the EPA-weighted combined figure (55 % city, 45 % highway, harmonic).
4. **DDP** (section 5.1) of the best ``[estimate] best`` (designs that are one vehicle in the model
   count once: :func:`splitsearch.study.three_pg_ddp.same_vehicle_key`), and of the ``[compare]`` two-PG designs at
   the rating of the best three-PG finalist, as content-addressed sweep points
   (:mod:`splitsearch.study.three_pg_ddp`) on a local pool (``[run] jobs``) or on dask (``[run] scheduler``).
5. **report**: ``finalists.{parquet,csv}``, ``compare.{parquet,csv}``, ``report.md``, the scatter
   of estimate against DDP and the funnel; ``summary.json`` has the counts of every step.

Interruption: a stage whose table exists with the same inputs key (its settings, its input
designs and the package version, in ``summary.json`` under ``three_pg``) is read back, not rerun;
the DDP points already in ``RUN/points/`` are skipped. The stages themselves do not depend on the
number of workers (order kept), so neither does any table.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from splitsearch import __version__
from splitsearch.errors import ConfigError, SplitsearchError
from splitsearch.parallel import make_runner
from splitsearch.powertrain.vehicle import load_vehicle_config
from splitsearch.screen.criteria import load_criteria
from splitsearch.screen.drivability import check_design, drivability_stage, launch_info
from splitsearch.screen.sizing import at_rating
from splitsearch.screen.mechanical_point import mechanical_point_stage
from splitsearch.sim.ecms import fuel_factor_g_per_j
from splitsearch.study import report
from splitsearch.study.estimate import estimate
from splitsearch.study.estimate_run import RUN_COLUMNS, EstimateJob, identity, prepared, run_row
from splitsearch.study.finalists import rating_used_kw
from splitsearch.study.pipeline import enumerate_run
from splitsearch.study.sweep_engines import make_engine
from splitsearch.study.three_pg_config import ThreePGConfig, load_three_pg_config
from splitsearch.study.three_pg_ddp import DDPRequest, plan_points, run_points, same_vehicle_key, search_vehicle
from splitsearch.study.three_pg_report import choose_best, compare_table, finalists_table, funnel_rows, write_report

Echo = Callable[[str], None]
TICK_S = 10.0
KEYS = "three_pg"  # summary.json: per stage its inputs key and time


class Ticker:
    """Progress of one stage: on a terminal (``live``) a line with done/total and the elapsed time
    every :data:`TICK_S` seconds from a background thread; a closing line per stage always."""

    def __init__(self, label: str, echo: Echo, live: bool):
        self.label, self.echo, self.live = label, echo, live
        self.done, self.total, self.start = 0, 0, time.perf_counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, daemon=True) if live else None

    def __call__(self, done: int, total: int) -> None:
        self.done, self.total = done, total

    def _tick(self) -> None:
        while not self._stop.wait(TICK_S):
            self.echo(f"{self.label:<17} {self.done}/{self.total} ({time.perf_counter() - self.start:.0f} s)")

    def __enter__(self) -> "Ticker":
        if self._thread is not None:
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    @property
    def seconds(self) -> float:
        return time.perf_counter() - self.start


class ProgressRunner:
    """A runner that reports each finished item to a :class:`Ticker` (order and results unchanged)."""

    def __init__(self, inner, ticker: Ticker):
        self.inner, self.ticker = inner, ticker

    def map(self, fn, items, progress=None):
        return self.inner.map(fn, items, progress=self.ticker)


def inputs_key(*parts) -> str:
    """sha256 of a stage's inputs (settings, input designs, package version) as canonical JSON."""
    text = json.dumps([__version__, *parts], sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _reused(run: Path, name: str, key: str) -> pd.DataFrame | None:
    entry = report.read_summary(run).get(KEYS, {}).get(name, {})
    if entry.get("inputs_key") != key or not (run / f"{name}.parquet").is_file():
        return None
    return pd.read_parquet(run / f"{name}.parquet")


def _commit(run: Path, name: str, table: pd.DataFrame, key: str, info: dict) -> None:
    keys = report.read_summary(run).get(KEYS, {})
    keys[name] = {"inputs_key": key, "seconds": info.get("seconds")}
    with report.Generation(run) as gen:
        gen.write_table(table, name)
        gen.update_summary(name, info)
        gen.update_summary(KEYS, keys)


@dataclass
class Search:
    """What the stages share: the config, the criteria, the echo and the stage times."""

    cfg: ThreePGConfig
    run: Path
    echo: Echo
    live: bool
    times: dict

    def stage(self, name: str, key: str, work: Callable[[Ticker], tuple[pd.DataFrame, dict]]) -> pd.DataFrame:
        """``work`` unless the stage's table exists with this inputs key; one closing line either way."""
        table = _reused(self.run, name, key)
        if table is not None:
            first = report.read_summary(self.run).get(KEYS, {}).get(name, {}).get("seconds")
            self.times[name] = {"seconds": 0.0, "reused": True, "computed_s": first}
            self.echo(f"{name:<17} reused {len(table)} rows (same inputs; computed in {first} s)")
            return table
        with Ticker(name, self.echo, self.live) as ticker:
            table, info = work(ticker)
        info["seconds"] = round(ticker.seconds, 1)
        _commit(self.run, name, table, key, info)
        self.times[name] = {"seconds": info["seconds"], "reused": False}
        sized = f"  sized {info['sized']:>6} (a finite MG rating passes the launch)" if "sized" in info else ""
        self.echo(f"{name:<17} in {info.get('in', len(table)):>6}  passed {info.get('passed', len(table)):>6}{sized}  ({info['seconds']:.1f} s)")
        return table


def _estimate_design(job: EstimateJob) -> list[dict]:
    """One design's estimator rows on every cycle (module-level: sent to worker processes)."""
    try:
        powertrain, grid, soc, traces = prepared(job)
    except SplitsearchError as exc:
        return [{**{k: None for k in RUN_COLUMNS}, **identity(job.design, job.mode2), "cycle": c, "feasible": False,
                 "reason": f"cannot build: {exc}"} for c in job.cycles]
    factor = fuel_factor_g_per_j(powertrain)
    return [run_row(estimate(powertrain, t, grid, soc, fuel_factor=factor), job.design, job.mode2) for t in traces]


def _screen(s: Search, criteria, rank: pd.DataFrame) -> pd.DataFrame:
    runner = make_runner(s.cfg.run.jobs)
    digest = criteria.digest()
    table = rank[rank["passed"]]
    if s.cfg.search.designs is not None:
        missing = sorted(set(s.cfg.search.designs) - set(table["design"]))
        if missing:
            raise ConfigError(f"[search.designs] {missing[0]!r}: not a power-split three-PG design ({len(missing)} of {len(s.cfg.search.designs)} not)")
        table = table[table["design"].isin(s.cfg.search.designs)]
    source = "rank"
    if "mechanical-point" in s.cfg.search.stages:
        designs = table[["design_id", "design", "kind", "mirror", "published"]].reset_index(drop=True)
        key = inputs_key("mechanical-point", digest, list(designs["design"]))
        table = s.stage("mechanical-point", key, lambda t: _stage_result(
            mechanical_point_stage(designs, criteria, ProgressRunner(runner, t), chunks=64), source, s.cfg.run.jobs))
        table, source = table[table["passed"]], "mechanical-point"
    keep = [c for c in ("design_id", "design", "kind", "mirror", "published", "mp_mg1", "mp_mg2", "launch_mp") if c in table.columns]
    designs = table[keep].reset_index(drop=True)
    key = inputs_key("drivability", digest, list(designs["design"]))

    def drive(t):
        out, info = _stage_result(drivability_stage(designs, criteria, ProgressRunner(runner, t), chunks=128), source, s.cfg.run.jobs)
        info.update(launch=launch_info(criteria), sized=int(np.isfinite(out["required_mg_kw"].astype(float)).sum()), criteria_hash=digest)
        return out, info

    return s.stage("drivability", key, drive)


def _stage_result(table: pd.DataFrame, source: str, jobs: int) -> tuple[pd.DataFrame, dict]:
    return table, {"in": int(len(table)), "passed": int(table["passed"].sum()) if len(table) else 0, "from": source, "jobs": jobs}


def _estimate(s: Search, drive: pd.DataFrame, vehicle, battery_rule: str) -> pd.DataFrame:
    e, step = s.cfg.estimate, s.cfg.ddp.rating_step_kw
    sized = drive[np.isfinite(drive["required_mg_kw"].astype(float))].reset_index(drop=True)
    used = [rating_used_kw(float(x), step) for x in sized["required_mg_kw"]]
    job = EstimateJob(vehicle, tuple(e.cycles), s.run, end_s=e.end_s, engine_speed_step_rpm=e.engine_speed_step_rpm,
                      throttle_step=e.throttle_step, mg1_torque_step_nm=e.mg1_torque_step_nm, battery_rule=battery_rule, plots=False)
    items = [replace(job, design=d, mg1_kw=u, mg2_kw=u) for d, u in zip(sized["design"], used)]
    key = inputs_key("estimate", e.model_dump(exclude={"best", "one_per_vehicle"}), step, battery_rule, vehicle.model_dump(mode="json"), list(zip(sized["design"], used)))

    def work(t):
        runner = ProgressRunner(make_runner(s.cfg.run.jobs), t)
        rows = [r for rs in (runner.map(_estimate_design, items) if items else []) for r in rs]
        table = pd.DataFrame(rows, columns=list(RUN_COLUMNS))
        table.insert(2, "mg_kw_used", np.repeat(used, len(e.cycles)) if used else [])
        table.insert(4, "cycle_name", list(e.cycles) * len(items))  # as in the config (``cycle`` is the trace's name)
        feasible_all = table.groupby("design", sort=False)["feasible"].all() if len(table) else pd.Series(dtype=bool)
        return table, {"in": len(sized), "passed": int(feasible_all.sum()), "cycles": list(e.cycles),
                       "mean_ms_per_design_and_cycle": round(1000 * float(pd.to_numeric(table["seconds"]).mean()), 1) if len(table) else None}

    return s.stage("estimate", key, work)


def three_pg_run(config_path: Path, echo: Echo = print, live: bool = False) -> dict:
    """Run (or resume) the three-PG search of ``config_path`` (module docstring); ``live``: progress
    lines every ~10 s (a terminal). Every input is checked before the first stage."""
    start = time.perf_counter()
    cfg = load_three_pg_config(Path(config_path))
    run = report.prepare_run_dir(Path(cfg.run.dir))
    criteria = load_criteria(Path(cfg.search.criteria))
    base = search_vehicle(load_vehicle_config(Path(cfg.ddp.vehicle)), criteria.ratios_for(3), cfg.ddp)
    engine = make_engine(None if cfg.run.scheduler else max(1, cfg.run.jobs), cfg.run.scheduler)
    battery_rule = criteria.sizing.battery
    plan_points([DDPRequest("check", "0R0 00C RS0 S0S CC0", None, 30.0)], base, cfg.ddp, battery_rule, cfg.ddp.vehicle)  # DDP inputs checked
    s = Search(cfg, run, echo, live, {})
    summary = report.read_summary(run)
    if summary.get(KEYS, {}).get("enumerate", {}).get("inputs_key") == inputs_key("enumerate", 3) and (run / "rank.parquet").is_file():
        s.times["enumerate"] = {"seconds": 0.0, "reused": True}
        echo("enumerate         reused (same inputs)")
    else:
        t0 = time.perf_counter()
        _, e = enumerate_run(run, 3)
        s.times["enumerate"] = {"seconds": round(time.perf_counter() - t0, 1), "reused": False}
        keys = report.read_summary(run).get(KEYS, {})
        report.update_summary(run, KEYS, {**keys, "enumerate": {"inputs_key": inputs_key("enumerate", 3), "seconds": s.times["enumerate"]["seconds"]}})
        echo(f"enumerate         {e['designs']} designs, {e['two_dof']} two-DOF, {e['power_split']} power split ({s.times['enumerate']['seconds']:.1f} s)")
    rank = pd.read_parquet(run / "rank.parquet")
    drive = _screen(s, criteria, rank)
    est = _estimate(s, drive, base, battery_rule)
    key = (lambda code, kw: same_vehicle_key(base, code, kw)) if cfg.estimate.one_per_vehicle else None
    best = choose_best(est, list(cfg.estimate.cycles), cfg.estimate.best, key)
    requests = [DDPRequest(f"3PG-{i + 1}", r["design"], None, float(r["mg_kw_used"])) for i, r in best.iterrows()]
    frame, compare = _ddp_stage(s, requests, base, battery_rule, engine, best, drive, criteria)
    report.update_summary(run, "stage_times", {**s.times, "total_seconds": round(time.perf_counter() - start, 1)})
    rows = funnel_rows(report.read_summary(run), len(best))
    report.update_summary(run, "funnel", rows)
    path = write_report(run, cfg, criteria, frame, compare, rows, s.times)
    total = time.perf_counter() - start
    report.update_summary(run, "stage_times", {**s.times, "total_seconds": round(total, 1)})
    echo(f"report            {path} ({total:.0f} s in all)")
    return {"run_dir": str(run), "finalists": frame, "compare": compare, "seconds": total}


def _ddp_stage(s: Search, requests, base, battery_rule, engine, best: pd.DataFrame, drive: pd.DataFrame, criteria):
    """The DDP of the finalists, then of the two-PG designs at the best finalist's rating."""
    cfg, run = s.cfg, s.run
    tasks = plan_points(requests, base, cfg.ddp, battery_rule, cfg.ddp.vehicle)
    echo = s.echo
    echo(f"ddp               {len(requests)} designs x {len(cfg.ddp.cycles)} cycles on {engine.describe()}")
    with Ticker("ddp", echo, s.live) as ticker:
        points, info = run_points(tasks, run, engine, ticker)
    s.times["ddp"] = {"seconds": info["seconds"], "reused": info["computed"] == 0, "points": info["points"], "computed": info["computed"]}
    report.update_summary(run, "ddp", info)
    echo(f"ddp               {info['points']} points, {info['computed']} computed, {info['reused']} reused ({info['seconds']:.0f} s)")
    frame = finalists_table(best, points, list(cfg.ddp.cycles), drive)
    report.write_table(frame, run, "finalists")
    compare = None
    winner = frame[frame["combined_mpg"].notna()].sort_values(["combined_mpg", "design"], ascending=[False, True]).head(1)
    if cfg.compare.enabled and cfg.compare.designs and len(winner):
        rating = float(winner["mg_kw_used"].iloc[0])
        two = [DDPRequest(d.name, d.design, d.mode2, rating) for d in cfg.compare.designs]
        with Ticker("compare", echo, s.live) as ticker:
            cpoints, cinfo = run_points(plan_points(two, base, cfg.ddp, battery_rule, cfg.ddp.vehicle), run, engine, ticker)
            estimates, launch = _two_pg_checks(two, base, cfg, criteria, battery_rule)
        compare = compare_table(two, cpoints, winner.iloc[0], list(cfg.ddp.cycles), estimates, launch)
        s.times["compare"] = {"seconds": round(ticker.seconds, 1), "reused": cinfo["computed"] == 0}
        report.write_table(compare, run, "compare")
        echo(f"compare           {len(two)} two-PG designs at {rating:g} kW ({ticker.seconds:.0f} s)")
    return frame, compare


def _two_pg_checks(requests, base, cfg: ThreePGConfig, criteria, battery_rule: str) -> tuple[dict, dict]:
    """The estimator's figures (per cycle) and the launch verdict of each two-PG design at its rating."""
    two = base.model_copy(update={"design": base.design.model_copy(update={"gear_ratios": list(base.design.gear_ratios)[:2]})})
    e = cfg.estimate
    estimates, launch = {}, {}
    for r in requests:
        job = EstimateJob(two, tuple(e.cycles), cfg.run.dir, r.design, r.mode2, end_s=e.end_s, engine_speed_step_rpm=e.engine_speed_step_rpm,
                          throttle_step=e.throttle_step, mg1_torque_step_nm=e.mg1_torque_step_nm, mg1_kw=r.mg_kw, mg2_kw=r.mg_kw,
                          battery_rule=battery_rule, plots=False)
        rows = _estimate_design(job)
        estimates[r.name] = {str(c).lower(): (float(x["soc_corrected_mpg"]) if x["feasible"] else float("nan")) for c, x in zip(e.cycles, rows)}
        launch[r.name] = bool(check_design(r.design, at_rating(criteria, r.mg_kw, r.mg_kw), r.mode2)["passed"])
    return estimates, launch
