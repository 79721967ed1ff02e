"""The three-PG search's DDP points through the sweep engine (:mod:`splitsearch.study.sweep_engines`).

Each point (design, mode2, MG rating, cycle) is a sweep point: its vehicle config after the
overrides (the rating, the battery by the sizing rule, the screening's gear ratios, the DDP grids)
is content-addressed by :func:`splitsearch.study.sweep.point_key`, its record written to
``RUN/points/KEY.json`` as its batch completes; a rerun skips every point already there, so an
interrupted search resumes where it stopped. The table is read back from the point files in plan
order, so it depends neither on the engine nor on the number of workers.
"""

from __future__ import annotations

import functools
import itertools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import pandas as pd

from splitsearch.design.codes import Design
from splitsearch.errors import ConfigError
from splitsearch.powertrain import cycles as cycle_registry
from splitsearch.powertrain.vehicle import build_powertrain
from splitsearch.study import report
from splitsearch.study.jobs import BenchmarkSection, regrid
from splitsearch.study.sweep import POINTS, PointTask, SweepPoint, _lost, apply_overrides, batches_of, merge, point_key, read_point, run_batch


@dataclass(frozen=True)
class DDPRequest:
    """One design at one rating, to be benchmarked on every cycle."""

    name: str
    design: str
    mode2: Optional[str]
    mg_kw: float


def search_vehicle(config, ratios: list[float], ddp: BenchmarkSection):
    """The vehicle config every point starts from: the screening's gear ratios (one K per PG), the
    ``[ddp]`` section's grid steps, engine-off state and engine-on control applied."""
    section = config.ddp
    update = {k: v for k, v in (("engine_off", ddp.engine_off), ("mg1_control", ddp.mg1_control)) if v is not None}
    update.update({k: regrid(getattr(section, k), k, v) for k, v in ddp.grid_steps.items()})
    return config.model_copy(update={"ddp": section.model_copy(update=update),
                                     "design": config.design.model_copy(update={"gear_ratios": [float(k) for k in ratios]})})


def soc_target(vehicle) -> float:
    """The DDP's target SOC ([ddp] soc_final, else the battery's initial SOC), inside the SOC grid."""
    target = vehicle.ddp.soc_final or vehicle.battery.soc_initial
    grid = vehicle.ddp.soc.values()
    if not grid[0] < target < grid[-1]:
        raise ConfigError(f"[ddp] target SOC {target:g}: must lie inside the SOC grid ({grid[0]:g}, {grid[-1]:g})")
    return float(target)


def plan_points(requests: list[DDPRequest], base, ddp: BenchmarkSection, battery_rule: str, vehicle_path: str) -> list[PointTask]:
    """Every (request, cycle) point, in request order then cycle order, validated and keyed."""
    target = soc_target(base)
    traces = {}
    for name in ddp.cycles:
        trace = cycle_registry.load(name)
        traces[name] = trace.truncated(ddp.end_s) if ddp.end_s is not None else trace
    tasks = []
    for r in requests:
        code = Design.parse(r.design).code
        mode2 = Design.parse(r.mode2).code if r.mode2 else None
        n = max(Design.parse(code).n_pgs, Design.parse(mode2).n_pgs if mode2 else 0)
        design = base.design.model_copy(update={"code": code, "mode2": mode2, "gear_ratios": list(base.design.gear_ratios)[:n]})
        vehicle = apply_overrides(base.model_copy(update={"design": design}), mg1_kw=r.mg_kw, mg2_kw=r.mg_kw, battery=battery_rule)
        build_powertrain(vehicle)  # the codes, their rank check and the maps, before any work
        for cycle in ddp.cycles:
            point = SweepPoint(r.name, code, mode2, r.mg_kw, r.mg_kw, float(design.gear_ratios[0]),
                               float(design.gear_ratios[min(1, n - 1)]), cycle)
            key = point_key(vehicle, traces[cycle], ddp.charge, target)
            tasks.append(PointTask(point, key, vehicle, traces[cycle], ddp.charge, target, _command(vehicle_path, point, ddp, n)))
    return tasks


