"""Counts and wall time of the three-PG space: enumerate + rank + power split (issue 16: ≤ 60 s on 2 cores).

Run: ``nice -n 15 .venv/bin/python benchmarks/enumerate_three_pg.py [--repeat 3] [--mechanical-point --jobs 2]``.
Prints the counts per step of both spaces under the issue's rules (two PGs: 756 / 576 / 504), the
time of each library step and of ``enumerate_run`` (what ``splitsearch enumerate --pgs 3`` calls,
tables written) in a fresh temporary run folder; with ``--mechanical-point`` also the mechanical-point
stage over every power-split design (``screen --stage mechanical-point --from rank``).
"""

import argparse
import tempfile
import time
from pathlib import Path

from splitsearch.design.feasibility import check_space
from splitsearch.design.pg_space import enumerate_space
from splitsearch.design.space_table import design_tables
from splitsearch.study.pipeline import enumerate_run, screen_run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--mechanical-point", action="store_true")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    for n in (2, 3):
        space = enumerate_space(n)
        verdict = check_space(space)
        print(f"{n} PGs: {space.steps} -> two-DOF {int(verdict.two_dof.sum())}, power split {int(verdict.passed.sum())}")
    for i in range(args.repeat):
        t0 = time.perf_counter()
        space = enumerate_space(3)
        t1 = time.perf_counter()
        verdict = check_space(space)
        t2 = time.perf_counter()
        _, _, summary = design_tables(3)
        t3 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            enumerate_run(Path(tmp), 3)
            t4 = time.perf_counter()
            line = (f"run {i + 1}: enumerate {t1 - t0:.2f} s ({len(space)} designs), rank + power split {t2 - t1:.2f} s "
                    f"({int(verdict.passed.sum())} pass), tables {t3 - t2:.2f} s, enumerate_run with writing {t4 - t3:.2f} s")
            if args.mechanical_point and i == 0:
                result = screen_run(Path(tmp), "mechanical-point", args.jobs, from_stage="rank")
                line += f"; mechanical-point {time.perf_counter() - t4:.1f} s ({result.info['passed']} of {result.info['in']} pass, jobs={args.jobs})"
        print(line)


if __name__ == "__main__":
    main()
