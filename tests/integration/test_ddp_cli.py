"""The ddp command on a coarse grid and a short cycle: outputs, audit, and bad input."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from splitsearch.cli import main
from splitsearch.design.codes import Design

ROOT = Path(__file__).resolve().parents[2]  # the repository root: tests do not depend on the working folder

COARSE = """
[ddp]
engine_speed_rpm = { start = 1000, stop = 2000, step = 100 }
soc = { start = 0.5, stop = 0.7, step = 0.01 }
throttle = { start = 0.0, stop = 1.0, step = 0.25 }
mg1_torque_nm = { start = -50, stop = 50, step = 5 }
"""


def coarse_prius(tmp_path, extra=COARSE):
    text = (ROOT / str(ROOT / "configs/prius_ths.toml")).read_text()
    text = text[: text.index("[ddp]")] + text[text.index("[simulation]"):]
    path = tmp_path / "prius_coarse.toml"
    path.write_text(text + extra)
    return path


def short_cycle(tmp_path, speeds):
    path = tmp_path / "short.csv"
    pd.DataFrame({"time_s": np.arange(len(speeds), dtype=float), "speed_mps": speeds}).to_csv(path, index=False)
    return path


def test_ddp_command_outputs(tmp_path, capsys):
    vehicle = coarse_prius(tmp_path)
    cycle = short_cycle(tmp_path, [0, 1, 2.5, 4, 5, 5.5, 5, 3, 1, 0])
    run = tmp_path / "run"
    code = main(["ddp", "--vehicle", str(vehicle), "--cycle", str(cycle), "--run", str(run), "--soc-target", "0.6"])
    out, err = capsys.readouterr()
    assert code == 0, err
    table = pd.read_parquet(run / "ddp.parquet")
    assert list(table.columns[:5]) == ["design_id", "design", "mode2", "vehicle", "cycle"]
    assert table["design_id"].iloc[0] == Design.parse(table["design"].iloc[0]).design_id and table["reason"].iloc[0] == ""
    assert table["feasible"].iloc[0]
    info = json.loads((run / "ddp.json").read_text())
    assert info["audit"]["balanced"]
    assert len(info["traces"]) == 5
    trajectory = pd.read_parquet(run / "ddp_trajectory.parquet")
    assert len(trajectory) == 9  # one row per 1 s step
    assert (run / "ddp_fig52.png").stat().st_size > 10_000
    assert "mpg" in out


@pytest.mark.parametrize(
    "extra, argv, fragment",
    [
        (COARSE, ["--cycle-len", "1"], "shorter than two DP steps"),
        (COARSE.replace("stop = 2000", "stop = 500"), [], "empty grid"),
        (COARSE.replace("step = 0.25", "step = 5"), [], "step 5.0 exceeds the range 0.0..1.0"),
        (COARSE, ["--charge", "magic"], "'magic' is not one of 'interpolate', 'hard', 'penalty'"),
        (COARSE, ["--soc-target", "0.9"], "must lie inside the SOC grid"),
        (COARSE, ["--mg1-control", "speedy"], "'--mg1-control': 'speedy' is not one of 'next_speed', 'torque_grid'"),
        (COARSE, ["--mode-rule", "fastest"], "'--mode-rule': 'fastest' is not one of 'optimal', 'thesis'"),
    ],
)
def test_ddp_bad_input(tmp_path, capsys, extra, argv, fragment):
    vehicle = coarse_prius(tmp_path, extra)
    speeds = [0, 1] if "--cycle-len" in argv else [0, 1, 2, 1, 0]
    argv = [a for a in argv if a not in ("--cycle-len", "1")]
    cycle = short_cycle(tmp_path, speeds)
    run = tmp_path / "run"
    code = main(["ddp", "--vehicle", str(vehicle), "--cycle", str(cycle), "--run", str(run), *argv])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and "Traceback" not in err, err
    assert not (run / "ddp.parquet").exists()


@pytest.mark.parametrize("control", ["torque_grid", "next_speed"])
def test_ddp_infeasible_cycle_names_the_step(tmp_path, capsys, control):
    # the HMMWV's input-split mode alone overspeeds an MG at 30 m/s for every engine speed: the cruise cannot be driven
    cycle = short_cycle(tmp_path, [30.0] * 6)
    text = (ROOT / str(ROOT / "configs/hmmwv.toml")).read_text()
    text = text[: text.index("[ddp]")] + text[text.index("[simulation]"):] + COARSE.replace("stop = 0.7", "stop = 0.6")
    vehicle = tmp_path / "h.toml"
    vehicle.write_text(text)
    run = tmp_path / "run"
    code = main(["ddp", "--vehicle", str(vehicle), "--design", "C0 0C S0 RS", "--cycle", str(cycle), "--run", str(run), "--no-plots",
                 "--mg1-control", control])
    err = capsys.readouterr().err
    assert code == 2 and "step 0" in err and "binding: mg1_speed" in err, err  # the same limit whichever control parametrisation
    # the first step no input sequence gets past, proved physical: demand vs max (nothing runs: every engine speed overspeeds MG1)
    assert "no input sequence gets past this step" in err and "; physical: wheel demand" in err and " kW (" in err and err.count("\n") == 1, err
    assert (run / "ddp.json").is_file()  # diagnostics kept
    row = pd.read_csv(run / "ddp.csv", keep_default_na=False).iloc[0]
    assert row["design_id"] == Design.parse("C0 0C S0 RS").design_id
    assert row["fuel_g"] == "" and row["soc_corrected_mpg"] == ""  # not 0.0 g: no fuel figure for an infeasible design
    assert "cannot follow the cycle" in row["reason"] and "mg1_speed" in row["reason"] and "physical: wheel demand" in row["reason"]
    info = json.loads((run / "ddp.json").read_text())["infeasibility"]
    assert info["verdict"] == "physical" and info["reachability"]["first_blocked_step"] == 0 and info["demand_kw"] > 0


def test_ddp_from_screen_exits_3_when_nothing_is_benchmarked(tmp_path, capsys):
    from splitsearch.study import report

    cycle = short_cycle(tmp_path, [30.0] * 6)  # infeasible for the input-split mode alone (test above)
    text = Path("configs/hmmwv.toml").read_text()
    vehicle = tmp_path / "h.toml"
    vehicle.write_text(text[: text.index("[ddp]")] + text[text.index("[simulation]"):] + COARSE.replace("stop = 0.7", "stop = 0.6"))
    code = "C0 0C S0 RS"
    for passed, why in ((False, "no survivors"), (True, "all 1 survivors are infeasible")):
        screen = tmp_path / f"screen_{passed}"
        report.write_table(pd.DataFrame({"design_id": [Design.parse(code).design_id], "design": [code], "kind": ["split+ratio"],
                                         "mode2": [""], "passed": [passed]}), screen, "mode-shift")
        rc = main(["ddp", "--vehicle", str(vehicle), "--cycle", str(cycle), "--from-screen", str(screen), "--run", str(tmp_path / "ddp"),
                   "--no-plots", "--soc-target", "0.55"])
        err = capsys.readouterr().err
        assert rc == 3, err
        assert err.startswith("error: nothing benchmarked: ") and why in err and err.count("\n") == 1


def test_ddp_from_screen_benchmarks_every_survivor(tmp_path, capsys, monkeypatch):
    """Every survivor benchmarked, with a progress line per design off a terminal (the pacer's
    interval set to zero here: normally one line at most every 10 s)."""
    from splitsearch.cli.app import _Every

    monkeypatch.setattr(_Every, "due", lambda self, final=False: True)
    screen = tmp_path / "screen"
    assert main(["enumerate", "--run", str(screen)]) == 0
    assert main(["screen", "--stage", "rank", "--run", str(screen), "--jobs", "2"]) == 0
    assert main(["screen", "--stage", "mechanical-point", "--from", "rank", "--run", str(screen)]) == 0
    assert main(["screen", "--stage", "mode-shift", "--run", str(screen)]) == 0
    capsys.readouterr()
    text = (ROOT / str(ROOT / "configs/hmmwv.toml")).read_text()
    vehicle = tmp_path / "h.toml"
    vehicle.write_text(text[: text.index("[ddp]")] + text[text.index("[simulation]"):] + COARSE.replace("stop = 50, step = 5", "stop = 300, step = 30").replace("start = -50", "start = -300"))
    cycle = short_cycle(tmp_path, [0, 1, 2.5, 4, 5, 5, 4, 2, 0])
    run = tmp_path / "ddp"
    code = main(["ddp", "--vehicle", str(vehicle), "--cycle", str(cycle), "--from-screen", str(screen), "--run", str(run),
                 "--jobs", "2", "--charge", "penalty", "--soc-target", "0.6"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "dynamic programming of the survivors: 100 %" in err and "dynamic programming of the survivors: 25 %" in err
    table = pd.read_parquet(run / "ddp.parquet")
    shift = pd.read_parquet(screen / "mode-shift.parquet")
    assert sorted(table["design"]) == sorted(shift.loc[shift["passed"], "design"])
    assert set(table["mode2"]) == set(shift.loc[shift["passed"], "mode2"])
    assert "C0 0C S0 RS" in out
    n = int(shift["passed"].sum())
    assert f"{cycle}, the vehicle file's MGs: {n} survivors of {screen}" in out  # what was benchmarked, before the rows
    assert sorted(p.name for p in run.glob("ddp_trajectory_*.parquet")) == sorted(f"ddp_trajectory_{d}.parquet" for d in shift.loc[shift["passed"], "design_id"])
