"""Forward-looking simulation (chapter 2) on the shipped vehicles: cycle following, step
convergence, energy audit, mode shifts, and the simulate command."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from splitsearch.powertrain import cycles
from splitsearch.cli import main
from splitsearch.sim import energy_audit, simulate
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

ROOT = Path(__file__).resolve().parents[2]  # the repository root: tests do not depend on the working folder

PRIUS = str(ROOT / "configs/prius_ths.toml")
HMMWV = str(ROOT / "configs/hmmwv.toml")


@pytest.fixture(scope="module")
def prius():
    return build_powertrain(load_vehicle_config(PRIUS))


@pytest.fixture(scope="module")
def udds_bag1_runs(prius):
    cycle = cycles.load("UDDS").truncated(505)
    return simulate(prius, cycle), simulate(prius, cycle, step_s=0.025)


def test_halving_the_step_changes_fuel_by_less_than_1_percent(udds_bag1_runs):
    coarse, fine = udds_bag1_runs
    assert coarse.summary["step_s"] == 0.05
    for key in ("fuel_g", "soc_corrected_fuel_g"):
        assert abs(coarse.summary[key] - fine.summary[key]) / fine.summary[key] < 0.01


def test_prius_follows_udds_bag_1_and_the_energy_balances(udds_bag1_runs):
    run = udds_bag1_runs[0]
    s, a = run.summary, run.audit
    assert s["follows_cycle_within_2mph"] and s["feasible"], s["verdict"]
    assert a["balanced"] and abs(a["imbalance_relative"]) <= a["tolerance_relative"]
    assert a["fuel_energy_mj"] > a["engine_shaft_mj"] > 0  # the engine is not over 100 % efficient
    assert 0.15 < a["engine_shaft_mj"] / a["fuel_energy_mj"] < 0.39  # within the map's efficiency range
    assert 20 < s["fuel_economy_mpg"] < 150
    frame = run.frame
    assert (frame["soc"].between(0.3, 0.9)).all()
    assert (frame["engine_speed_radps"] >= 0).all()
    # Eq. (4.8) kinematics hold along the whole run
    omega = frame[["engine_speed_radps", "output_speed_radps", "mg1_speed_radps", "mg2_speed_radps"]].to_numpy()
    D = run.powertrain.models[0].D_numeric(run.powertrain.gear_ratios)
    assert np.abs(omega @ D).max() < 1e-6 * np.abs(omega).max()


def test_fuelled_operation_below_the_engine_map_is_reported_not_hidden(udds_bag1_runs):
    """Newcomer probe: the rule-based Prius runs fuelled at 600-995 rpm (cranking, and its speed loop
    settling from below on the idle command) under a 1000 rpm map, and the summary said nothing."""
    run = udds_bag1_runs[0]
    s, frame = run.summary, run.frame
    map_min = run.powertrain.engine.min_speed_radps
    hit = (frame["fuel_rate_gps"] > 0) & (frame["engine_speed_radps"] < map_min * (1 - 1e-3))
    assert hit.any()  # this run has such samples, so the record must say so
    below = s["engine_below_map"]
    assert below["seconds"] == pytest.approx(hit.sum() * s["step_s"]) and below["map_min_rpm"] == pytest.approx(map_min * 30 / np.pi)
    assert below["first_time_s"] == pytest.approx(frame.loc[hit, "time_s"].iloc[0])
    assert f"engine fuelled below its map's {below['map_min_rpm']:.0f} rpm for {below['seconds']:.1f} s" in s["verdict"]
    assert s["feasible"]  # information, not a limit the run broke


def test_energy_audit_flags_a_leak():
    energy = dict.fromkeys(
        ("fuel_j", "engine_shaft_j", "mg1_shaft_j", "mg2_shaft_j", "mg1_elec_j", "mg2_elec_j", "road_j", "brake_j",
         "battery_chem_j", "battery_loss_j", "accessory_j", "clutch_j", "shift_j"),
        0.0,
    )
    energy.update(engine_shaft_j=10e6, road_j=9e6, brake_j=1e6)
    assert energy_audit(energy, 0.0)["balanced"]
    energy["road_j"] = 8.9e6  # 0.1 MJ appears from nowhere
    assert not energy_audit(energy, 0.0)["balanced"]


def test_hmmwv_input_split_follows_the_first_125_s():
    pt = build_powertrain(load_vehicle_config(HMMWV), "C0 0C S0 RS")
    run = simulate(pt, cycles.load("FTP75").truncated(125))
    assert run.summary["feasible"], run.summary["verdict"]
    assert run.audit["balanced"]


@pytest.fixture(scope="module")
def hmmwv_full():
    config = load_vehicle_config(HMMWV)
    cycle = cycles.load("FTP75")
    single = simulate(build_powertrain(config, "C0 0C S0 RS"), cycle)
    dual = simulate(build_powertrain(config, "C0 0C S0 RS", "C0 0C SR RS"), cycle)
    return single, dual


def test_hmmwv_input_split_alone_overspeeds_mg2(hmmwv_full):
    single, _ = hmmwv_full
    assert not single.summary["feasible"]
    assert "mg2_speed" in single.summary["limits_exceeded"]
    assert "mg2 speed limit exceeded" in single.summary["verdict"]


def test_hmmwv_two_mode_shifts_synchronously_and_keeps_mg2_in_range(hmmwv_full):
    single, dual = hmmwv_full
    s = dual.summary
    assert s["mode_shifts"] >= 2
    assert "mg2_speed" not in s["limits_exceeded"]
    frame = dual.frame
    changes = frame.index[frame["mode"].diff().fillna(0) != 0]
    tol = dual.powertrain.config.controller.shift_speed_tolerance_radps
    for i in changes:  # the joining shaft (MG1) is at rest when the clutch engages
        assert abs(frame["mg1_speed_radps"].iloc[i]) <= 2 * tol
    assert dual.audit["balanced"]
    # where it falls behind, the summary names the binding limits
    if not s["follows_cycle_within_2mph"]:
        assert s["limits_when_off_cycle"]


def test_simulate_command_writes_series_summary_and_plots(tmp_path, capsys):
    user_cycle = tmp_path / "short.csv"
    udds = cycles.load("UDDS")
    pd.DataFrame({"time_s": udds.time_s[:120], "speed_mps": udds.speed_mps[:120]}).to_csv(user_cycle, index=False)
    run = tmp_path / "run"
    code = main(["simulate", "--vehicle", PRIUS, "--cycle", str(user_cycle), "--run", str(run)])
    out = capsys.readouterr().out
    assert code == 0
    assert "mpg" in out and "energy audit" in out
    series = pd.read_parquet(run / "simulate.parquet")
    info = json.loads((run / "simulate.json").read_text())
    assert len(series) == int(119 / 0.05) + 1
    assert info["summary"]["cycle"] == "short"
    assert info["energy_audit"]["balanced"]
    for name in ("speed", "soc", "engine_map"):
        assert (run / f"simulate_{name}.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["--vehicle", PRIUS, "--cycle", "/nonexistent/c.csv"], "not found"),
        (["--vehicle", PRIUS, "--cycle", "FTP57"], "closest: FTP75"),
        (["--vehicle", HMMWV, "--cycle", "UDDS", "--design", "CR 0C S0 R0"], "fails the rank check"),
        (["--vehicle", HMMWV, "--cycle", "UDDS"], "no design"),
        (["--vehicle", PRIUS, "--cycle", "UDDS", "--controller", "mpc"], "allowed: rule-based, ecms, sdp"),
        (["--vehicle", str(ROOT / "configs/nope.toml"), "--cycle", "UDDS"], "not found"),
    ],
)
def test_simulate_bad_input(tmp_path, capsys, argv, fragment):
    run = tmp_path / "run"
    code = main(["simulate", *argv, "--run", str(run)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and fragment in err and "Traceback" not in err
    assert not run.exists()


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (lambda s: s.replace("mass_kg = 1368", "mass_kg = -5"), "[vehicle.mass_kg] -5: must be > 0"),
        (lambda s: s.replace("soc_max = 0.8", "soc_max = 1.2"), "[battery.soc_max] 1.2: must be <= 1"),
        (lambda s: s.replace('map = "GC_PRIUS_JPN"', 'map = "BADMAP.json"'), "strictly increasing"),
    ],
)
def test_simulate_bad_config(tmp_path, capsys, edit, fragment):
    from pathlib import Path

    bad_map = json.loads((ROOT / "splitsearch/data/components/GC_PRIUS_JPN.json").read_text())
    bad_map["torque_nm"] = bad_map["torque_nm"][::-1]
    (tmp_path / "BADMAP.json").write_text(json.dumps(bad_map))
    vehicle = tmp_path / "v.toml"
    vehicle.write_text(edit(Path(PRIUS).read_text()).replace('"BADMAP.json"', json.dumps(str(tmp_path / "BADMAP.json"))))
    run = tmp_path / "run"
    code = main(["simulate", "--vehicle", str(vehicle), "--cycle", "UDDS", "--run", str(run)])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err, err
    assert not run.exists()
