"""Wall time of the whole three-PG search (issue 16 item 5: goal <= 30 min on 2 cores), stage by stage.

Run: ``nice -n 15 .venv/bin/python benchmarks/three_pg_search.py [--config configs/three_pg.toml] [--fresh]``.
Runs ``splitsearch run --config CONFIG`` (``--fresh``: in an empty run folder, so nothing is reused),
then prints each stage's time from the run's ``summary.json`` (``stage_times``) and the total.
"""

import argparse
import json
import shutil
import time
from pathlib import Path

from splitsearch.cli import main as cli
from splitsearch.study.three_pg_config import load_three_pg_config


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--config", type=Path, default=Path(__file__).resolve().parents[1] / "configs/three_pg.toml")
    parser.add_argument("--fresh", action="store_true", help="remove the run folder first")
    args = parser.parse_args()
    run = Path(load_three_pg_config(args.config).run.dir)
    if args.fresh and run.exists():
        shutil.rmtree(run)
    start = time.perf_counter()
    code = cli(["run", "--config", str(args.config)])
    wall = time.perf_counter() - start
    times = json.loads((run / "summary.json").read_text()).get("stage_times", {})
    for name, t in times.items():
        if isinstance(t, dict):
            print(f"{name:<18} {t['seconds']:>8.1f} s" + ("  (reused)" if t.get("reused") else ""))
    print(f"{'total':<18} {wall:>8.1f} s wall (exit {code})")


if __name__ == "__main__":
    main()
