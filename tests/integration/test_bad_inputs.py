"""Bad input of every kind, as a new user or an attacker would give it (issue 10).

Each case runs the CLI in-process on a workspace of good and bad files and asserts the README's
promise: exit code 2, exactly one line on stderr and it starts with ``error:``, no traceback, and
not one file or folder of the workspace created, changed or removed (outputs go inside it).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pandas as pd
import pytest

from conftest import _rank_table  # the session's rank table (a module fixture cannot take the per-test copy)

from splitsearch.cli import main
from splitsearch.design.space import enumerate_designs
from splitsearch.design.codes import code_id
from splitsearch.study import report

REPO = Path(__file__).resolve().parents[2]
HMMWV = (REPO / "configs/hmmwv.toml").read_text()
PRIUS = (REPO / "configs/prius_ths.toml").read_text()
SCREENING = (REPO / "configs/screening.toml").read_text().replace('"hmmwv.toml"', f'"{REPO / "configs/hmmwv.toml"}"')
DATA = REPO / "splitsearch/data/components"
DESIGN = "C0 0C S0 RS"  # the GM two-mode's first mode (passes the rank check, regular at K = 2)
SINGULAR_AT_2 = "0C C0 RR SS"  # singular when K1 = K2


def _component(name: str, **changes) -> str:
    data = json.loads((DATA / f"{name}.json").read_text())
    data.update(changes)
    return json.dumps(data)


def _vehicle(old: str, new: str, base: str = HMMWV) -> str:
    assert old in base, old
    return base.replace(old, new, 1)


def _csv(rows) -> str:
    return "time_s,speed_mps\n" + "".join(f"{t},{v}\n" for t, v in rows)


FILES = {
    # configs (main job and screening criteria)
    "bad_utf8.toml": b"\xff\xfe[run]\n",
    "not_toml.toml": "[run\n",
    "crit_power_inf.toml": SCREENING.replace("power_kw = 100 ", "power_kw = inf "),
    "crit_power_nan.toml": SCREENING.replace("power_kw = 100 ", "power_kw = nan "),
    "crit_grid_stop_inf.toml": SCREENING.replace("throttle = { start = 0.0, stop = 1.0,", "throttle = { start = 0.0, stop = inf,"),
    "crit_grid_overshoot.toml": SCREENING.replace("throttle = { start = 0.0, stop = 1.0, step = 0.05 }", "throttle = { start = 0.0, stop = 1.0, step = 1.6 }"),
    "crit_start_speed.toml": SCREENING.replace("start_speed_mps = 0 ", "start_speed_mps = 1e9 "),
    "crit_ratio_inf.toml": SCREENING.replace("gear_ratios = [2.0, 2.0]", "gear_ratios = [inf, 2.0]"),
    "crit_unknown_key.toml": SCREENING + "\n[extra]\nx = 1\n",
    "crit_no_vehicle.toml": SCREENING.replace(str(REPO / "configs/hmmwv.toml"), "nowhere/none.toml"),
    "crit_duration_neg.toml": SCREENING.replace("duration_s = 15 ", "duration_s = -15 "),
    "crit_range_empty.toml": SCREENING.replace("launch = { low = 1.5, high = 4.0 }", "launch = { low = 4.0, high = 1.5 }"),
    "crit_bad_utf8.toml": b"vehicle = \"\xe9\"\n",
    "main_jobs_1000.toml": '[run]\ndir = "out_main"\njobs = 1000\n[search]\nstages = ["rank"]\n',
    "main_no_criteria.toml": '[run]\ndir = "out_main"\njobs = 1\n[search]\nstages = ["rank", "drivability"]\ncriteria = "nowhere.toml"\n',
    "main_no_vehicle.toml": '[run]\ndir = "out_main"\njobs = 1\n[search]\nstages = ["rank", "mechanical-point", "mode-shift"]\n'
    'criteria = "crit_ok.toml"\n[ddp]\nvehicle = "nowhere.toml"\n',
    "main_bad_stage.toml": '[run]\ndir = "out_main"\n[search]\nstages = ["rank", "warp"]\n',
    "main_end_inf.toml": '[run]\ndir = "out_main"\n[ddp]\nend_s = inf\n',
    "main_grid_step_inf.toml": '[run]\ndir = "out_main"\n[ddp]\ngrid_steps = { soc = inf }\n',
    "main_bad_cycle.toml": '[run]\ndir = "out_main"\njobs = 1\n[search]\nstages = ["rank", "mechanical-point", "mode-shift"]\n'
    'criteria = "crit_ok.toml"\n[ddp]\nvehicle = "veh_ok.toml"\ncycles = ["NOPE"]\n',
    "crit_ok.toml": SCREENING,
    "crit_fine_throttle.toml": SCREENING.replace("throttle = { start = 0.0, stop = 1.0, step = 0.05 }", "throttle = { start = 0.0, stop = 1.0, step = 1e-7 }"),
    # vehicles
    "veh_ok.toml": HMMWV,
    "veh_bad_utf8.toml": HMMWV.encode() + b"\n# \xff\n",
    "veh_mass_inf.toml": _vehicle("mass_kg = 5112", "mass_kg = inf"),
    "veh_mass_nan.toml": _vehicle("mass_kg = 5112", "mass_kg = nan"),
    "veh_accessory_inf.toml": _vehicle("final_drive_ratio = 3.9", "final_drive_ratio = 3.9\naccessory_power_w = inf"),
    "veh_wheel_inertia_inf.toml": _vehicle("final_drive_ratio = 3.9", "final_drive_ratio = 3.9\nwheel_inertia_kgm2 = inf"),
    "veh_ratio_inf.toml": _vehicle("gear_ratios = [2.0, 2.0]", "gear_ratios = [inf, 2.0]"),
    "veh_ratio_zero.toml": _vehicle("gear_ratios = [2.0, 2.0]", "gear_ratios = [0.0, 2.0]"),
    "veh_soc_window.toml": _vehicle("soc_min = 0.4", "soc_min = 0.75"),
    "veh_ddp_soc_inf.toml": _vehicle("soc = { start = 0.4, stop = 0.7, step = 0.003 }", "soc = { start = 0.4, stop = inf, step = 0.003 }"),
    "veh_ddp_soc_overshoot.toml": _vehicle("soc = { start = 0.4, stop = 0.7, step = 0.003 }", "soc = { start = 0.4, stop = 0.7, step = 0.5 }"),
    "veh_ddp_engine_nan.toml": _vehicle("engine_speed_rpm = { start = 1000, stop = 3000, step = 50 }", "engine_speed_rpm = { start = nan, stop = 3000, step = 50 }"),
    "veh_ddp_soc_fine.toml": _vehicle("soc = { start = 0.4, stop = 0.7, step = 0.003 }", "soc = { start = 0.4, stop = 0.7, step = 1e-6 }"),
    "veh_engine_unknown.toml": _vehicle('map = "FC_CI119"', 'map = "FC_NOPE"'),
    "veh_engine_null.toml": _vehicle('map = "FC_CI119"', 'map = "map_null.json"'),
    "veh_engine_list.toml": _vehicle('map = "FC_CI119"', 'map = "map_list.json"'),
    "veh_engine_nan_scalar.toml": _vehicle('map = "FC_CI119"', 'map = "map_nan_scalar.json"'),
    "veh_engine_null_entry.toml": _vehicle('map = "FC_CI119"', 'map = "map_null_entry.json"'),
    "veh_engine_bad_utf8.toml": _vehicle('map = "FC_CI119"', 'map = "map_bad_utf8.json"'),
    "veh_engine_not_json.toml": _vehicle('map = "FC_CI119"', 'map = "map_not_json.json"'),
    "veh_engine_missing_key.toml": _vehicle('map = "FC_CI119"', 'map = "map_missing_key.json"'),
    "veh_engine_inf_mass.toml": _vehicle('map = "FC_CI119"', 'map = "map_inf_mass.json"'),
    "veh_engine_no_file.toml": _vehicle('map = "FC_CI119"', 'map = "nowhere.json"'),
    "veh_mg_eff.toml": _vehicle('map = "MC_PM49"', 'map = "mg_eff.json"'),
    "veh_battery_nan.toml": _vehicle('map = "ESS_NIMH6"', 'map = "bat_nan.json"'),
    "veh_battery_null_scalar.toml": _vehicle('map = "ESS_NIMH6"', 'map = "bat_null_scalar.json"'),
    "veh_battery_cap0.toml": _vehicle('map = "ESS_NIMH6"', 'map = "bat_cap0.json"'),
    "veh_engine_deep.toml": _vehicle('map = "FC_CI119"', 'map = "map_deep.json"'),
    "veh_engine_key_twice.toml": _vehicle('map = "FC_CI119"', 'map = "map_key_twice.json"'),
    "veh_engine_torque0.toml": _vehicle('map = "FC_CI119"', 'map = "map_torque0.json"'),
    "veh_mg_torque0.toml": _vehicle('map = "MC_PM49"', 'map = "mg_torque0.json"'),
    "veh_engine_kw_huge.toml": _vehicle("rated_power_kw = 180", "rated_power_kw = 1e300"),
    "veh_mg_kw_huge.toml": _vehicle("rated_power_kw = 30", "rated_power_kw = 1e300"),
    "veh_sim_step_tiny.toml": _vehicle("step_s = 0.05", "step_s = 1e-7"),
    "veh_ddp_mg1_fine.toml": _vehicle("mg1_torque_nm = { start = -300, stop = 300, step = 15 }", "mg1_torque_nm = { start = -300, stop = 300, step = 1e-6 }"),
    # component maps
    "map_null.json": "null",
    "map_list.json": "[1, 2, 3]",
    "map_nan_scalar.json": _component("FC_CI119", inertia_kgm2=float("nan")),
    "map_null_entry.json": _component("FC_CI119", max_torque_nm_vs_speed=[None] * len(json.loads((DATA / "FC_CI119.json").read_text())["speed_radps"])),
    "map_bad_utf8.json": b'{"name": "\xff"}',
    "map_not_json.json": "{name: engine",
    "map_missing_key.json": json.dumps({k: v for k, v in json.loads(_component("FC_CI119")).items() if k != "fuel_rate_gps"}),
    "map_inf_mass.json": _component("FC_CI119", mass_kg=float("inf")),
    "mg_eff.json": _component("MC_PM49", efficiency=[[1.5] * 2] * 2),
    "bat_nan.json": _component("ESS_NIMH6", module_mass_kg=float("nan")),
    "bat_null_scalar.json": _component("ESS_NIMH6", min_voltage_v_per_module=None),
    "bat_cap0.json": _component("ESS_NIMH6", capacity_ah_vs_temperature=[0.0, 0.0]),
    "map_deep.json": "[" * 100_000 + "]" * 100_000,
    "map_key_twice.json": _component("FC_CI119")[:-1] + ', "inertia_kgm2": 99.0}',  # attacker probe: the last value was taken
    "map_torque0.json": _component("FC_CI119", max_torque_nm_vs_speed=[0.0] * len(json.loads((DATA / "FC_CI119.json").read_text())["speed_radps"])),
    "mg_torque0.json": _component("MC_PM49", max_torque_nm_vs_speed=[0.0] * len(json.loads((DATA / "MC_PM49.json").read_text())["speed_radps"])),
    # cycles
    "cyc_bad_utf8.csv": b"time_s,speed_mps\n0,\xff\n",
    "cyc_tiny.csv": _csv([(0, 0), (2e-9, 1)]),
    "cyc_no_speed.csv": "time_s,velocity\n0,0\n1,1\n2,0\n",
    "cyc_backwards.csv": _csv([(0, 0), (2, 1), (1, 0)]),
    "cyc_negative.csv": _csv([(0, 0), (1, -1), (2, 0)]),
    "cyc_nan.csv": _csv([(0, 0), (1, "nan"), (2, 0)]),
    "cyc_inf_time.csv": _csv([(0, 0), (1, 1), ("inf", 0)]),
    "cyc_empty.csv": "",
    "cyc_ragged.csv": "time_s,speed_mps\n0,0\n1,1,7\n2,0\n",  # attacker probe: the extra field was ignored
    "cyc_text.csv": _csv([(0, 0), (1, "fast"), (2, 0)]),
    "cyc_speed_twice.csv": "time_s,speed_mps,speed_mps\n0,0,5\n1,1,6\n2,0,7\n",  # attacker probe: the first speed column was taken
    "cyc_before_zero.csv": _csv([(-5, 0), (1, 1), (2, 0)]),  # attacker probe: accepted
    "cyc_1e9_s.csv": _csv([(0, 0), (1e9, 0)]),
    "cyc_1e300_mps.csv": _csv([(0, 0), (1, 1e300), (2, 0)]),
    "main_rating_step_huge.toml": '[run]\ndir = "out_main"\n[ddp]\nrating_step_kw = 1e300\n',
    "main_dir_empty.toml": '[run]\ndir = ""\n',
    "veh_mass_true.toml": _vehicle("mass_kg = 5112", "mass_kg = true"),
    "veh_mass_text.toml": _vehicle("mass_kg = 5112", 'mass_kg = "5112"'),
    "veh_engine_inertia_true.toml": _vehicle('map = "FC_CI119"', 'map = "map_inertia_true.json"'),
    "veh_engine_torque_neg.toml": _vehicle('map = "FC_CI119"', 'map = "map_torque_neg.json"'),
    "map_inertia_true.json": _component("FC_CI119", inertia_kgm2=True),
    "map_torque_neg.json": _component("FC_CI119", max_torque_nm_vs_speed=[-1.0] + json.loads((DATA / "FC_CI119.json").read_text())["max_torque_nm_vs_speed"][1:]),
    "main_jobs_true.toml": '[run]\ndir = "out_main"\njobs = true\n',
    "main_jobs_text.toml": '[run]\ndir = "out_main"\njobs = "2"\n',
    "main_pgs_float.toml": '[run]\ndir = "out_main"\n[search]\npgs = 2.0\n',
    "main_engine_off_text.toml": '[run]\ndir = "out_main"\n[ddp]\nengine_off = "yes"\n',
    "main_cycles_twice.toml": '[run]\ndir = "out_main"\n[ddp]\ncycles = ["FTP75", "ftp75"]\n',
    "a_file": "not a folder",
}


def _tables(ws: Path, rank: pd.DataFrame) -> None:
    """Run folders with good and broken stage tables."""
    enum = enumerate_designs(2)
    report.write_table(enum, ws / "run_ok", "enumerate")
    report.write_table(rank, ws / "run_ok", "rank")
    report.write_table(enum.drop(columns=["design"]), ws / "run_enum_no_design", "enumerate")
    report.write_table(rank.drop(columns=["passed"]), ws / "run_rank_no_passed", "rank")
    report.write_table(rank.assign(passed=rank["passed"].map({True: "True", False: "False"})), ws / "run_rank_text_passed", "rank")
    report.write_table(pd.concat([rank, rank], ignore_index=True), ws / "run_rank_duplicated", "rank")
    twice = rank.copy()  # attacker probe: one design under two design_ids was screened twice
    twice.loc[1, "design"] = twice.loc[0, "design"]
    report.write_table(twice, ws / "run_rank_design_twice", "rank")
    passed = int(rank.index[rank["passed"]][0])  # attacker probe: a passed row's id or code tampered with
    report.write_table(rank.assign(design_id=rank["design_id"].where(rank.index != passed, "../../evil")), ws / "run_rank_evil_id", "rank")
    report.write_table(rank.assign(design=rank["design"].where(rank.index != passed, "R00 00C SR0 0SS CC0")), ws / "run_rank_other_code", "rank")
    (ws / "run_rank_corrupt").mkdir()
    (ws / "run_rank_corrupt" / "rank.parquet").write_bytes(b"PAR1 this is not parquet")
    shift = pd.DataFrame({"design_id": [code_id(DESIGN)], "design": [DESIGN], "kind": ["split+split"], "passed": [True]})
    report.write_table(shift, ws / "run_shift_no_mode2", "mode-shift")
    report.write_table(pd.concat([shift.assign(mode2="C0 0C SR RS")] * 2), ws / "run_shift_duplicated", "mode-shift")
    second_bad = pd.DataFrame({"design_id": [code_id(DESIGN), code_id("ZZ ZZ ZZ ZZ")], "design": [DESIGN, "ZZ ZZ ZZ ZZ"], "mode2": ["C0 0C SR RS", "C0 0C SR RS"],
                               "kind": ["split+split"] * 2, "passed": [True, True]})
    report.write_table(second_bad, ws / "run_shift_second_bad", "mode-shift")


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad_inputs")
    for name, content in FILES.items():
        path = root / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
    (root / "a_folder.png").mkdir()
    _tables(root, _rank_table().copy())
    return root


def _snapshot(root: Path) -> dict:
    state = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            state[os.path.relpath(os.path.join(dirpath, d), root)] = "dir"
        for f in filenames:
            p = Path(dirpath) / f
            state[os.path.relpath(p, root)] = (p.stat().st_mtime_ns, hashlib.sha1(p.read_bytes()).hexdigest())
    return state


SIM = ["simulate", "--cycle", "UDDS", "--end", "5", "--design", DESIGN, "--run", "{ws}/out_sim", "--no-plots"]
DDP = ["ddp", "--cycle", "UDDS", "--end", "5", "--design", DESIGN, "--run", "{ws}/out_ddp", "--no-plots"]
OK_VEH = "{ws}/veh_ok.toml"


def sim(vehicle="{ws}/veh_ok.toml", *extra):
    return [*SIM, "--vehicle", vehicle, *extra]


def ddp(vehicle="{ws}/veh_ok.toml", *extra):
    return [*DDP, "--vehicle", vehicle, *extra]


def screen(run="{ws}/out_screen", *extra):
    return ["screen", "--run", run, *extra]


CASES = {
    # configs: screening criteria
    "criteria not UTF-8": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/bad_utf8.toml"), "not UTF-8"),
    "criteria not TOML": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/not_toml.toml"), "not valid TOML"),
    "criteria power inf": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_power_inf.toml"), "[drivability.power_kw] inf"),
    "criteria power nan": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_power_nan.toml"), "[drivability.power_kw] nan"),
    "criteria grid stop inf": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_grid_stop_inf.toml"), "throttle.stop"),
    "criteria grid step beyond range": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_grid_overshoot.toml"), "exceeds the range"),
    "criteria start speed beyond final": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_start_speed.toml"), "start_speed_mps"),
    "criteria gear ratio inf": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_ratio_inf.toml"), "gear_ratios"),
    "criteria unknown key": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_unknown_key.toml"), "unknown key"),
    "criteria vehicle missing": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_no_vehicle.toml"), "not found"),
    "criteria negative duration": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_duration_neg.toml"), "duration_s"),
    "criteria empty range": (screen("{ws}/run_ok", "--stage", "mechanical-point", "--from", "rank", "--config", "{ws}/crit_range_empty.toml"), "empty range"),
    "criteria file missing": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/nowhere.toml"), "not found"),
    "criteria is a folder": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/run_ok"), "is a folder"),
    "criteria value not UTF-8": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_bad_utf8.toml"), "not UTF-8"),
    # configs: the main job
    "main config not UTF-8": (["run", "--config", "{ws}/bad_utf8.toml"], "not UTF-8"),
    "main config jobs 1000": (["run", "--config", "{ws}/main_jobs_1000.toml"], "jobs"),
    "main config criteria missing": (["run", "--config", "{ws}/main_no_criteria.toml"], "nowhere.toml"),
    "main config ddp vehicle missing": (["run", "--config", "{ws}/main_no_vehicle.toml"], "nowhere.toml"),
    "main config unknown stage": (["run", "--config", "{ws}/main_bad_stage.toml"], "search.stages"),
    "main config end inf": (["run", "--config", "{ws}/main_end_inf.toml"], "[ddp.end_s] inf"),
    "main config grid step inf": (["run", "--config", "{ws}/main_grid_step_inf.toml"], "grid_steps"),
    "main config unknown cycle": (["run", "--config", "{ws}/main_bad_cycle.toml"], "unknown cycle 'NOPE'"),
    "main config missing": (["run", "--config", "{ws}/nowhere.toml"], "not found"),
    # the memory guard
    "launch grid too fine for memory": (screen("{ws}/run_ok", "--stage", "drivability", "--config", "{ws}/crit_fine_throttle.toml"), "GB of memory"),
    "DDP SOC grid too fine for memory": (ddp("{ws}/veh_ddp_soc_fine.toml", "--end", "1300"), "GB of memory"),
    "memory limit not positive": (["--memory-limit", "0", "show", DESIGN], "--memory-limit"),
    # vehicles
    "vehicle not UTF-8": (sim("{ws}/veh_bad_utf8.toml"), "not UTF-8"),
    "vehicle mass inf": (sim("{ws}/veh_mass_inf.toml"), "[vehicle.mass_kg] inf"),
    "vehicle mass nan": (sim("{ws}/veh_mass_nan.toml"), "[vehicle.mass_kg] nan"),
    "vehicle accessory power inf": (sim("{ws}/veh_accessory_inf.toml"), "accessory_power_w"),
    "vehicle wheel inertia inf": (sim("{ws}/veh_wheel_inertia_inf.toml"), "wheel_inertia_kgm2"),
    "vehicle gear ratio inf": (sim("{ws}/veh_ratio_inf.toml"), "gear_ratios"),
    "vehicle gear ratio zero": (sim("{ws}/veh_ratio_zero.toml"), "gear_ratios"),
    "vehicle SOC window empty": (sim("{ws}/veh_soc_window.toml"), "soc_min"),
    "vehicle ddp SOC grid inf": (ddp("{ws}/veh_ddp_soc_inf.toml"), "ddp.soc.stop"),
    "vehicle ddp SOC step beyond range": (ddp("{ws}/veh_ddp_soc_overshoot.toml"), "exceeds the range"),
    "vehicle ddp engine grid nan": (ddp("{ws}/veh_ddp_engine_nan.toml"), "engine_speed_rpm.start"),
    "vehicle missing": (sim("{ws}/nowhere.toml"), "not found"),
    "vehicle unknown engine": (sim("{ws}/veh_engine_unknown.toml"), "unknown engine"),
    # component maps
    "engine map JSON null": (sim("{ws}/veh_engine_null.toml"), "JSON object"),
    "engine map JSON list": (sim("{ws}/veh_engine_list.toml"), "JSON object"),
    "engine map NaN scalar": (sim("{ws}/veh_engine_nan_scalar.toml"), "[inertia_kgm2] nan"),
    "engine map null entries": (sim("{ws}/veh_engine_null_entry.toml"), "max_torque_nm_vs_speed"),
    "engine map not UTF-8": (sim("{ws}/veh_engine_bad_utf8.toml"), "not UTF-8"),
    "engine map not JSON": (sim("{ws}/veh_engine_not_json.toml"), "not valid JSON"),
    "engine map missing key": (sim("{ws}/veh_engine_missing_key.toml"), "fuel_rate_gps"),
    "engine map infinite mass": (sim("{ws}/veh_engine_inf_mass.toml"), "[mass_kg] inf"),
    "engine map file missing": (sim("{ws}/veh_engine_no_file.toml"), "not found"),
    "machine map efficiency shape": (sim("{ws}/veh_mg_eff.toml"), "efficiency"),
    "battery map NaN scalar": (sim("{ws}/veh_battery_nan.toml"), "module_mass_kg"),
    "battery map null scalar": (sim("{ws}/veh_battery_null_scalar.toml"), "min_voltage_v_per_module"),
    # cycles
    "cycle not UTF-8": ([*sim(), "--cycle", "{ws}/cyc_bad_utf8.csv"], "not UTF-8"),
    "cycle 2e-9 s long": ([*sim(), "--cycle", "{ws}/cyc_tiny.csv"], "too short"),
    "cycle 2e-9 s long (ddp)": ([*ddp(), "--cycle", "{ws}/cyc_tiny.csv"], "too short"),
    "cycle without speed column": ([*sim(), "--cycle", "{ws}/cyc_no_speed.csv"], "speed_mps"),
    "cycle time backwards": ([*sim(), "--cycle", "{ws}/cyc_backwards.csv"], "strictly increasing"),
    "cycle negative speed": ([*sim(), "--cycle", "{ws}/cyc_negative.csv"], ">= 0"),
    "cycle NaN speed": ([*sim(), "--cycle", "{ws}/cyc_nan.csv"], "finite"),
    "cycle inf time": ([*sim(), "--cycle", "{ws}/cyc_inf_time.csv"], "finite"),
    "cycle empty file": ([*sim(), "--cycle", "{ws}/cyc_empty.csv"], "empty"),
    "cycle text speed": ([*sim(), "--cycle", "{ws}/cyc_text.csv"], "not two numbers"),
    "cycle ragged row": ([*sim(), "--cycle", "{ws}/cyc_ragged.csv"], "row 3 has 3 fields, the header 2"),
    "cycle a column twice": ([*sim(), "--cycle", "{ws}/cyc_speed_twice.csv"], "names speed_mps more than once"),
    "cycle before time 0": ([*sim(), "--cycle", "{ws}/cyc_before_zero.csv"], "time_s must start at 0 or later, got -5"),
    "cycle unknown name": ([*sim(), "--cycle", "FTP57"], "unknown cycle"),
    "cycle file missing": ([*sim(), "--cycle", "{ws}/nowhere.csv"], "not found"),
    "cycle cut to nothing": ([*sim(), "--end", "0.5"], "fewer than 2 points"),
    "cycle 1e9 s long": ([*sim(), "--cycle", "{ws}/cyc_1e9_s.csv"], "at most 100000 s"),
    "cycle 1e300 m/s": ([*ddp(), "--cycle", "{ws}/cyc_1e300_mps.csv"], "speed_mps must be <= 150"),
    "battery capacity 0": (ddp("{ws}/veh_battery_cap0.toml"), "[capacity_ah_vs_temperature] must be > 0"),
    "engine map nested 100000 deep": (ddp("{ws}/veh_engine_deep.toml"), "nested too deeply"),
    "engine map key twice": (ddp("{ws}/veh_engine_key_twice.toml"), "key 'inertia_kgm2' is given twice"),
    "engine max torque 0": (ddp("{ws}/veh_engine_torque0.toml"), "[max_torque_nm_vs_speed] must be >= 0, and > 0 at some speed"),
    "machine max torque 0": (ddp("{ws}/veh_mg_torque0.toml"), "[max_torque_nm_vs_speed] must be > 0"),
    "engine rated 1e300 kW": (ddp("{ws}/veh_engine_kw_huge.toml"), "[engine.rated_power_kw] 1e+300: must be <= 10000"),
    "machine rated 1e300 kW": (ddp("{ws}/veh_mg_kw_huge.toml"), "rated_power_kw] 1e+300: must be <= 10000"),
    "simulation step 1e-7 s": (sim("{ws}/veh_sim_step_tiny.toml"), "[simulation.step_s] 1e-07: must be >= 0.001"),
    "unused MG1 torque grid of 600 M points": (ddp("{ws}/veh_ddp_mg1_fine.toml"), "600,000,184 grid points in all"),
    "main config rating step 1e300 kW": (["run", "--config", "{ws}/main_rating_step_huge.toml"], "[ddp.rating_step_kw] 1e+300: must be <= 100"),
    "main config empty run dir": (["run", "--config", "{ws}/main_dir_empty.toml"], "[run.dir] '': String should have at least 1 character"),
    "vehicle mass = true": (ddp("{ws}/veh_mass_true.toml"), "[vehicle.mass_kg] True: Input should be a valid number"),
    "vehicle mass as text": (ddp("{ws}/veh_mass_text.toml"), "[vehicle.mass_kg] '5112': Input should be a valid number"),
    "engine inertia = true": (ddp("{ws}/veh_engine_inertia_true.toml"), "[inertia_kgm2] True must be a number"),
    "engine max torque negative": (ddp("{ws}/veh_engine_torque_neg.toml"), "[max_torque_nm_vs_speed] must be >= 0"),
    "main config jobs = true": (["run", "--config", "{ws}/main_jobs_true.toml"], "[run.jobs] True: Input should be a valid integer"),
    "main config jobs as text": (["run", "--config", "{ws}/main_jobs_text.toml"], "[run.jobs] '2': Input should be a valid integer"),
    "main config pgs = 2.0": (["run", "--config", "{ws}/main_pgs_float.toml"], "[search.pgs] 2.0: must be the integer 2"),
    "main config engine_off as text": (["run", "--config", "{ws}/main_engine_off_text.toml"], "[ddp.engine_off] 'yes'"),
    "main config a cycle twice": (["run", "--config", "{ws}/main_cycles_twice.toml"], "listed twice"),
    # design codes
    "design code garbage": (["show", "XX"], "error"),
    "design code bad digit": (["show", "C0 0C SO RS"], "digit 0"),
    "design code one PG": (["show", "C0 0C"], "error"),
    "design gear ratio inf": (["show", DESIGN, "--k1", "inf"], "finite"),
    "design gear ratio nan": (["show", DESIGN, "--k2", "nan"], "finite"),
    "design fails rank (simulate)": (sim(OK_VEH, "--design", "CC 00 SR RS"), "error"),
    "design singular at K (simulate)": (sim(OK_VEH, "--design", SINGULAR_AT_2), "singular at [design.gear_ratios]"),
    "design singular at K (ddp)": (ddp(OK_VEH, "--design", SINGULAR_AT_2), "singular at [design.gear_ratios]"),
    "mode2 garbage (ddp)": (ddp(OK_VEH, "--mode2", "ZZ"), "error"),
    "a cycle listed twice (compare)": (["compare", "--vehicle", OK_VEH, "--cycles", "FTP75,ftp75", "--run", "{ws}/out_compare"], "ftp75 given twice"),
    "a cycle listed twice (estimate)": (["estimate", "--vehicle", OK_VEH, "--cycles", "HWFET, hwfet", "--run", "{ws}/out_estimate"], "given twice"),
    # tables
    "table missing": (screen("{ws}/out_screen", "--stage", "rank"), "missing input table"),
    "table without design column": (screen("{ws}/run_enum_no_design", "--stage", "rank"), "lacks column(s) design"),
    "table without passed column": (screen("{ws}/run_rank_no_passed", "--stage", "mechanical-point", "--from", "rank"), "lacks column(s) passed"),
    "table with text passed": (screen("{ws}/run_rank_text_passed", "--stage", "mechanical-point", "--from", "rank"), "must be boolean"),
    "table with duplicated rows": (screen("{ws}/run_rank_duplicated", "--stage", "mechanical-point", "--from", "rank"), "duplicated"),
    "table with a design under two ids": (screen("{ws}/run_rank_design_twice", "--stage", "mechanical-point", "--from", "rank"), "row 1: design_id"),
    "table with a path for a design_id": (screen("{ws}/run_rank_evil_id", "--stage", "mechanical-point", "--from", "rank"), "is not the id of design"),
    "table with a three-PG code under a two-PG id": (screen("{ws}/run_rank_other_code", "--stage", "mechanical-point", "--from", "rank"),
                                                      "is not the id of design 'R00 00C SR0 0SS CC0'"),
    "table corrupt": (screen("{ws}/run_rank_corrupt", "--stage", "mechanical-point", "--from", "rank"), "cannot read input table"),
    "mode-shift table without mode2": ([*DDP[:1], "--vehicle", OK_VEH, "--cycle", "UDDS", "--end", "5", "--from-screen", "{ws}/run_shift_no_mode2",
                                        "--run", "{ws}/out_ddp"], "mode2"),
    "mode-shift table duplicated": ([*DDP[:1], "--vehicle", OK_VEH, "--cycle", "UDDS", "--end", "5", "--from-screen", "{ws}/run_shift_duplicated",
                                     "--run", "{ws}/out_ddp"], "duplicated"),
    "a bad code in the second survivor": ([*DDP[:1], "--vehicle", OK_VEH, "--cycle", "UDDS", "--end", "5", "--from-screen", "{ws}/run_shift_second_bad",
                                           "--run", "{ws}/out_ddp"], "row 1 (ZZ ZZ ZZ ZZ / C0 0C SR RS): design code 'ZZ ZZ ZZ ZZ'"),
    "--k1 with --from-screen": ([*DDP[:1], "--vehicle", OK_VEH, "--cycle", "UDDS", "--end", "5", "--from-screen", "{ws}/run_ok", "--k1", "2.2",
                                 "--run", "{ws}/out_ddp"], "--k1/--k2 apply to one design"),
    "--mg1-kw 1e300 with --from-screen": ([*DDP[:1], "--vehicle", OK_VEH, "--cycle", "UDDS", "--end", "5", "--from-screen", "{ws}/run_ok",
                                           "--mg1-kw", "1e300", "--run", "{ws}/out_ddp"], "--mg1-kw 1e+300: must be within 0.1-10000 kW"),
    # options
    "jobs 1e20": (screen("{ws}/run_ok", "--stage", "rank", "--jobs", "99999999999999999999"), "--jobs"),
    "jobs 1000": (screen("{ws}/run_ok", "--stage", "rank", "--jobs", "1000"), "--jobs 1000"),
    "jobs 0": (screen("{ws}/run_ok", "--stage", "rank", "--jobs", "0"), "--jobs 0"),
    "jobs -5": (screen("{ws}/run_ok", "--stage", "rank", "--jobs", "-5"), "--jobs"),
    "jobs text": (screen("{ws}/run_ok", "--stage", "rank", "--jobs", "many"), "--jobs"),
    "stage unknown": (screen("{ws}/run_ok", "--stage", "warp"), "--stage"),
    "from the stage itself": (screen("{ws}/run_ok", "--stage", "rank", "--from", "rank"), "must be another step than rank"),
    "simulate step 0": (sim(OK_VEH, "--step", "0"), "--step"),
    "simulate controller": (sim(OK_VEH, "--controller", "fuzzy"), "--controller"),
    "run folder empty": (["enumerate", "--run", ""], "--run': an empty path"),  # it wrote into the current folder
    "show --k3 on two PGs": (["show", "C0 0C S0 RS", "--k3", "5"], "--k3 5: the design has 2 PGs"),  # it was dropped silently
    "sweep run folder empty": (["sweep", "--config", str(Path(__file__).resolve().parents[2] / "configs/sweep_ci.toml"), "--run", ""], "--run': an empty path"),
    "simulate cycle typo, no design": (["simulate", "--vehicle", str(Path(__file__).resolve().parents[2] / "configs/hmmwv.toml"), "--cycle", "FTP76", "--run", "{ws}/out_sim"],
                                       "unknown cycle 'FTP76'"),  # named before the vehicle file's missing design
    "ddp SOC target outside grid": (ddp(OK_VEH, "--soc-target", "2"), "--soc-target"),
    "ddp charge method": (ddp(OK_VEH, "--charge", "magic"), "'--charge': 'magic' is not one of"),
    "ddp mode rule": (ddp(OK_VEH, "--mode-rule", "fastest"), "--mode-rule"),
    "ddp mg1 control": (ddp(OK_VEH, "--mg1-control", "speedy"), "--mg1-control"),
    "ddp end inf": (ddp(OK_VEH, "--end", "inf"), "--end"),
    "unknown option": (["enumerate", "--bogus"], "No such option"),
    # run folders and output files
    "run folder is a file": (["enumerate", "--run", "{ws}/a_file"], "cannot write to run folder"),
    "run folder under a file": (["enumerate", "--run", "{ws}/a_file/sub"], "cannot write to run folder"),
    "simulate run folder is a file": (sim(OK_VEH, "--run", "{ws}/a_file"), "cannot write to run folder"),
    "show --out is a folder": (["show", DESIGN, "--plot", "--out", "{ws}/a_folder.png"], "is a folder"),
    "show --out not a PNG": (["show", DESIGN, "--plot", "--out", "{ws}/out_show.txt"], ".png"),
}


@pytest.mark.parametrize("argv, fragment", list(CASES.values()), ids=list(CASES))
def test_bad_input_is_one_error_line_exit_2_and_writes_nothing(ws, capsys, argv, fragment):
    argv = [a.replace("{ws}", str(ws)) for a in argv]
    before = _snapshot(ws)
    code = main(argv)
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (code, out, err)
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    assert fragment in lines[0], lines[0]
    assert _snapshot(ws) == before, "a bad input created, changed or removed a file"


def test_the_suite_covers_at_least_60_distinct_bad_inputs():
    assert len(CASES) >= 60
    assert len({tuple(argv) for argv, _ in CASES.values()}) == len(CASES)
