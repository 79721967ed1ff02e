"""Issue 11 item 4's figures: the GM and Timken two-modes and their MG-relabelled twins in the HMMWV
at 30 kW on FTP75 and HWFET (engine-off state on, mg1_control next_speed): feasible, or the first
blocking step, the verdict and demand vs max.

Run (slow: one DDP per design and cycle, ~1-4 min each on one core, one at a time):
``nice -n 15 .venv/bin/python benchmarks/ddp_infeasibility.py [--run results/reach/final]``. Each run
goes through ``splitsearch ddp`` into RUN/<name>_<cycle>/ (skipped where its ddp.json exists), then
the table is printed from the ddp.json files.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

from splitsearch.dp.infeasibility import describe

DESIGNS = {
    "GM": ("C0 0C S0 RS", "C0 0C SR RS"),
    "GM twin": ("C0 0C RS S0", "C0 0C RS SR"),
    "Timken": ("R0 CC S0 0S", "R0 CC SR 0S"),
    "Timken twin": ("R0 CC 0S S0", "R0 CC 0S SR"),
}
CYCLES = ("FTP75", "HWFET")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("results/reach/final"))
    parser.add_argument("--vehicle", default="configs/hmmwv.toml")
    args = parser.parse_args()
    for name, (code, mode2) in DESIGNS.items():
        for cycle in CYCLES:
            out = args.run / f"{name.replace(' twin', 'twin')}_{cycle}"
            if not (out / "ddp.json").is_file():
                subprocess.run([sys.executable, "-m", "splitsearch", "ddp", "--vehicle", args.vehicle, "--design", code, "--mode2", mode2,
                                "--cycle", cycle, "--mg1-control", "next_speed", "--mg1-kw", "30", "--mg2-kw", "30", "--no-plots",
                                "--run", str(out)], check=False)
            s = json.loads((out / "ddp.json").read_text())
            if s["feasible"]:
                print(f"{name:<12} {cycle:<6} feasible: {s['soc_corrected_mpg']:.2f} mpg SOC-corrected (solve {s['solve_s']:.0f} s)")
            else:
                d = s["infeasibility"]
                print(f"{name:<12} {cycle:<6} {describe(d)} (solve {s['solve_s']:.0f} s, explanation {d.get('explain_s', float('nan')):.0f} s)")


if __name__ == "__main__":
    main()
