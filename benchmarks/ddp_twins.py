"""MG-relabelled twins (the same design with MG1 and MG2 swapped, identical machines: physically the
same vehicle) under the default DDP control: fuel and SOC-corrected mpg side by side (issue 11 item 5).

Run: ``.venv/bin/python benchmarks/ddp_twins.py [--cycle FTP75] [--end S] [--mg-kw 60] [--no-engine-off]``.
"""

import argparse
import time

from splitsearch.dp import Grids, solve
from splitsearch.powertrain import cycles
from splitsearch.powertrain.sizing import with_mg_ratings
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

PAIRS = {
    "GM two-mode": (("C0 0C S0 RS", "C0 0C SR RS"), ("C0 0C RS S0", "C0 0C RS SR")),
    "Timken two-mode": (("R0 CC S0 0S", "R0 CC SR 0S"), ("R0 CC 0S S0", "R0 CC 0S SR")),
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--vehicle", default="configs/hmmwv.toml")
    parser.add_argument("--cycle", default="FTP75")
    parser.add_argument("--end", type=float, default=None)
    parser.add_argument("--mg-kw", type=float, default=60.0)
    parser.add_argument("--no-engine-off", action="store_true")
    args = parser.parse_args()
    config = with_mg_ratings(load_vehicle_config(args.vehicle), args.mg_kw, args.mg_kw)
    section = config.ddp.model_copy(update={"engine_off": not args.no_engine_off})
    config = config.model_copy(update={"ddp": section})
    cycle = cycles.load(args.cycle)
    if args.end:
        cycle = cycle.truncated(args.end)
    for name, designs in PAIRS.items():
        fuels = []
        for design, mode2 in designs:
            t0 = time.process_time()
            s = solve(build_powertrain(config, design, mode2), cycle, Grids.from_config(section), "interpolate", config.battery.soc_initial).summary
            fuels.append(s["fuel_g"] if s["feasible"] else float("nan"))
            print(f"{name:16s} {design} / {mode2}: feasible {s['feasible']}, fuel {s['fuel_g']} g, SOC-corrected "
                  f"{s.get('soc_corrected_mpg')} mpg, {time.process_time() - t0:.1f} s CPU", flush=True)
        print(f"{name}: twin fuel differs by {100 * abs(fuels[0] - fuels[1]) / min(fuels):.3f} %", flush=True)


if __name__ == "__main__":
    main()
