"""Issue 11's table: the GM and Timken two-modes and their MG-relabelled twins at MG1 = MG2 = 30 and
60 kW (battery sized to carry both, ``carry-mg-power``), FTP75 and HWFET, with and without the
engine-off state, under the default control and grid: feasible, SOC-corrected mpg, engine-on share,
solve time (wall and CPU), and for an infeasible case the first blocking step and verdict.

Run: ``.venv/bin/python benchmarks/ddp_issue11_table.py [--kw 30 60] [--cycles FTP75 HWFET] [--out results/issue11.csv]``.
Each row is appended as it completes (rerunning skips rows already in the file).
"""

import argparse
import time
from pathlib import Path

import pandas as pd

from splitsearch.dp import Grids, solve
from splitsearch.powertrain import cycles
from splitsearch.powertrain.sizing import with_mg_ratings
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

DESIGNS = {
    "GM": ("C0 0C S0 RS", "C0 0C SR RS"), "GM twin": ("C0 0C RS S0", "C0 0C RS SR"),
    "Timken": ("R0 CC S0 0S", "R0 CC SR 0S"), "Timken twin": ("R0 CC 0S S0", "R0 CC 0S SR"),
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--vehicle", default="configs/hmmwv.toml")
    parser.add_argument("--kw", type=float, nargs="+", default=[60.0, 30.0])
    parser.add_argument("--cycles", nargs="+", default=["FTP75", "HWFET"])
    parser.add_argument("--out", default="results/issue11.csv")
    parser.add_argument("--designs", nargs="+", default=list(DESIGNS), help="which of: " + ", ".join(DESIGNS))
    parser.add_argument("--engine-off", nargs="+", default=["on", "off"], choices=["on", "off"])
    args = parser.parse_args()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = pd.read_csv(out) if out.exists() else pd.DataFrame(columns=["name", "kw", "cycle", "engine_off"])
    base = load_vehicle_config(args.vehicle)
    for kw in args.kw:
        config = with_mg_ratings(base, kw, kw)
        for cycle_name in args.cycles:
            cycle = cycles.load(cycle_name)
            for engine_off in [e == "on" for e in args.engine_off]:
                section = config.ddp.model_copy(update={"engine_off": engine_off})
                cfg = config.model_copy(update={"ddp": section})
                for name in args.designs:
                    design, mode2 = DESIGNS[name]
                    if ((done["name"] == name) & (done["kw"] == kw) & (done["cycle"] == cycle_name) & (done["engine_off"] == engine_off)).any():
                        continue
                    t0, c0 = time.perf_counter(), time.process_time()
                    bench = solve(build_powertrain(cfg, design, mode2), cycle, Grids.from_config(section), "interpolate", cfg.battery.soc_initial)
                    s = bench.summary
                    frame = bench.trajectory.frame
                    inf = s.get("infeasibility") or {}
                    row = {
                        "name": name, "design": f"{design} / {mode2}", "kw": kw, "cycle": cycle_name, "engine_off": engine_off,
                        "feasible": s["feasible"], "soc_corrected_mpg": s.get("soc_corrected_mpg") if s["feasible"] else None,
                        "fuel_g": s.get("fuel_g") if s["feasible"] else None,
                        "engine_on_share": float(frame["engine_on"].mean()) if s["feasible"] and len(frame) else None,
                        "wall_s": round(time.perf_counter() - t0, 1), "cpu_s": round(time.process_time() - c0, 1),
                        "blocked_step": inf.get("step"), "verdict": inf.get("verdict"), "effect": inf.get("effect"),
                        "demand_kw": inf.get("demand_kw"), "max_kw": inf.get("max_kw"),
                        "reason": s.get("reason", "") if not s["feasible"] else "",
                    }
                    print(row, flush=True)
                    done = pd.concat([done, pd.DataFrame([row])], ignore_index=True)
                    tmp = out.with_suffix(".tmp")
                    done.to_csv(tmp, index=False)
                    tmp.replace(out)


if __name__ == "__main__":
    main()
