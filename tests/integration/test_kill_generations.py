"""Kill -9 at many moments of ``screen --stage all`` and ``ddp`` (issue 10): a run folder never
holds a mixed generation, and the next run leaves no debris.

Each killed run is a forked child of this process (no interpreter start-up per kill; each run
recovers the folder first, so it is also the "next run" of the one killed before) whose file
operations (Parquet, CSV and text writes, renames) are counted; the child SIGKILLs itself just
before or just after the N-th one: with a temporary file present, at the moment a file is
replaced, between two files of one step, or between the journal and the renames. The runs
alternate between two inputs with different outputs (launch power 40 kW: 1 design passes
drivability; 20 kW: 3 pass; cycles of 8 and 11 s for the DDP), so a mix of generations shows.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from splitsearch.cli import main
from splitsearch.design.space import enumerate_designs
from splitsearch.screen.registry import STAGE_NAMES
from splitsearch.study import report
from splitsearch.study.pipeline import funnel_rows

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")

REPO = Path(__file__).resolve().parents[2]
CODES = ["C0 0C S0 RS", "R0 CC S0 0S", "S0 CC R0 0S", "0C C0 SS RR"]
COARSE_LAUNCH = """
[drivability]
power_kw = {power}
step_s = 1.0
engine_speed_rpm = {{ start = 1000, stop = 3000, step = 200 }}
throttle = {{ start = 0.0, stop = 1.0, step = 0.25 }}
mg1_torque_nm = {{ start = -300, stop = 300, step = 50 }}
"""
COARSE_DDP = """
[ddp]
engine_speed_rpm = { start = 1000, stop = 2000, step = 250 }
soc = { start = 0.5, stop = 0.7, step = 0.02 }
throttle = { start = 0.0, stop = 1.0, step = 0.25 }
mg1_torque_nm = { start = -50, stop = 50, step = 10 }
"""


def _patch_counting(kill_at: int | None, counter: list[int]) -> None:
    """Count every file operation (before and after each); SIGKILL this process at ``kill_at``."""

    def tick():
        counter[0] += 1
        if counter[0] == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

    def wrap(fn):
        def counted(*args, **kwargs):
            tick()
            out = fn(*args, **kwargs)
            tick()
            return out

        return counted

    os.replace = wrap(os.replace)
    os.rename = wrap(os.rename)
    pd.DataFrame.to_parquet = wrap(pd.DataFrame.to_parquet)
    pd.DataFrame.to_csv = wrap(pd.DataFrame.to_csv)
    Path.write_text = wrap(Path.write_text)


def _run(argv: list[str], kill_at: int | None = None) -> tuple[str, int]:
    """Run the CLI in a forked child: ("killed", ticks) or ("exit", code); ticks counted when not killed."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        os.close(read)
        code, counter = 99, [0]
        try:
            _patch_counting(kill_at, counter)
            code = main(argv)
        finally:
            os.write(write, str(counter[0]).encode())
            os._exit(code if isinstance(code, int) else 98)
    os.close(write)
    deadline = time.monotonic() + 120
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            pytest.fail(f"child hung: {argv} kill_at={kill_at}")
        time.sleep(0.02)
    ticks = os.read(read, 64).decode() or "0"
    os.close(read)
    if os.WIFSIGNALED(status):
        assert os.WTERMSIG(status) == signal.SIGKILL
        return "killed", int(ticks)
    return "exit", os.WEXITSTATUS(status)


def _ticks(argv: list[str]) -> int:
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        counter = [0]
        try:
            _patch_counting(None, counter)
            main(argv)
        finally:
            os.write(write, str(counter[0]).encode())
            os._exit(0)
    os.close(write)
    os.waitpid(pid, 0)
    n = int(os.read(read, 64).decode() or 0)
    os.close(read)
    return n


def _debris(run: Path) -> list[str]:
    return sorted(p.name for p in run.iterdir() if p.name.startswith("."))


