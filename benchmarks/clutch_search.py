"""Wall time of the clutch-placement search on the whole two-PG space (issue 15: <= 5 min on 2
cores), and the brute-force twin's counts on the same space (tests/unit/clutch_twin.py).

Run: ``nice -n 10 .venv/bin/python benchmarks/clutch_search.py [--jobs 2] [--run results/clutch-bench] [--twin]``.
From a fresh folder: enumerate, rank, then the clutches stage, each timed.
"""

import argparse
import json
import sys
import time
from fractions import Fraction
from pathlib import Path

from splitsearch.study.clutches import clutches_run
from splitsearch.study.pipeline import enumerate_run, screen_run
from splitsearch.study.report import read_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--run", type=Path, default=Path("results/clutch-bench"))
    parser.add_argument("--twin", action="store_true", help="also count with the brute-force twin on the whole space")
    args = parser.parse_args()
    t0 = time.perf_counter()
    enumerate_run(args.run)
    t1 = time.perf_counter()
    screen_run(args.run, "rank", args.jobs)
    t2 = time.perf_counter()
    info = clutches_run(args.run, args.jobs)
    t3 = time.perf_counter()
    print(f"enumerate {t1 - t0:.1f} s, rank {t2 - t1:.1f} s, clutches {t3 - t2:.1f} s (search {info['seconds']:.1f} s), "
          f"total {t3 - t0:.1f} s, jobs={args.jobs}")
    print(json.dumps(info["steps"]), json.dumps(info["by_placement"]))
    if args.twin:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "unit"))
        import clutch_twin

        rank = read_table(args.run, "rank")
        codes = rank.loc[rank["passed"], "design"].tolist()
        start = time.perf_counter()
        twin = clutch_twin.counts(codes, (Fraction(2), Fraction(2)))
        same = twin == {"steps": info["steps"], "by_placement": info["by_placement"]}
        print(f"twin {time.perf_counter() - start:.1f} s: {json.dumps(twin['steps'])} -> {'agrees' if same else 'DIFFERS'}")


if __name__ == "__main__":
    main()
