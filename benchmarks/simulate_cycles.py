"""Wall time and results of the forward-looking simulation on the shipped vehicles.

Run: ``.venv/bin/python benchmarks/simulate_cycles.py``. Prints, per run, the step, wall time,
raw and SOC-corrected mpg, SOC end, the verdict and the energy-audit imbalance.
"""

import time

from splitsearch.powertrain import cycles
from splitsearch.sim import simulate
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

RUNS = [
    ("configs/prius_ths.toml", None, None, "FTP75"),
    ("configs/prius_ths.toml", None, None, "UDDS"),
    ("configs/prius_ths.toml", None, None, "HWFET"),
    ("configs/prius_ths.toml", None, None, "US06"),
    ("configs/hmmwv.toml", "C0 0C S0 RS", None, "FTP75"),
    ("configs/hmmwv.toml", "C0 0C S0 RS", "C0 0C SR RS", "FTP75"),
]


def main() -> None:
    for vehicle, design, mode2, cycle in RUNS:
        pt = build_powertrain(load_vehicle_config(vehicle), design, mode2)
        start = time.perf_counter()
        result = simulate(pt, cycles.load(cycle))
        s = result.summary
        print(
            f"{pt.vehicle.name[:22]:<22} {s['design']:<12} {str(s['mode2'] or ''):<12} {cycle:<6} "
            f"{time.perf_counter() - start:5.1f} s  mpg {s['fuel_economy_mpg']:6.2f}  corrected {s['soc_corrected_mpg']:6.2f}  "
            f"SOC {s['soc_start']:.3f}->{s['soc_end']:.3f}  imbalance {s['energy_imbalance_relative']:+.1e}\n    {s['verdict']}"
        )


if __name__ == "__main__":
    main()
