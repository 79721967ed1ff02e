"""Offline cost of the chapter-6 controllers (issue 14 goals: SDP policy iteration for the Prius at
the default grids <= 3 min on one core, ECMS map <= 30 s).

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/controllers_ch6.py [--vehicle configs/prius_ths.toml]``
(one core: numpy's BLAS threads pinned by the environment). Prints the SDP's grid, Markov chain,
policy iterations, evaluation sweeps, solve time and time per iteration, and the ECMS tables'
and map's build times.
"""

import argparse
import time

from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.sim import ecms, sdp


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--vehicle", default="configs/prius_ths.toml")
    parser.add_argument("--design", default=None)
    parser.add_argument("--mode2", default=None)
    args = parser.parse_args()
    pt = build_powertrain(load_vehicle_config(args.vehicle), args.design, args.mode2)
    t0 = time.perf_counter()
    problem = sdp.build_problem(pt)
    t1 = time.perf_counter()
    sec = pt.config.sdp
    solution = sdp.policy_iteration(problem, sec.tolerance_g, sec.max_iterations)
    t2 = time.perf_counter()
    info = problem.info
    print(f"{pt.vehicle.name} | {pt.design.code}" + (f" / {pt.mode2.code}" if pt.mode2 else ""))
    print(f"SDP grid: {info['grid']}; {info['states']} states")
    print(f"Markov chain: {info['markov_observations']} transitions from {', '.join(info['training_cycles'])}; "
          f"{info['markov_rows_visited']} of {info['markov_rows']} rows visited, the rest smoothed")
    print(f"SDP build (chain + model): {t1 - t0:.1f} s")
    print(f"SDP policy iteration: {solution.iterations} iterations (converged: {solution.converged}), "
          f"evaluation sweeps {solution.evaluation_sweeps}, {t2 - t1:.1f} s, {(t2 - t1) / solution.iterations:.2f} s per iteration")
    t3 = time.perf_counter()
    tables = ecms.build_tables(pt)
    t4 = time.perf_counter()
    ecms.ecms_map(pt, tables, pt.config.ecms.equivalence_factor)
    t5 = time.perf_counter()
    n = len(tables.power_demand_w) * len(tables.speed_mps) * len(tables.soc)
    print(f"ECMS: {len(tables.power_demand_w)} P_d x {len(tables.speed_mps)} v x {len(tables.soc)} SOC = {n} map points, "
          f"{len(tables.engine_power_w)} candidates, {len(tables.fuel_gps)} mode(s); tables {t4 - t3:.2f} s, map {t5 - t4:.2f} s")


if __name__ == "__main__":
    main()
