"""Wall time of enumerate + all four screening stages on the two-PG space (goal: < 60 s on 2 cores).

Run: ``.venv/bin/python benchmarks/screen_all.py [--jobs 2]``. Uses configs/screening.toml. Also
runs mechanical-point and mode-shift from the rank survivors (``--from rank``), since with the
default criteria no design passes drivability.
"""

import argparse
import tempfile
import time
from pathlib import Path

from splitsearch.study.pipeline import enumerate_run, screen_run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    config = Path("configs/screening.toml")
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp)
        t0 = time.perf_counter()
        enumerate_run(run)
        times = {"enumerate": time.perf_counter() - t0}
        for stage in ("rank", "drivability", "mechanical-point", "mode-shift"):
            t = time.perf_counter()
            _, info = screen_run(run, stage, args.jobs, config)
            times[stage] = time.perf_counter() - t
            print(f"{stage:<17} in {info['in']:>5}  passed {info['passed']:>4}  {times[stage]:6.2f} s")
        total = time.perf_counter() - t0
        print(f"enumerate {times['enumerate']:.2f} s; enumerate + four stages: {total:.2f} s (jobs={args.jobs})")
        t = time.perf_counter()
        _, a = screen_run(run, "mechanical-point", args.jobs, config, "rank")
        _, b = screen_run(run, "mode-shift", args.jobs, config)
        print(f"from rank: mechanical-point {a['in']} -> {a['passed']}, mode-shift {b['in']} -> {b['passed']} ({time.perf_counter() - t:.2f} s)")


if __name__ == "__main__":
    main()
