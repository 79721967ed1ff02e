"""Speed of the fuel estimator (``splitsearch estimate``): milliseconds per design and cycle on one core
(issue 16 item 4 goal: <= 20 ms for FTP75, two-mode HMMWV design).

Run: ``nice -n 15 .venv/bin/python benchmarks/estimate_speed.py [--repeat 20] [--cycles FTP75,HWFET]``.
Prints, per grid (the default and two finer ones) and cycle, the best and median wall time of
``splitsearch.study.estimate.estimate`` over ``--repeat`` calls after one warm-up (numba kernels
loaded from their cache), wall and CPU time (the process's: on a shared machine the wall time
includes other processes' turns), the time of each stage of the best call, the number of options per step,
and the SOC-corrected mpg (so the price of a coarser grid is visible). The powertrain is built once
(as ``--from-screen`` does per design); numba runs single-threaded.
"""

import argparse
import os
import time

import numpy as np

from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.sim.ecms import fuel_factor_g_per_j
from splitsearch.study.estimate import estimate
from splitsearch.study.estimate_options import EstimateGrid
from splitsearch.study.estimate_options import DEFAULT_ENGINE_SPEED_STEP_RPM, DEFAULT_MG1_TORQUE_STEP_NM, DEFAULT_THROTTLE_STEP
from splitsearch.study.sweep import apply_overrides

GRIDS = [(DEFAULT_ENGINE_SPEED_STEP_RPM, DEFAULT_THROTTLE_STEP, DEFAULT_MG1_TORQUE_STEP_NM), (100.0, 0.1, 30.0), (100.0, 0.05, 30.0)]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--vehicle", default="configs/hmmwv.toml")
    parser.add_argument("--design", default="C0 0C S0 RS")
    parser.add_argument("--mode2", default="C0 0C SR RS")
    parser.add_argument("--mg-kw", type=float, default=60.0, help="both MG ratings (the pack by the carry-mg-power rule)")
    parser.add_argument("--cycles", default="FTP75,HWFET")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    config = apply_overrides(load_vehicle_config(args.vehicle), None, None, args.mg_kw, args.mg_kw)
    pt = build_powertrain(config, args.design, args.mode2)
    factor = fuel_factor_g_per_j(pt)  # once per design (it only scales the reported equivalence factor)
    print(f"{config.vehicle.name} | {args.design} / {args.mode2} | MG {args.mg_kw:g} kW each | load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")
    for steps in GRIDS:
        grid = EstimateGrid.from_section(config.ddp, *steps)
        for name in args.cycles.split(","):
            cycle = cycles.load(name)
            estimate(pt, cycle, grid, 0.55, fuel_factor=factor)  # warm-up
            times, cpu, best = [], [], None
            for _ in range(args.repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                r = estimate(pt, cycle, grid, 0.55, fuel_factor=factor)
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                if best is None or times[-1] <= min(times):
                    best = r
            s = best.summary
            stages = ", ".join(f"{k} {v:.1f}" for k, v in s.get("stage_ms", {}).items())
            print(f"grid {steps[0]:g} rpm x throttle {steps[1]:g} + off x {steps[2]:g} N·m ({s['options_per_step']} options per step) | "
                  f"{name} ({s['n_steps']} steps, {s['n_distinct_steps']} distinct): best {1e3 * min(times):.1f} ms, "
                  f"median {1e3 * float(np.median(times)):.1f} ms wall per design and cycle, CPU best {1e3 * min(cpu):.1f} ms, "
                  f"median {1e3 * float(np.median(cpu)):.1f} ms [best call's stages, wall: {stages} ms] | "
                  f"{s['soc_corrected_mpg']:.2f} mpg SOC-corrected", flush=True)


if __name__ == "__main__":
    main()