def _command(vehicle_path: str, p: SweepPoint, ddp: BenchmarkSection, n_pgs: int) -> str:
    parts = [f"splitsearch ddp --vehicle {vehicle_path}", f"--cycle {p.cycle}", f"--design '{p.design}'"]
    parts += [f"--mode2 '{p.mode2}'"] if p.mode2 else []
    parts += [f"--mg1-kw {p.mg1_kw:g} --mg2-kw {p.mg2_kw:g}", f"--charge {ddp.charge}"]
    parts += [f"--end {ddp.end_s:g}"] if ddp.end_s else []
    note = f"  # with [design] gear_ratios of {n_pgs} entries" if n_pgs > 2 else ""
    return " ".join(parts) + note


Progress = Callable[[int, int], None]  # (points done, total)


def run_points(tasks: list[PointTask], run_dir: Path, engine, progress: Progress | None = None) -> tuple[pd.DataFrame, dict]:
    """Every point not already recorded under ``run_dir/points/`` through ``engine`` (one point per
    batch: a DDP takes minutes), then the table of all of them in plan order, and the counts."""
    start = time.perf_counter()
    points_dir = report.prepare_run_dir(Path(run_dir) / POINTS)
    pending = [t for t in tasks if (read_point(run_dir, t.key) or {}).get("status") not in ("ok", "infeasible")]
    done = len(tasks) - len(pending)
    skipped = done
    if progress:
        progress(done, len(tasks))

    def on_batch(batch, records):
        nonlocal done
        for record in records:
            report.write_json(record, points_dir, record["key"])
            done += 1
        if progress:
            progress(done, len(tasks))

    pending.sort(key=lambda t: -float(t.trace.duration_s))  # longest cycles first: a shorter tail on N workers (the table keeps plan order)
    if pending:
        engine.run(batches_of(pending, 1, engine.workers), functools.partial(run_batch), on_batch,
                   lambda batch, why: on_batch(batch, [_lost(task, why) for task in batch]))
    table = merge(tasks, Path(run_dir))
    table["cycle_name"] = [t.point.cycle for t in tasks]  # as in the config (``cycle`` is the trace's name)
    info = {"points": len(tasks), "computed": len(tasks) - skipped, "reused": skipped, "engine": engine.describe(),
            "errors": int((table["status"] == "error").sum()), "seconds": round(time.perf_counter() - start, 1)}
    return table, info


MG_SHAFTS = (2, 3)  # the MGs' places in the shaft order [engine, output, MG1, MG2] of ModeMatrices


def same_vehicle_key(vehicle, code: str, mg_kw: float) -> bytes:
    """A key that two designs share when they are one vehicle in the model: at the rating ``mg_kw``
    (both machines, torque-scaled, identical maps), their mode matrices (Eq. 3.4's M, Eq. 4.8's N,
    the drive row and the quasi-static split) coincide after relabelling the MGs and/or reversing an
    MG's direction. Reversing is exact for these machines: the map's efficiency and torque limits are
    point-symmetric, η(−ω, −T) = η(ω, T) (:class:`splitsearch.powertrain.components.MotorGenerator`).
    The key is the least of the 8 relabelled forms, rounded to 9 decimals."""
    sized = apply_overrides(vehicle.model_copy(update={"design": vehicle.design.model_copy(update={"code": code, "mode2": None})}),
                            mg1_kw=mg_kw, mg2_kw=mg_kw, battery="fixed")
    mode = build_powertrain(sized).modes[0]
    forms = []
    for order, signs in itertools.product(((0, 1), (1, 0)), itertools.product((1.0, -1.0), repeat=2)):
        q_mg = np.zeros((2, 2))
        for i, (j, sign) in enumerate(zip(order, signs)):
            q_mg[i, j] = sign
        q = np.eye(4)
        q[2:, 2:] = q_mg
        parts = (q @ mode.M @ q.T, q_mg @ mode.N, mode.drive @ q.T, q_mg @ mode.static)
        forms.append(b"".join((np.round(np.asarray(x, dtype=float), 9) + 0.0).tobytes() for x in parts))
    return min(forms)
