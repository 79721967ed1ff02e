"""Accuracy of the fuel estimator (``splitsearch estimate``) against the DDP (issue 16, item 4).

Run (heavy: the DDP takes ~1-2 min of one core per two-mode FTP75 point; results are cached):
``nice -n 15 .venv/bin/python benchmarks/estimate_vs_ddp.py [--cycle FTP75] [--ddp-only] [--out results/estimate_vs_ddp]``

First the random sample of ``benchmarks/estimate_sample.py`` (seed 20261214: 14 rank-passed two-PG and
8 power-split three-PG designs, single-mode, each at the MG rating the drivability stage sizes it to,
rounded up to 5 kW): the population the estimator is meant to rank. Then the earlier points
(``POINTS``, 36, their own groups): the four two-PG finalists of the design study (the GM and Timken two-modes
and their MG-relabelled twins) at MG ratings 40-80 kW (both machines at the same rating, the pack by
the ``carry-mg-power`` rule), a subset of the Appendix C sweep (PT1, PT2 at MG1 = 10, 30, 50 kW of
60 kW and three K1/K2 pairs) and the two modes of the GM three-PG two-mode (Table 3.1) as single-mode designs.
The DDP reference uses ``mg1_control = "next_speed"`` and the vehicle file's Table 5.2 grids,
charge-sustained by ``interpolate`` (as ``splitsearch ddp`` does), and is cached per point as
``OUT/ddp/<key>.json`` (key: sha256 of the point, the cycle, the DP grids and ``DDP_CODE``), so an
interrupted run resumes. Prints Spearman's rank correlation and the mean absolute error (% of the
DDP's SOC-corrected mpg) over the points both methods find feasible, overall, per set (random sample,
earlier points) and per group, writes ``OUT/estimate_vs_ddp.csv`` and the scatter plot ``OUT/estimate_vs_ddp.png``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from splitsearch.dp import Grids, solve
from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.sim.ecms import fuel_factor_g_per_j
from splitsearch.study.estimate import estimate
from splitsearch.study.estimate_options import EstimateGrid
from splitsearch.study.estimate_options import DEFAULT_ENGINE_SPEED_STEP_RPM, DEFAULT_MG1_TORQUE_STEP_NM, DEFAULT_THROTTLE_STEP
from splitsearch.study.plots import plot_estimate_vs_ddp, rank_agreement
from splitsearch.study.sweep import apply_overrides

from estimate_sample import SEED, random_points  # noqa: E402  (benchmarks/ is on the path when run as a script)

VEHICLE = "configs/hmmwv.toml"
FINALISTS = [
    ("GM", "C0 0C S0 RS", "C0 0C SR RS"),
    ("GM twin", "C0 0C RS S0", "C0 0C RS SR"),
    ("Timken", "R0 CC S0 0S", "R0 CC SR 0S"),
    ("Timken twin", "R0 CC 0S S0", "R0 CC 0S SR"),
]
APPENDIX_C = [("PT1", "C0 0C S0 RS", "C0 0C SR RS"), ("PT2", "R0 CC S0 0S", "R0 CC SR 0S")]
THREE_PG = [("GM 3-PG mode 1", "R00 00C SR0 0SS CC0"), ("GM 3-PG mode 2", "R00 CCC SR0 0SS 00R")]


def _points() -> list[dict]:
    """In the order they are solved, so that an interrupted run has covered every group: the finalists
    at 60, 40 and 80 kW; Appendix C at K = 2/2 and the three-PG mode 2; the finalists at 50 kW and the
    other Appendix C points the estimator finds feasible; last, the points it finds infeasible (an
    optimistic model: the DDP should find them infeasible too; those solved check it)."""

    def finalists(kw):
        return [{"group": "finalist", "name": name, "design": design, "mode2": mode2, "mg1_kw": kw, "mg2_kw": kw, "k": [2.0, 2.0]}
                for name, design, mode2 in FINALISTS]

    def appendix_c(name, mg1, k1, k2):
        design, mode2 = {n: (d, m) for n, d, m in APPENDIX_C}[name]
        return {"group": "appendix_c", "name": name, "design": design, "mode2": mode2, "mg1_kw": mg1, "mg2_kw": 60 - mg1, "k": [k1, k2]}

    def three_pg(i):
        name, design = THREE_PG[i]
        return {"group": "three_pg", "name": name, "design": design, "mode2": None, "mg1_kw": 60, "mg2_kw": 60, "k": [2.0, 2.0, 2.0]}

    points = finalists(60) + finalists(40) + finalists(80)
    points += [appendix_c("PT2", 30, 2.0, 2.0), appendix_c("PT1", 50, 2.0, 2.0), appendix_c("PT2", 50, 2.0, 2.0),
               appendix_c("PT1", 30, 2.0, 2.0), three_pg(1)]
    points += finalists(50)
    for k1, k2 in ((1.6, 2.4), (2.4, 1.6)):
        points += [appendix_c("PT2", 30, k1, k2), appendix_c("PT1", 50, k1, k2), appendix_c("PT2", 50, k1, k2)]
    points += [appendix_c("PT1", 10, 2.0, 2.0), appendix_c("PT2", 10, 2.0, 2.0), three_pg(0)]
    for k1, k2 in ((1.6, 2.4), (2.4, 1.6)):
        points += [appendix_c("PT1", 10, k1, k2), appendix_c("PT2", 10, k1, k2), appendix_c("PT1", 30, k1, k2)]
    return points


POINTS = _points()


def point_config(point: dict):
    """The vehicle config of a point: the sweep's overrides (K, MG ratings, battery rule), three ratios for three PGs."""
    config = apply_overrides(load_vehicle_config(Path(VEHICLE)), point["k"][0], point["k"][1], point["mg1_kw"], point["mg2_kw"], "carry-mg-power")
    if len(point["k"]) > 2:
        config = config.model_copy(update={"design": config.design.model_copy(update={"gear_ratios": list(point["k"])})})
    return config


