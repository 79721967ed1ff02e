"""`splitsearch sweep` end to end on a tiny sweep, and the printed `splitsearch ddp` command of a point
reproducing that point exactly through the --k1/--k2/--mg1-kw/--mg2-kw overrides; bad input."""

import json
import shlex

import numpy as np
import pandas as pd
import pytest

import sweep_helpers
from splitsearch.cli import main


def test_sweep_progress_off_a_terminal_beats_while_no_point_finishes(capsys):
    """Newcomer probe: a 36-point sweep printed its first line after 2:27 (when 4 points had finished),
    though a log is promised a line every 10-30 s."""
    import time

    from splitsearch.cli.app import _with_sweep_progress

    def work(progress):
        progress(3, 0, 10)  # 3 found done on resume
        time.sleep(0.6)  # no point finishes for a few intervals
        progress(10, 1, 10)
        return "done"

    assert _with_sweep_progress(work, interval_s=0.1, first_s=0.2) == "done"
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("sweep: 3/10 points, 0 failed, elapsed 0:00")  # after first_s, though no point has finished
    assert sum(line.startswith("sweep: 3/10 points") for line in lines) >= 2  # and on while nothing moves
    assert lines[-1].startswith("sweep: 10/10 points, 1 failed")  # the last one always


def test_sweep_command_and_the_rerun_command_of_a_point(tmp_path, capsys, monkeypatch):
    path = sweep_helpers.write_sweep(tmp_path, pairs=((40, 20),), k1=(1.6, 2.2), k2=(1.8,), designs=("PT2",), end_s=25)
    run = tmp_path / "run"
    assert main(["sweep", "--config", str(path), "--run", str(run), "--jobs", "1"]) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert "2 points (2 computed, 0 already done)" in out and "best PT2 on FTP75[0:25s]" in out
    assert "sweep: 2/2 points, 0 failed, elapsed " in captured.err  # off a terminal, progress as lines (the last one always)
    assert main(["sweep", "--config", str(path), "--run", str(run), "--jobs", "1"]) == 0
    assert "2 points (0 computed, 2 already done)" in capsys.readouterr().out
    table = pd.read_parquet(run / "sweep.parquet")
    point = table.iloc[1]
    assert point["status"] == "ok" and point["k1"] == 2.2
    argv = shlex.split(point["command"])
    assert argv[:2] == ["splitsearch", "ddp"] and "--k1" in argv and "--mg1-kw" in argv
    assert main(argv[1:] + ["--run", str(tmp_path / "one"), "--no-plots"]) == 0, capsys.readouterr().err
    alone = json.loads((tmp_path / "one" / "ddp.json").read_text())
    assert alone["soc_corrected_mpg"] == point["soc_corrected_mpg"]  # the same point, to the last digit
    assert alone["fuel_g"] == point["fuel_g"]
    # the overrides are recorded with the result, in the json and the table (not only in the command)
    assert (alone["mg1_kw"], alone["mg2_kw"], alone["gear_ratios_K"]) == (40, 20, "2.2 1.8")
    row = pd.read_csv(tmp_path / "one" / "ddp.csv").iloc[0]
    assert (row["mg1_kw"], row["mg2_kw"], row["gear_ratios_K"]) == (40, 20, "2.2 1.8")
    assert np.isfinite(point["engine_on_share"]) and 0 <= point["engine_on_share"] <= 1


@pytest.mark.parametrize("argv, fragment", [
    (["sweep", "--config", "CFG", "--run", "RUN", "--scheduler", "somewhere"], "--scheduler 'somewhere': allowed: tcp://HOST:PORT"),
    (["sweep", "--config", "CFG", "--run", "RUN", "--scheduler", "local:0"], "local:N needs a worker count N of 1 to"),
    (["sweep", "--config", "CFG", "--run", "RUN", "--scheduler", "local:100000"], "local:N needs a worker count N of 1 to"),
    (["sweep", "--config", "CFG", "--run", "RUN", "--jobs", "2", "--scheduler", "local:2"], "either --jobs or --scheduler"),
    (["sweep", "--config", "CFG", "--run", "RUN", "--jobs", "0"], "--jobs"),
    (["sweep", "--config", "CFG", "--run", "RUN", "--jobs", "-2"], "must be >= 1, or -1 for all cores"),
    (["sweep", "--config", "CFG", "--run", "RUN", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler tcp://127.0.0.1:1: cannot connect"),
    (["ddp", "--vehicle", "configs/prius_ths.toml", "--cycle", "FTP75", "--k2", "2", "--run", "RUN"],
     "--k2 2: design 'C R S out' has 1 planetary gear, so only --k1 applies"),
    (["sweep", "--config", "missing.toml", "--run", "RUN"], "config file 'missing.toml' not found"),
    (["ddp", "--vehicle", "configs/hmmwv.toml", "--cycle", "FTP75", "--design", "C0 0C S0 RS", "--k1", "0.5", "--run", "RUN"],
     "--k1 0.5: must be > 1"),
    (["simulate", "--vehicle", "configs/hmmwv.toml", "--cycle", "FTP75", "--design", "C0 0C S0 RS", "--mg2-kw", "-1", "--run", "RUN"],
     "--mg2-kw -1.0: must be within 0.1-10000 kW"),
    (["ddp", "--vehicle", "configs/hmmwv.toml", "--cycle", "FTP75", "--design", "C0 0C S0 RS", "--mg1-kw", "20",
      "--battery-rule", "more", "--run", "RUN"], "--battery-rule 'more': allowed: carry-mg-power, fixed"),
])
def test_bad_input_is_one_error_line_and_exit_2(tmp_path, capsys, argv, fragment):
    config = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6,), designs=("PT1",))
    argv = [str(config) if a == "CFG" else str(tmp_path / "run") if a == "RUN" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and fragment in err and "\n" not in err
    assert not (tmp_path / "run").exists()


def test_simulate_takes_the_overrides(tmp_path, capsys):
    assert main(["simulate", "--vehicle", "configs/hmmwv.toml", "--cycle", "FTP75", "--end", "20", "--design", "C0 0C S0 RS",
                 "--mode2", "C0 0C SR RS", "--k1", "1.6", "--k2", "2.4", "--mg1-kw", "40", "--mg2-kw", "20",
                 "--run", str(tmp_path), "--no-plots"]) == 0
    info = json.loads((tmp_path / "simulate.json").read_text())["powertrain"]
    assert info["gear_ratios_K"] == [1.6, 2.4]
    assert "(40.0 kW)" in info["mg1"] and "(20.0 kW)" in info["mg2"]
