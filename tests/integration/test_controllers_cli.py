"""simulate --controller {rule-based,ecms,sdp} and compare on coarse grids and short cycles."""

import json
from pathlib import Path

import pandas as pd

from splitsearch.cli import main

ROOT = Path(__file__).resolve().parents[2]  # the repository root: tests do not depend on the working folder

COARSE = """
[ddp]
engine_speed_rpm = { start = 1000, stop = 2500, step = 100 }
soc = { start = 0.5, stop = 0.7, step = 0.01 }
throttle = { start = 0.0, stop = 1.0, step = 0.1 }
mg1_torque_nm = { start = -55, stop = 55, step = 5 }

[sdp]
speed_mps = { start = 0, stop = 30, step = 5 }
power_demand_points = 9
soc_step = 0.05
engine_power_points = 8

[ecms]
power_demand_points = 21
engine_power_points = 22
"""


def coarse_prius(tmp_path):
    text = (ROOT / "configs/prius_ths.toml").read_text()
    text = text[: text.index("[ddp]")] + text[text.index("[simulation]"):]
    path = tmp_path / "prius_coarse.toml"
    path.write_text(text + COARSE)
    return path


def test_simulate_rejects_an_unknown_controller(tmp_path, capsys):
    code = main(["simulate", "--vehicle", str(ROOT / "configs/prius_ths.toml"), "--cycle", "UDDS", "--controller", "mpc", "--run", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error:") and "allowed: rule-based, ecms, sdp" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()  # nothing written


def test_simulate_rejects_an_option_of_another_controller(tmp_path, capsys):
    code = main(["simulate", "--vehicle", str(ROOT / "configs/prius_ths.toml"), "--cycle", "UDDS", "--controller", "sdp",
                 "--equivalence-factor", "1.2", "--run", str(tmp_path / "r")])
    assert code == 2 and "only for --controller ecms" in capsys.readouterr().err


def test_simulate_with_ecms_and_with_a_saved_sdp_policy(tmp_path, capsys):
    vehicle = coarse_prius(tmp_path)
    run = tmp_path / "ecms"
    code = main(["simulate", "--vehicle", str(vehicle), "--cycle", "UDDS", "--end", "40", "--controller", "ecms",
                 "--equivalence-factor", "0.8", "--no-plots", "--run", str(run)])
    out = capsys.readouterr().out
    assert code == 0, out
    info = json.loads((run / "simulate.json").read_text())
    assert info["controller"] == "ecms" and info["controller_record"]["equivalence_factor"] == 0.8
    assert info["energy_audit"]["balanced"] and "ECMS equivalence factor 0.8000" in out
    run = tmp_path / "sdp"
    assert main(["simulate", "--vehicle", str(vehicle), "--cycle", "UDDS", "--end", "40", "--controller", "sdp", "--no-plots", "--run", str(run)]) == 0
    assert "policy iterations" in capsys.readouterr().out
    policy = run / "sdp_policy.npz"
    first = pd.read_parquet(run / "simulate.parquet")
    run2 = tmp_path / "sdp2"
    assert main(["simulate", "--vehicle", str(vehicle), "--cycle", "UDDS", "--end", "40", "--controller", "sdp", "--policy", str(policy),
                 "--no-plots", "--run", str(run2)]) == 0
    assert "loaded from" in capsys.readouterr().out
    again = pd.read_parquet(run2 / "simulate.parquet")
    assert again["fuel_rate_gps"].equals(first["fuel_rate_gps"])  # the saved policy drives the same run


def test_compare_writes_table_6_1(tmp_path, capsys):
    vehicle = coarse_prius(tmp_path)
    run = tmp_path / "cmp"
    code = main(["compare", "--vehicle", str(vehicle), "--cycles", "UDDS", "--end", "60", "--run", str(run)])
    out, err = capsys.readouterr()
    assert code == 0, err
    table = pd.read_csv(run / "compare.csv")
    assert list(table.columns[:9]) == ["controller", "cycle", "fuel_g", "mpg", "soc_start", "soc_end", "soc_corrected_mpg", "follows_cycle", "solve_s"]
    assert list(table["controller"]) == ["rule-based", "sdp", "ecms", "ddp"]
    assert table["follows_cycle"].all() and (table["soc_corrected_mpg"] > 10).all()
    assert table["energy_balanced"].all()
    for _, r in table.iterrows():  # a causal controller far from charge-sustaining is flagged (its figure leans on the correction)
        drifts = r["controller"] != "ddp" and abs(r["soc_end"] - r["soc_start"]) > 0.05
        assert (f"warning: {r['controller']} on {r['cycle']} ends at SOC" in err) == drifts
    md = (run / "compare.md").read_text()
    assert "| rule-based | SDP | ECMS | DDP benchmark |" in md
    for name in ("compare.parquet", "compare.json", "compare_mpg.png", "compare_engine_power.png", "sdp_policy.npz"):
        assert (run / name).exists(), name
    assert "energy-equivalent" in json.loads((run / "compare.json").read_text())["soc_correction"]


def test_compare_rejects_an_unknown_cycle_before_writing(tmp_path, capsys):
    code = main(["compare", "--vehicle", str(ROOT / "configs/prius_ths.toml"), "--cycles", "FTP75,NOPE", "--run", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error:") and "NOPE" in err
    assert not (tmp_path / "c").exists()


def test_compare_reports_progress_within_its_long_parts(tmp_path):
    """Newcomer probe: `compare --tune-equivalence` printed nothing for 7 minutes (the SDP solve and
    the ECMS tuning counted as one step each). Their iterations now move the progress, which never
    goes back."""
    from splitsearch.study.compare import compare_run

    seen = []
    compare_run(coarse_prius(tmp_path), ["UDDS"], tmp_path / "cmp", tune_equivalence="UDDS", end_s=60, plots=False, progress=seen.append)
    total = 2 + 4  # the SDP, ECMS, then three simulations and the DDP on one cycle
    assert seen == sorted(seen) and seen[-1] == 1.0
    assert any(0 < x < 1 / total for x in seen)  # within the SDP's policy iterations
    assert any(1 / total < x < 2 / total for x in seen)  # within ECMS's tuning simulations
    assert any(5 / total < x < 1 for x in seen)  # within the DDP's backward pass


def test_the_sdp_controller_is_held_to_the_memory_limit(tmp_path, capsys, monkeypatch):
    """Attacker probe: `[sdp] soc_step = 0.00003` grew past 9 GB under --memory-limit 1 with no
    refusal (1e-6: numpy's own 49.5 GiB error, after the run folder was made)."""
    vehicle = coarse_prius(tmp_path)
    vehicle.write_text(vehicle.read_text().replace("soc_step = 0.05", "soc_step = 0.00003"))
    monkeypatch.setenv("SPLITSEARCH_MEMORY_LIMIT_GB", "1")
    run = tmp_path / "r"
    code = main(["simulate", "--vehicle", str(vehicle), "--cycle", "UDDS", "--end", "20", "--controller", "sdp", "--run", str(run)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "the SDP controller (P_d 9 x v 7 x SOC 13334 states, 8 engine powers)" in err
    assert not run.exists()