def label(point: dict) -> str:
    ks = "/".join(f"{k:g}" for k in point["k"])
    return f"{point['name']} MG {point['mg1_kw']:g}/{point['mg2_kw']:g} kW K {ks}"


def ddp_section(config):
    return config.ddp.model_copy(update={"mg1_control": "next_speed"})


DDP_CODE = "s19"  # bumped when the DDP changes (s19: more candidates, lower fuel): older cached results are not reused


def ddp_key(point: dict, cycle: str, section) -> str:
    point = {k: v for k, v in point.items() if k != "required_mg_kw"}
    blob = json.dumps({"point": point, "cycle": cycle, "ddp": section.model_dump(mode="json"), "vehicle": VEHICLE, "code": DDP_CODE},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def ddp_reference(point: dict, cycle_name: str, cache: Path) -> dict:
    """The DDP's figures for a point, from the cache or solved (and cached, atomically)."""
    config = point_config(point)
    section = ddp_section(config)
    path = cache / f"{ddp_key(point, cycle_name, section)}.json"
    if path.is_file():
        return json.loads(path.read_text())
    powertrain = build_powertrain(config, point["design"], point["mode2"])
    target = section.soc_final or config.battery.soc_initial
    start = time.perf_counter()
    result = solve(powertrain, cycles.load(cycle_name), Grids.from_config(section), "interpolate", target, weight=section.soc_weight)
    s = result.summary
    record = {"point": point, "cycle": cycle_name, "feasible": bool(s["feasible"]), "fuel_g": s["fuel_g"],
              "fuel_economy_mpg": s["fuel_economy_mpg"], "soc_corrected_mpg": s["soc_corrected_mpg"],
              "soc_start": s["soc_start"], "soc_end": s["soc_end"], "seconds": time.perf_counter() - start,
              "infeasible_step": s["infeasible_step"]}
    cache.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1, default=float))
    tmp.replace(path)
    return record


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cycle", default="FTP75")
    parser.add_argument("--out", default="results/estimate_vs_ddp")
    parser.add_argument("--ddp-only", action="store_true", help="only fill the DDP cache")
    parser.add_argument("--cached-only", action="store_true", help="compare on the points already in the DDP cache")
    parser.add_argument("--seed", type=int, default=SEED, help=f"the random sample's seed (default {SEED}, benchmarks/estimate_sample.py)")
    parser.add_argument("--sample-only", action="store_true", help="only the random sample, not the 36 earlier points")
    args = parser.parse_args()
    out = Path(args.out)
    cache = out / "ddp"
    refs = []
    points = random_points(out, args.seed) + ([] if args.sample_only else POINTS)  # the random sample first: it is the test
    for i, point in enumerate(points):
        config = point_config(point)
        if args.cached_only and not (cache / f"{ddp_key(point, args.cycle, ddp_section(config))}.json").is_file():
            continue
        ref = ddp_reference(point, args.cycle, cache)
        print(f"[{i + 1}/{len(points)}] DDP {label(point)}: " + (f"{ref['soc_corrected_mpg']:.2f} mpg SOC-corrected"
              if ref["feasible"] else f"infeasible at step {ref['infeasible_step']}") + f" ({ref['seconds']:.0f} s)", flush=True)
        refs.append(ref)
    if args.ddp_only:
        return
    compare(refs, args.cycle, out)