def _check_screen_folder(run: Path) -> None:
    summary = report.read_summary(run)  # a reader: recovers first
    assert not _debris(run), _debris(run)
    for stage in [s for s in STAGE_NAMES if s in summary]:
        parquet = pd.read_parquet(run / f"{stage}.parquet")
        csv = pd.read_csv(run / f"{stage}.csv", keep_default_na=False)
        info = summary[stage]
        assert len(parquet) == len(csv) == info["in"], stage
        assert int(parquet["passed"].sum()) == int((csv["passed"].astype(str) == "True").sum()) == info["passed"], stage
        assert list(parquet["design"]) == list(csv["design"]), stage
    assert summary.get("funnel", []) == funnel_rows(summary)  # the funnel entry is of the same generation
    if "drivability" in summary:
        assert summary["drivability"]["criteria_hash"] == summary["screening_criteria"]["hash"]


def _check_ddp_folder(run: Path) -> None:
    report.recover(run)
    assert not _debris(run), _debris(run)
    if not (run / "ddp.json").exists():
        assert not (run / "ddp.parquet").exists() and not (run / "ddp.csv").exists()
        return
    info = json.loads((run / "ddp.json").read_text())
    table = pd.read_parquet(run / "ddp.parquet")
    csv = pd.read_csv(run / "ddp.csv")
    trajectory = pd.read_parquet(run / "ddp_trajectory.parquet")
    assert table["cycle"].iloc[0] == csv["cycle"].iloc[0] == info["cycle"]
    assert table["fuel_g"].iloc[0] == pytest.approx(csv["fuel_g"].iloc[0]) and table["fuel_g"].iloc[0] == pytest.approx(info["fuel_g"])
    assert len(trajectory) == {"cyc_a": 7, "cyc_b": 10}[info["cycle"]]
    for plot in info.get("plots", []):
        assert Path(plot).is_file()


def _kill_points(total: int, count: int) -> list[int]:
    return sorted({int(x) for x in np.linspace(1, total, count)})


def test_kills_during_screen_all_never_mix_generations(tmp_path, capsys):
    run = tmp_path / "run"
    enum = enumerate_designs(2)
    with report.Generation(run) as gen:
        gen.write_table(enum[enum["design"].isin(CODES)].reset_index(drop=True), "enumerate")
    criteria = []
    for power in (40, 20):
        path = tmp_path / f"criteria_{power}.toml"
        path.write_text(f'vehicle = "{REPO / "configs/hmmwv.toml"}"\n' + COARSE_LAUNCH.format(power=power))
        criteria.append(path)
    argv = [["screen", "--stage", "all", "--run", str(run), "--config", str(c)] for c in criteria]
    assert _run(argv[0]) == ("exit", 0)
    _check_screen_folder(run)
    passed = [report.read_summary(run)["drivability"]["passed"]]
    total = _ticks(argv[1])
    kills = _kill_points(total, 14)
    for i, kill_at in enumerate(kills):
        outcome, _ = _run(argv[i % 2], kill_at)  # each killed run is also the next run of the one before
        assert outcome == "killed"
        _check_screen_folder(run)
        passed.append(report.read_summary(run)["drivability"]["passed"])
        if i % 5 == 4:
            assert _run(argv[(i + 1) % 2]) == ("exit", 0)  # a complete next run
            _check_screen_folder(run)
    assert _run(argv[0]) == ("exit", 0)
    _check_screen_folder(run)
    capsys.readouterr()
    assert len(kills) >= 12
    assert set(passed) == {1, 3}  # both inputs were seen: a mix would have shown


