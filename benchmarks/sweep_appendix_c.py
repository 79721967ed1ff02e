"""Wall time of the Appendix C sweep (thesis section 5.2): 250 DDP points on FTP75, and the 1 -> N worker speed-up.

Run (heavy: 30-80 s of one core per feasible point under the default control, less for an infeasible one):
``nice -n 10 .venv/bin/python benchmarks/sweep_appendix_c.py [--jobs 2 | --scheduler local:2] [--run DIR]``
for the full sweep (resumes in DIR unless ``--force``), or ``--subset`` for 12 points (PT1 and PT2 at
MG1/MG2 = 20/40 kW, K1 in {1.6, 2.0, 2.4} x K2 in {1.6, 2.2}) run once with 1 worker and once with
``--jobs`` workers in fresh folders, printing the per-point time and the speed-up.
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from splitsearch.study.sweep import load_sweep_config, run_sweep


def _line(label, result, n):
    t = result.table
    ok = t[t["status"] != "error"]
    return (f"{label}: {n} points in {result.seconds:.1f} s wall ({result.seconds / max(n, 1):.2f} s per point), "
            f"mean solve {ok['solve_s'].mean():.2f} s per point on one core, {int(t['feasible'].sum())} feasible, "
            f"{int((t['status'] == 'error').sum())} errors, engine: {result.engine}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--config", default="configs/sweep_appendix_c.toml")
    parser.add_argument("--run", default="results/appendix_c")
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--force", action="store_true")
    parser.add_argument("--subset", action="store_true", help="12 points, 1 worker then --jobs workers (default 2)")
    args = parser.parse_args()
    config = load_sweep_config(Path(args.config))
    if args.subset:
        small = config.model_copy(update={
            "ratings": config.ratings.model_validate({"pairs": [[20, 40]]}),
            "ratios": config.ratios.model_validate({"k1": [1.6, 2.0, 2.4], "k2": [1.6, 2.2]}),
        })
        n = 12
        times = {}
        for jobs in (1, args.jobs or 2):
            with tempfile.TemporaryDirectory(prefix="sweep-bench-") as tmp:
                result = run_sweep(small, Path(tmp), jobs=jobs, reports=False)
                times[jobs] = result.seconds
                print(_line(f"subset, jobs {jobs}", result, n), flush=True)
                if jobs == 1:
                    print(result.table[["design_name", "mg1_kw", "mg2_kw", "k1", "k2", "status", "soc_corrected_mpg", "solve_s",
                                        "binding_constraint"]].to_string(), flush=True)
        jobs = args.jobs or 2
        print(f"speed-up 1 -> {jobs} workers: {times[1] / times[jobs]:.2f}x")
        return
    start = time.perf_counter()
    result = run_sweep(config, Path(args.run), jobs=args.jobs, scheduler=args.scheduler, force=args.force,
                       progress=lambda d, f, t: print(f"  {d}/{t} done, {f} failed, {time.perf_counter() - start:.0f} s", flush=True))
    print(_line("appendix C", result, len(result.table)))
    print(f"computed {result.computed}, resumed {result.skipped}; summary: {json.dumps(result.table['status'].value_counts().to_dict())}")
    print(f"tables and plots in {args.run}/ (sweep.csv, appendix_c.md, best.csv, infeasible.csv, contour_*.png)")


if __name__ == "__main__":
    main()