GRIDS = {"default": (DEFAULT_ENGINE_SPEED_STEP_RPM, DEFAULT_THROTTLE_STEP, DEFAULT_MG1_TORQUE_STEP_NM), "fine": (100.0, 0.05, 30.0)}


def compare(refs: list[dict], cycle_name: str, out: Path) -> pd.DataFrame:
    """The estimator at each of ``GRIDS`` on every reference point: the table, the figures, the scatter plot."""
    cycle = cycles.load(cycle_name)
    rows = []
    for ref in refs:
        point = ref["point"]
        config = point_config(point)
        pt = build_powertrain(config, point["design"], point["mode2"])
        soc = config.ddp.soc_final or config.battery.soc_initial
        factor = fuel_factor_g_per_j(pt)
        row = {"label": label(point), "set": "random sample" if point["group"].startswith("random") else "earlier points",
               "group": point["group"], "family": point["name"], "design": point["design"], "mode2": point["mode2"], "mg1_kw": point["mg1_kw"],
               "mg2_kw": point["mg2_kw"], "k": "/".join(f"{k:g}" for k in point["k"]), "ddp_feasible": ref["feasible"],
               "ddp_mpg": ref["soc_corrected_mpg"] if ref["feasible"] else float("nan"), "ddp_s": ref["seconds"]}
        for name, steps in GRIDS.items():
            grid = EstimateGrid.from_section(config.ddp, *steps)
            estimate(pt, cycle, grid, soc, fuel_factor=factor)  # warm (numba, caches)
            t0 = time.process_time()
            r = estimate(pt, cycle, grid, soc, fuel_factor=factor)
            row[f"{name}_ms"] = 1e3 * (time.process_time() - t0)  # CPU time: the machine is shared
            row[f"{name}_feasible"] = r.feasible
            row[f"{name}_mpg"] = r.summary["soc_corrected_mpg"] if r.feasible else float("nan")
            row[f"{name}_reason"] = r.summary["reason"]
            row[f"{name}_speed_jump_mj"] = r.summary.get("speed_jump_mj", float("nan"))
            row[f"{name}_mode_changes"] = r.summary.get("mode_changes", float("nan"))
        rows.append(row)
        print(f"{row['label']}: DDP {row['ddp_mpg']:.2f}, estimate {row['default_mpg']:.2f} ({row['default_ms']:.0f} ms), "
              f"fine {row['fine_mpg']:.2f} ({row['fine_ms']:.0f} ms)", flush=True)
    table = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "estimate_vs_ddp.csv", index=False)
    both = table[table["ddp_feasible"] & table["default_feasible"]]
    print(f"{len(table)} points, DDP feasible {int(table['ddp_feasible'].sum())}, estimate feasible {int(table['default_feasible'].sum())}, "
          f"both {len(both)}; feasibility agrees on {int((table['ddp_feasible'] == table['default_feasible']).sum())}")
    for name in GRIDS:
        st = rank_agreement(table["ddp_mpg"], table[f"{name}_mpg"])
        print(f"{name} grid {GRIDS[name]}: n {st['n']}, Spearman {st['spearman']:.3f}, MAE {st['mae_pct']:.2f} % of the DDP's "
              f"SOC-corrected mpg, bias {st['bias_pct']:+.2f} %, median {table[f'{name}_ms'].median():.0f} ms per point "
              f"(DDP median {table['ddp_s'].median():.0f} s)")
        for key in ("set", "group"):  # the random sample against the earlier points, then by group: where the error comes from
            for group, part in table.groupby(key, sort=False):
                g = rank_agreement(part["ddp_mpg"], part[f"{name}_mpg"])
                if g["n"] >= 2:
                    print(f"  {key} {group}: n {g['n']}, Spearman {g['spearman']:.3f}, MAE {g['mae_pct']:.2f} %, bias {g['bias_pct']:+.2f} %")
                elif g["n"] == 1:
                    one = part[np.isfinite(part["ddp_mpg"]) & np.isfinite(part[f"{name}_mpg"])].iloc[0]
                    print(f"  {key} {group}: n 1, error {100 * (one[f'{name}_mpg'] - one['ddp_mpg']) / one['ddp_mpg']:+.2f} %")
    path = plot_estimate_vs_ddp(table, out / "estimate_vs_ddp.png", "ddp_mpg", "default_mpg",
                                title=f"estimator (grid {GRIDS['default']}) vs DDP (next_speed), {cycle_name}")
    print(f"wrote {out / 'estimate_vs_ddp.csv'} and {path}")
    return table


if __name__ == "__main__":
    main()