def test_kills_during_ddp_never_mix_generations(tmp_path, capsys):
    text = (REPO / "configs/prius_ths.toml").read_text()
    vehicle = tmp_path / "prius.toml"
    vehicle.write_text(text[: text.index("[ddp]")] + text[text.index("[simulation]"):] + COARSE_DDP)
    cycles = []
    for name, speeds in (("cyc_a", [0, 1, 2.5, 4, 4.5, 3, 1, 0]), ("cyc_b", [0, 1, 2, 3.5, 5, 5.5, 5, 4, 2, 1, 0])):
        path = tmp_path / f"{name}.csv"
        pd.DataFrame({"time_s": np.arange(len(speeds), dtype=float), "speed_mps": speeds}).to_csv(path, index=False)
        cycles.append(path)
    run = tmp_path / "ddp"
    argv = [["ddp", "--vehicle", str(vehicle), "--cycle", str(c), "--run", str(run), "--charge", "penalty", "--soc-target", "0.6"]
            for c in cycles]
    total = _ticks(argv[1])
    assert _run(argv[0]) == ("exit", 0)
    _check_ddp_folder(run)
    kills = _kill_points(total, 10)
    for i, kill_at in enumerate(kills):
        outcome, _ = _run(argv[(i + 1) % 2], kill_at)
        assert outcome == "killed"
        _check_ddp_folder(run)
        if i % 4 == 3:
            assert _run(argv[i % 2]) == ("exit", 0)
            _check_ddp_folder(run)
    assert _run(argv[0]) == ("exit", 0)
    _check_ddp_folder(run)
    capsys.readouterr()
    assert len(kills) >= 8


def _check_finalists_folder(run: Path, lengths: dict[int, int]) -> None:
    """The finalists step's outputs are of one generation: the table (Parquet and CSV), the
    ``finalists/`` folders, the trajectories' length (the cycle cut), ``report.md`` and the summary."""
    report.recover(run)
    assert _debris(run) == [report.LOCK_FILE], _debris(run)
    table = pd.read_parquet(run / "finalists.parquet")
    csv = pd.read_csv(run / "finalists.csv")
    assert list(table["design_id"]) == list(csv["design_id"]) and len(table)
    assert sorted(p.name for p in (run / "finalists").iterdir()) == sorted(table["design_id"])
    text = (run / "report.md").read_text()
    end = int(text.split("first ")[1].split(" s of each cycle")[0])
    trajectories = sorted((run / "finalists").glob("*/ddp_trajectory_ftp75.parquet"))  # a design that cannot follow has none
    assert trajectories and all(len(pd.read_parquet(path)) == lengths[end] for path in trajectories)
    for _, r in table.iterrows():
        assert f"| `{r['design']}` |" in text
        assert (f"{r['ftp75_mpg']:.2f}" if r["ftp75_feasible"] else f"FTP75: cannot follow ({r['ftp75_reason']})") in text
    assert report.read_summary(run)["finalists"]["designs"] == len(table)


def test_kills_during_the_main_jobs_finalists_step_never_mix_generations(tmp_path, capsys, monkeypatch):
    """Attacker probe: a kill between ``finalists.parquet`` and ``report.md`` left the two of
    different runs. The step is one generation now, ``finalists/`` included. The screening is read
    from a prepared folder (the stages' own kills are tested above); the two inputs cut FTP75 at
    25 and 30 s. Every third killed run starts with no DDP cache, so kills also land while the
    DDPs run and their cache entries are written."""
    import shutil

    import main_job_helpers

    run, argv = main_job_helpers.prepare(tmp_path, monkeypatch)
    lengths = {}
    for end, args in zip((25, 30), argv):
        assert _run(args) == ("exit", 0)
        lengths[end] = len(pd.read_parquet(next((run / "finalists").glob("*/ddp_trajectory_ftp75.parquet"))))
    assert lengths[25] != lengths[30]
    _check_finalists_folder(run, lengths)
    total = _ticks(argv[0])
    kills = _kill_points(total, 9)
    seen = set()
    for i, kill_at in enumerate(kills):
        if i % 3 == 2:
            shutil.rmtree(run / "ddp_cache")
        outcome, _ = _run(argv[i % 2], kill_at)
        assert outcome == "killed"
        _check_finalists_folder(run, lengths)
        seen.add(len(pd.read_parquet(next((run / "finalists").glob("*/ddp_trajectory_ftp75.parquet")))))
    capsys.readouterr()
    assert len(kills) >= 8 and seen == set(lengths.values())  # both inputs were seen: a mix would have shown
