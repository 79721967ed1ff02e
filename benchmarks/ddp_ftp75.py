"""Wall time and peak memory of one DDP solve (issue 11 goal: a two-mode design on FTP75, Table 5.2 grid, <= 10 s, <= 1 GB).

Run: ``.venv/bin/python benchmarks/ddp_ftp75.py [--vehicle configs/hmmwv.toml] [--design CODE]
[--cycle FTP75] [--end S] [--no-engine-off] [--mode2 CODE] [--mg1-control next_speed] [--scaling]``. Prints the backward-pass time per step, so the time
for the whole cycle can be read off a shorter run, and how it grows with each grid dimension
(``--scaling``).
"""

import argparse
import resource
import time

from splitsearch.powertrain import cycles
from splitsearch.dp import DPProblem, Grids, backward_pass, forward_pass
from splitsearch.config import Grid
from splitsearch.powertrain.sizing import with_mg_ratings
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config


def run(config, design, cycle, section, soc, mode2=None):
    pt = build_powertrain(config, design, mode2)
    grids = Grids.from_config(section)
    problem = DPProblem.build(pt, cycle, grids)
    t0, c0 = time.perf_counter(), time.process_time()
    backward = backward_pass(problem, "penalty", soc, section.soc_weight)
    t1 = time.perf_counter()
    run.stats = backward.stats
    run.cpu_s = time.process_time() - c0
    result = forward_pass(problem, backward, soc)
    return problem.n_steps, t1 - t0, time.perf_counter() - t1, result


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--vehicle", default="configs/hmmwv.toml")
    parser.add_argument("--design", default=None, help="design code (default: the config's, else C0 0C S0 RS)")
    parser.add_argument("--mode2", default=None, help="second mode of a dual-mode design")
    parser.add_argument("--cycle", default="FTP75")
    parser.add_argument("--end", type=float, default=None)
    parser.add_argument("--no-engine-off", action="store_true")
    parser.add_argument("--scaling", action="store_true", help="also halve each grid dimension in turn")
    parser.add_argument("--mg1-control", default=None, choices=["torque_grid", "next_speed"])
    parser.add_argument("--mg-kw", type=float, default=None, help="rate both MGs at this power (battery sized to carry both)")
    args = parser.parse_args()
    config = load_vehicle_config(args.vehicle)
    if args.mg_kw:
        config = with_mg_ratings(config, args.mg_kw, args.mg_kw)
    cycle = cycles.load(args.cycle)
    if args.end:
        cycle = cycle.truncated(args.end)
    section = config.ddp.model_copy(update={"engine_off": not args.no_engine_off, **({"mg1_control": args.mg1_control} if args.mg1_control else {})})
    soc = config.battery.soc_initial
    args.design = args.design or config.design.code or "C0 0C S0 RS"
    steps, back, fwd, result = run(config, args.design, cycle, section, soc, args.mode2)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"{config.vehicle.name} | {args.design}{' / ' + args.mode2 if args.mode2 else ''} | {cycle.name} | engine off {section.engine_off} | "
        f"{section.mg1_control}: {steps} steps, "
        f"backward {back:.1f} s wall, {run.cpu_s:.1f} s CPU ({1000 * back / steps:.1f} ms/step), forward {fwd:.1f} s, peak RSS {peak_mb:.0f} MB, "
        f"feasible {result.feasible}, fuel {result.fuel_g:.1f} g; per step {run.stats['transitions'] / steps:.0f} feasible transitions, "
        f"{run.stats['pairs'] / steps:.0f} (transition, SOC) pairs evaluated, {run.stats['steps_evaluated']} of {steps} steps' transitions evaluated; "
        f"{1e9 * back / (run.stats['transitions'] * Grids.from_config(section).soc.size):.2f} ns per (feasible transition, grid SOC) pair"
    )
    if args.scaling:
        for name in ("engine_speed_rpm", "soc", "throttle", "mg1_torque_nm"):
            grid = getattr(section, name)
            coarser = section.model_copy(update={name: Grid(start=grid.start, stop=grid.stop, step=grid.step * 2)})
            s2, b2, _, _ = run(config, args.design, cycle, coarser, soc, args.mode2)
            print(f"  {name} step x2 (about half the points): backward {b2:.1f} s wall, {run.cpu_s:.1f} s CPU ({b2 / back:.2f} of full)")


if __name__ == "__main__":
    main()
