"""Wall time of enumerate + rank over the two-PG space (issue: under 30 s on 2 cores).

Run: ``.venv/bin/python benchmarks/enumerate_rank.py [--jobs 2]``. Times the library calls the CLI
uses, in a fresh temporary run folder, including joblib worker start-up.
"""

import argparse
import tempfile
import time
from pathlib import Path

from splitsearch.study.pipeline import enumerate_run, screen_run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    for i in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            run = Path(tmp)
            t0 = time.perf_counter()
            table, summary = enumerate_run(run)
            t1 = time.perf_counter()
            ranked, info = screen_run(run, "rank", args.jobs)
            t2 = time.perf_counter()
        print(
            f"run {i + 1}: enumerate {t1 - t0:.2f} s ({len(table)} designs), "
            f"rank {t2 - t1:.2f} s ({info['passed']} passed, jobs={args.jobs}), total {t2 - t0:.2f} s"
        )


if __name__ == "__main__":
    main()
