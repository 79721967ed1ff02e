"""The sweep's library pieces: overrides and the battery rule, content keys, resume, a raising point,
the Appendix C layout (thesis section 5.2). Serial engine only; the parallel engines are in
tests/integration/test_sweep_engines.py."""

import functools
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import sweep_helpers
from splitsearch.errors import ConfigError, SplitsearchError
from splitsearch.powertrain.components import Battery
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.study import sweep
from splitsearch.powertrain.sizing import strings_to_carry as battery_strings_for
from splitsearch.study.sweep import apply_overrides, load_sweep_config, plan_sweep, run_sweep
from splitsearch.study.sweep_report import appendix_c, best_points

HMMWV = "configs/hmmwv.toml"


def test_apply_overrides_sets_ratios_and_ratings_and_is_pure():
    config = load_vehicle_config(HMMWV)
    new = apply_overrides(config, k1=1.6, k2=2.4, mg1_kw=10, mg2_kw=50)
    assert config.design.gear_ratios == [2.0, 2.0] and config.mg1.rated_power_kw == 30  # unchanged
    pt = build_powertrain(new, "C0 0C S0 RS")
    assert pt.gear_ratios == (1.6, 2.4)
    assert pt.mg1.rated_power_w == pytest.approx(10e3) and pt.mg2.rated_power_w == pytest.approx(50e3)
    assert new.battery.strings == 3  # 60 kW in total, as the vehicle file's pack
    only_k = apply_overrides(config, k2=1.8)
    assert only_k.design.gear_ratios == [2.0, 1.8] and only_k.mg1 == config.mg1 and only_k.battery == config.battery


@pytest.mark.parametrize("kwargs, fragment", [
    ({"k1": 1.0}, "--k1 1.0: must be > 1"),
    ({"k2": float("nan")}, "--k2 nan: must be > 1"),
    ({"mg1_kw": 0}, "--mg1-kw 0: must be within 0.1-10000 kW"),
    ({"mg1_kw": 1e-300}, "--mg1-kw 1e-300: must be within 0.1-10000 kW"),  # the attacker probe: a LinAlgError deep in the DP
    ({"mg2_kw": 1e12}, "--mg2-kw 1000000000000.0: must be within"),
    ({"mg2_kw": -5}, "--mg2-kw -5: must be within 0.1-10000 kW"),
    ({"mg1_kw": 10, "battery": "huge"}, "--battery-rule 'huge': allowed: carry-mg-power, fixed"),
])
def test_apply_overrides_rejects_bad_values(kwargs, fragment):
    with pytest.raises(ConfigError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        apply_overrides(load_vehicle_config(HMMWV), **kwargs)


@pytest.mark.parametrize("total_kw", [20, 60, 100, 150])
def test_battery_rule_gives_the_fewest_strings_that_carry_the_mgs(total_kw):
    config = load_vehicle_config(HMMWV)
    new = apply_overrides(config, mg1_kw=total_kw / 2, mg2_kw=total_kw / 2)
    b = new.battery
    socs = np.linspace(b.soc_min, b.soc_max, 31)

    def carries(strings):
        lo, hi = Battery.load(b.map, b.modules, strings, b.temperature_c).power_limits(socs)
        return bool((hi >= total_kw * 1e3).all() and (-lo >= total_kw * 1e3).all())

    assert carries(b.strings)
    assert b.strings == 1 or not carries(b.strings - 1)
    pt = build_powertrain(new, "C0 0C S0 RS")
    # the pack mass is in the vehicle mass (Table 4.1's 5112 kg excludes MGs and battery)
    assert pt.mass_kg == pytest.approx(5112 + pt.mg1.mass_kg + pt.mg2.mass_kg + b.modules * b.strings * pt.battery.module_mass_kg)
    assert battery_strings_for(new, total_kw * 1e3) == b.strings
    fixed = apply_overrides(config, mg1_kw=total_kw / 2, mg2_kw=total_kw / 2, battery="fixed")
    assert fixed.battery.strings == config.battery.strings


def _keys(path):
    return [t.key for t in plan_sweep(load_sweep_config(path))]


def test_keys_change_with_every_input_and_not_otherwise(tmp_path, monkeypatch):
    base = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6,), k2=(1.8,), designs=("PT1",))
    (key,) = _keys(base)
    assert len(key) == 64 and _keys(base) == [key]
    text = base.read_text()
    vehicle_text = (tmp_path / "hmmwv_coarse.toml").read_text()

    def variant(name, new_text=None, new_vehicle=None):
        folder = tmp_path / name
        folder.mkdir()
        vehicle = folder / "vehicle.toml"
        vehicle.write_text(new_vehicle if new_vehicle is not None else vehicle_text)
        path = folder / "sweep.toml"
        path.write_text((new_text if new_text is not None else text).replace(str(tmp_path / "hmmwv_coarse.toml"), str(vehicle)))
        return _keys(path)[0]

    # not otherwise: another folder, a map given by path to a byte-identical copy of the shipped file
    assert variant("copy") == key
    shipped = Path(sweep.__file__).parent.parent / "data" / "components" / "MC_PM49.json"
    shutil.copy(shipped, tmp_path / "pm49.json")
    same_map = vehicle_text.replace('map = "MC_PM49"', f'map = "{tmp_path / "pm49.json"}"', 1)
    assert variant("same_map", new_vehicle=same_map) == key
    # every input changes it
    data = json.loads(shipped.read_text())
    data["mass_kg"] = data["mass_kg"] + 1
    (tmp_path / "pm49_heavier.json").write_text(json.dumps(data))
    changed = {
        "k1": variant("k1", text.replace("k1 = [1.6]", "k1 = [1.7]")),
        "k2": variant("k2", text.replace("k2 = [1.8]", "k2 = [2.0]")),
        "mg1": variant("mg1", text.replace("[[20, 40]]", "[[25, 40]]")),
        "mg2": variant("mg2", text.replace("[[20, 40]]", "[[20, 35]]")),
        "mode2": variant("mode2", text.replace('mode2 = "C0 0C SR RS"\n', "")),
        "cycle": variant("cycle", text.replace("end_s = 30", "end_s = 31")),
        "charge": variant("charge", text.replace("end_s = 30", 'end_s = 30\ncharge = "penalty"')),
        "soc": variant("soc", text.replace("end_s = 30", "end_s = 30\nsoc_target = 0.6")),
        "control": variant("control", text.replace("end_s = 30", 'end_s = 30\nmg1_control = "torque_grid"')),
        "engine_off": variant("engine_off", text.replace("end_s = 30", "end_s = 30\nengine_off = false")),
        "grid": variant("grid", new_vehicle=vehicle_text.replace("step = 0.01 }", "step = 0.02 }")),
        "vehicle": variant("vehicle", new_vehicle=vehicle_text.replace("mass_kg = 5112", "mass_kg = 5113")),
        "map_contents": variant("map", new_vehicle=vehicle_text.replace('map = "MC_PM49"', f'map = "{tmp_path / "pm49_heavier.json"}"', 1)),
    }
    monkeypatch.setattr(sweep, "__version__", "999")
    changed["version"] = _keys(base)[0]
    assert key not in changed.values(), [name for name, k in changed.items() if k == key]
    assert len(set(changed.values())) == len(changed)


def test_point_order_and_count_follow_the_config(tmp_path):
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40), (40, 20)), k1=(1.6, 2.2), k2=(1.8, 2.0))
    tasks = plan_sweep(load_sweep_config(path))
    assert len(tasks) == 2 * 2 * 2 * 2
    order = [(t.point.design_name, t.point.mg1_kw, t.point.k1, t.point.k2) for t in tasks]
    assert order == [(d, m, a, b) for d in ("PT1", "PT2") for m in (20, 40) for a in (1.6, 2.2) for b in (1.8, 2.0)]
    assert all(t.vehicle.battery.strings == 3 for t in tasks)
    assert tasks[0].command.startswith("splitsearch ddp --vehicle ") and "--mg1-kw 20 --mg2-kw 40 --k1 1.6 --k2 1.8" in tasks[0].command


def test_shipped_appendix_c_config_has_the_thesis_250_points():
    tasks = plan_sweep(load_sweep_config(Path("configs/sweep_appendix_c.toml")))
    assert len(tasks) == 250 and len({t.key for t in tasks}) == 250
    assert {t.point.design_name for t in tasks} == {"PT1", "PT2"}
    assert sorted({(t.point.mg1_kw, t.point.mg2_kw) for t in tasks}) == [(10, 50), (20, 40), (30, 30), (40, 20), (50, 10)]
    assert sorted({t.point.k1 for t in tasks}) == [1.6, 1.8, 2.0, 2.2, 2.4] == sorted({t.point.k2 for t in tasks})
    assert {t.point.cycle for t in tasks} == {"FTP75"}
    assert len(plan_sweep(load_sweep_config(Path("configs/sweep_ci.toml")))) == 16


@pytest.mark.parametrize("edit, fragment", [
    (("pairs = [[20, 40]]", "pairs = [[20, 40]]\ntotal_kw = 60"), "give exactly one of"),
    (("k1 = [1.6]", "k1 = [0.9]"), "k1 0.9: must be > 1"),
    (("pairs = [[20, 40]]", "pairs = [[20, 40], [20, 40]]"), "every point must be different"),
    (('name = "PT2"', 'name = "PT1"'), r"^[^\[]*: \[designs\] name 'PT1' is used twice"),
    (("k1 = [1.6]", "k1 = {start = 1.8, stop = 2.4, step = 0}"), r"\[ratios.k1.step\] 0: must be > 0"),  # not the list form's error
    (("k1 = [1.6]", "k1 = {start = 1.8, stop = 2.4, step = 0.25}"), "step 0.25 from 1.8 does not reach stop 2.4"),
    (("k1 = [1.6]", 'k1 = ["1.6"]'), r"\[ratios.k1.0\] '1.6': Input should be a valid number"),  # text is not a number
    (("pairs = [[20, 40]]", "mg1_kw = [15]\ntotal_kw = 10"), "total_kw 10 - mg1_kw 15 leaves MG2 -5 kW"),
    (('mode2 = "C0 0C SR RS"', 'mode2 = "R0 CC SR 0S"'), r"\[designs.0\] 'PT1': mode2 'R0 CC SR 0S' must differ"),  # before any point runs
    (('design = "C0 0C S0 RS"', 'design = "C0 0C RS SX"'), r"\[designs.0\] 'PT1': design code 'C0 0C RS SX'"),
    (("k2 = [1.8]", "k2 = [1.8, 1.8]"), r"K1 1.6, K2 1.8 is the same DDP run as PT1 .* \(a value listed twice\?\)"),
    # from the attacker probe: empty lists, text or booleans for numbers, extremes, too many points, clashing file names
    (("k1 = [1.6]", "k1 = []"), r"\[ratios.k1\] \[\]: List should have at least 1 item"),
    (("pairs = [[20, 40]]", "pairs = []"), r"\[ratings.pairs\] \[\]: List should have at least 1 item"),
    (("pairs = [[20, 40]]", "pairs = [[true, 40]]"), r"\[ratings.pairs.0.0\] True: Input should be a valid number"),
    (("end_s = 30", 'end_s = "60"'), r"\[sweep.end_s\] '60': Input should be a valid number"),
    (("end_s = 30", "end_s = 1.5"), r"\[sweep.end_s\] 1.5: must be >= 2"),
    (("end_s = 30", 'end_s = 30\nengine_off = "yes"'), r"\[sweep.engine_off\] 'yes': Input should be a valid boolean"),
    (("end_s = 30", "end_s = 30\nbatch_size = true"), r"\[sweep.batch_size\] True: Input should be a valid integer"),
    (("k1 = [1.6]", "k1 = [1.6, 1e300]"), r"k1 1e\+300: must be > 1, finite and <= 10"),
    (("pairs = [[20, 40]]", "pairs = [[1e-300, 40]]"), r"both must be within 0.1-10000 kW"),
    (("k1 = [1.6]", "k1 = {start = 1.1, stop = 10, step = 0.0001}"), r"178,002 points: at most 100,000"),
    (('name = "PT2"', 'name = "PT1!"'), r"names 'PT1' and 'PT1!' give the same file name 'PT1'"),
    (("end_s = 30", "end_s = 30\nbattery = \"bigger\""), r"\[sweep.battery\]"),
    (("end_s = 30", "end_s = 30\nsoc_target = 0.9"), "must lie inside the SOC grid"),
    (('design = "C0 0C S0 RS"', 'design = "C0 0C"'), "design"),
    (("cycles = [\"FTP75\"]", "cycles = [\"FTP76\"]"), "unknown cycle 'FTP76'"),
    # second attacker probe: a 1e-9 step grew to 9 GB before the count was checked; a 300-character name failed after 2 points
    (("k1 = [1.6]", "k1 = {start = 1.5, stop = 2.5, step = 1e-9}"), r"step 1e-09 makes 1,000,000,000 points over 1.5..2.5: at most 100,000"),
    (('name = "PT2"', 'name = "' + "P" * 300 + '"'), r"String should have at most 64 characters"),
])
def test_bad_sweep_config_is_one_line_error_before_any_file(tmp_path, edit, fragment):
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6,))
    path.write_text(path.read_text().replace(*edit))
    with pytest.raises(SplitsearchError, match=fragment) as info:
        run_sweep(path, tmp_path / "run", jobs=1)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "run").exists()


def test_vehicle_path_is_taken_from_the_config_folder_and_stored_absolute(tmp_path, monkeypatch):
    """As in a main-job config: a sweep config works from any folder, and so do its rerun commands."""
    folder = tmp_path / "cfg"
    folder.mkdir()
    path = sweep_helpers.write_sweep(folder, pairs=((20, 40),), k1=(1.6,))
    text = path.read_text()
    vehicle = next(line for line in text.splitlines() if line.startswith("vehicle"))
    path.write_text(text.replace(vehicle, 'vehicle = "hmmwv_coarse.toml"'))  # relative: next to the config
    monkeypatch.chdir(tmp_path)
    config = load_sweep_config(path)
    assert Path(config.sweep.vehicle) == folder / "hmmwv_coarse.toml"
    tasks = plan_sweep(config)
    assert f"--vehicle {folder / 'hmmwv_coarse.toml'}" in tasks[0].command
    path.write_text(text.replace(vehicle, 'vehicle = "nowhere.toml"'))
    with pytest.raises(SplitsearchError, match=r"\[sweep.vehicle\] 'nowhere.toml' not found \(relative paths are taken from"):
        load_sweep_config(path)


def _fake_point(vehicle, trace, charge, soc_target):
    """A cheap stand-in for the DDP (the run-folder tests need records, not physics)."""
    k1 = vehicle.design.gear_ratios[0]
    return {"feasible": True, "soc_corrected_mpg": 10.0 * k1, "interpolated_mpg": 10.0 * k1, "fuel_economy_mpg": 10.0 * k1, "fuel_g": 1.0,
            "soc_start": 0.55, "soc_end": 0.55, "engine_on_share": 0.5, "solve_s": 0.0, "reason": "", "mass_kg": 1.0,
            "infeasible_step": None, "infeasible_time_s": None, "binding_constraint": ""}


def test_damaged_or_foreign_point_files_are_recomputed_and_a_folder_in_a_points_place_refused(tmp_path):
    """From the attacker probe: a point file holding another point's record, JSON that is no record,
    bytes that are not UTF-8: each is computed again (not trusted, no traceback); a folder where a
    point's file belongs is one clear error before any work."""
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6, 2.2, 2.4), k2=(1.8,), designs=("PT1",))
    run = tmp_path / "run"
    clean = run_sweep(path, run, jobs=1, compute=_fake_point, reports=False).table
    keys = list(clean["key"])
    points = run / "points"
    (points / f"{keys[1]}.json").write_bytes((points / f"{keys[0]}.json").read_bytes())  # another point's record
    (points / f"{keys[2]}.json").write_text("[]")
    (points / f"{keys[0]}.json").write_bytes(b"\xff\xfe not utf-8")
    calls = []
    again = run_sweep(path, run, jobs=1, compute=functools.partial(_counting_fake, calls), reports=False)
    assert sorted(calls) == [1.6, 2.2, 2.4] and again.computed == 3
    pd.testing.assert_frame_equal(again.table.drop(columns="solve_s"), clean.drop(columns="solve_s"))
    (points / f"{keys[1]}.json").unlink()
    (points / f"{keys[1]}.json").mkdir()
    with pytest.raises(SplitsearchError, match="is not a file \\(the place of a point's record\\): remove it"):
        run_sweep(path, run, jobs=1, compute=_fake_point, reports=False)


def test_a_feasible_point_record_with_bad_figures_is_recomputed(tmp_path):
    """Second attacker probe: records whose soc_corrected_mpg was NaN, "fast" or -5 were reused as they were."""
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6, 2.2, 2.4), k2=(1.8,), designs=("PT1",))
    run = tmp_path / "run"
    clean = run_sweep(path, run, jobs=1, compute=_fake_point, reports=False).table
    points = run / "points"
    for key, bad in zip(clean["key"], (float("nan"), "fast", -5.0)):
        record = json.loads((points / f"{key}.json").read_text())
        record["soc_corrected_mpg"] = bad
        (points / f"{key}.json").write_text(json.dumps(record))
    calls = []
    again = run_sweep(path, run, jobs=1, compute=functools.partial(_counting_fake, calls), reports=False)
    assert sorted(calls) == [1.6, 2.2, 2.4]
    pd.testing.assert_frame_equal(again.table.drop(columns="solve_s"), clean.drop(columns="solve_s"))


def test_an_edited_point_record_is_recomputed_not_merged(tmp_path):
    """Third attacker probe: a record edited to another design and ratio (its key kept) was merged as
    the point's result, a ratio the config does not have in the table."""
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6, 2.2), k2=(1.8,), designs=("PT1",))
    run = tmp_path / "run"
    clean = run_sweep(path, run, jobs=1, compute=_fake_point, reports=False).table
    record_path = run / "points" / f"{clean['key'].iloc[0]}.json"
    record = json.loads(record_path.read_text())
    record.update(k1=9.9, design="R0 CC S0 0S")
    record_path.write_text(json.dumps(record))
    calls = []
    again = run_sweep(path, run, jobs=1, compute=functools.partial(_counting_fake, calls), reports=False)
    assert calls == [1.6] and again.computed == 1
    assert 9.9 not in again.table["k1"].tolist() and "R0 CC S0 0S" not in again.table["design"].tolist()
    pd.testing.assert_frame_equal(again.table.drop(columns="solve_s"), clean.drop(columns="solve_s"))


def _counting_fake(calls, vehicle, trace, charge, soc_target):
    calls.append(vehicle.design.gear_ratios[0])
    return _fake_point(vehicle, trace, charge, soc_target)


def test_reports_of_an_earlier_sweep_in_the_folder_are_replaced_and_a_second_sweep_is_refused(tmp_path):
    """The table, reports and summary are one generation: a smaller sweep into the folder of a larger
    one leaves none of the larger one's plots; while one sweep holds the folder another is refused."""
    big = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6, 2.2), k2=(1.8, 2.0))
    run = tmp_path / "run"
    run_sweep(big, run, jobs=1, compute=_fake_point)
    assert (run / "contour_PT2_FTP75_0_30s.png").is_file() and (run / "contour_PT1_FTP75_0_30s.png").is_file()
    small = tmp_path / "small"
    small.mkdir()
    small = sweep_helpers.write_sweep(small, pairs=((20, 40),), k1=(1.6, 2.2), k2=(1.8, 2.0), designs=("PT1",))
    result = run_sweep(small, run, jobs=1, compute=_fake_point)
    assert result.skipped == 4 and len(pd.read_csv(run / "sweep.csv")) == 4
    assert (run / "contour_PT1_FTP75_0_30s.png").is_file() and not (run / "contour_PT2_FTP75_0_30s.png").exists()
    from splitsearch.study.sweep_store import sweep_lock

    with sweep_lock(run):
        with pytest.raises(SplitsearchError, match="is in use by another sweep"):
            run_sweep(small, run, jobs=1, compute=_fake_point)


@pytest.mark.parametrize("kwargs, fragment", [
    ({"jobs": 100000}, "--jobs 100000: at most"),
    ({"scheduler": "tls://127.0.0.1:8786"}, "allowed: tcp://HOST:PORT"),
    ({"scheduler": "foo://127.0.0.1:8786"}, "allowed: tcp://HOST:PORT"),
])
def test_engine_options_out_of_range_are_refused(kwargs, fragment):
    from splitsearch.study.sweep_engines import make_engine

    with pytest.raises(SplitsearchError, match=fragment):
        make_engine(**kwargs)


def _counting(calls, vehicle, trace, charge, soc_target):
    calls.append(vehicle.design.gear_ratios[0])
    return sweep.ddp_point(vehicle, trace, charge, soc_target)


def test_resume_skips_done_points_force_recomputes_and_errors_are_recorded_then_retried(tmp_path):
    path = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6, 2.2), k2=(1.8,), designs=("PT1",), end_s=40)
    run = tmp_path / "run"
    first = run_sweep(path, run, jobs=1, compute=functools.partial(sweep_helpers.raising_at, 2.2, 20.0))
    t = first.table
    assert list(t["status"]) == ["ok", "error"]
    assert t["reason"].iloc[1] == "error: RuntimeError: injected failure at K1 = 2.2" and not t["feasible"].iloc[1]
    assert t["reason"].iloc[0] == "" and np.isfinite(t["soc_corrected_mpg"].iloc[0])
    calls = []
    second = run_sweep(path, run, jobs=1, compute=functools.partial(_counting, calls))
    assert calls == [2.2]  # only the failed point runs again
    assert list(second.table["status"]) == ["ok", "ok"] and second.skipped == 1
    calls.clear()
    third = run_sweep(path, run, jobs=1, compute=functools.partial(_counting, calls))
    assert calls == [] and third.computed == 0
    pd.testing.assert_frame_equal(third.table, second.table)
    calls.clear()
    run_sweep(path, run, jobs=1, force=True, compute=functools.partial(_counting, calls))
    assert calls == [1.6, 2.2]
    # outputs
    table = pd.read_parquet(run / "sweep.parquet")
    assert list(table.columns[:18]) == list(sweep.COLUMNS[:18])
    assert sorted(p.stem for p in (run / "points").glob("*.json")) == sorted(table["key"])
    csv = pd.read_csv(run / "sweep.csv")
    assert len(csv) == 2 and list(csv["key"]) == list(table["key"])
    for name in ("appendix_c.csv", "appendix_c.md", "best.csv", "infeasible.csv", "sweep_report.md", "contour_PT1_FTP75_0_40s.png"):
        assert (run / name).is_file(), name
    setup = (run / "sweep_report.md").read_text().split("## Best point")[0]  # what was swept, and how
    for fragment in ("## Setup", "- vehicle: ", "- cycles: FTP75 (first 40 s)", "- charge: interpolate", "5 traces from SOC",
                     "- battery: carry-mg-power", "engine speed 1000:100:3000 rpm + engine off", "SOC 0.4:0.01:0.7", "- MG1/MG2 kW: 20/40",
                     "- K1: 1.6, 2.2; K2: 1.8"):
        assert fragment in setup, (fragment, setup)
    text = (run / "sweep_report.md").read_text()  # a 40 s cycle: the interpolation is far off, and the report says so
    assert "The thesis's interpolation (`interpolated_mpg`, Figs. 5.3-5.4) differs from the SOC-corrected figure by at most " in text
    assert "prefer `soc_corrected_mpg`" in text
    # every report written is one a later sweep in this folder would know to replace (is_report)
    from splitsearch.study.sweep_report import is_report, write_reports
    written = write_reports(table, tmp_path / "again")
    assert len(written) >= 7 and all(is_report(p.name) for p in written), [p.name for p in written if not is_report(p.name)]
    assert not is_report("sweep.parquet") and not is_report("summary.json")


def test_appendix_c_layout_and_best_point():
    rows = []
    for mg1, mg2 in ((10, 50), (20, 40)):
        for k1 in (1.6, 2.0):
            for k2 in (1.6, 2.0):
                mpg = 10 * mg1 + k1 + 10 * k2
                status = "infeasible" if (mg1, k1, k2) == (10, 2.0, 2.0) else "ok"
                rows.append({"design_name": "PT1", "design": "C0 0C S0 RS", "mode2": "C0 0C SR RS", "cycle": "FTP75",
                             "mg1_kw": mg1, "mg2_kw": mg2, "k1": k1, "k2": k2, "status": status,
                             "soc_corrected_mpg": mpg if status == "ok" else np.nan, "fuel_economy_mpg": mpg,
                             "engine_on_share": 0.5, "battery_strings": 3, "command": "x"})
    table = pd.DataFrame(rows)
    wide = appendix_c(table)
    assert list(wide.columns) == ["design_name", "cycle", "mg1_kw", "mg2_kw", "k2", "K1=1.6", "K1=2"]
    assert len(wide) == 4
    row = wide[(wide["mg1_kw"] == 20) & (wide["k2"] == 1.6)].iloc[0]
    assert row["K1=1.6"] == 200 + 1.6 + 16 and row["K1=2"] == 200 + 2 + 16
    assert np.isnan(wide[(wide["mg1_kw"] == 10) & (wide["k2"] == 2.0)].iloc[0]["K1=2"])
    best = best_points(table)
    assert best[["mg1_kw", "k1", "k2"]].iloc[0].tolist() == [20, 2.0, 2.0]


def test_a_point_shared_by_two_sweeps_is_computed_once_and_named_by_each(tmp_path):
    first = sweep_helpers.write_sweep(tmp_path, pairs=((20, 40),), k1=(1.6,), k2=(1.8,), designs=("PT1",), end_s=40)
    second = tmp_path / "renamed.toml"
    second.write_text(first.read_text().replace('name = "PT1"', 'name = "GM"'))
    run = tmp_path / "run"
    a = run_sweep(first, run, jobs=1, reports=False)
    calls = []
    b = run_sweep(second, run, jobs=1, reports=False, compute=functools.partial(_counting, calls))
    assert calls == [] and b.skipped == 1
    assert list(b.table["design_name"]) == ["GM"] and list(a.table["design_name"]) == ["PT1"]
    assert b.table["key"].iloc[0] == a.table["key"].iloc[0] and b.table["soc_corrected_mpg"].iloc[0] == a.table["soc_corrected_mpg"].iloc[0]


def test_submission_order_is_a_permutation_covering_every_group_first():
    tasks = plan_sweep(load_sweep_config(Path("configs/sweep_appendix_c.toml")))
    order = sweep.submission_order(tasks)
    assert sorted(t.key for t in order) == sorted(t.key for t in tasks)
    first = order[:10]
    assert {(t.point.design_name, t.point.mg1_kw) for t in first} == {(d, m) for d in ("PT1", "PT2") for m in (10, 20, 30, 40, 50)}
    coarse = {(k1, k2) for k1 in (1.6, 2.0, 2.4) for k2 in (1.6, 2.0, 2.4)}
    assert {(t.point.k1, t.point.k2) for t in order[:90]} == coarse  # the 3 x 3 coarse grid of every group first


def test_a_server_that_is_not_a_dask_scheduler_is_reported_within_the_deadline():
    """From the attacker probe: an HTTP server at the --scheduler address held the connection open
    for minutes with no output; the connection now has a deadline of its own and a one-line error."""
    import http.server
    import threading
    import time

    from splitsearch.study.sweep_engines import CONNECT_TIMEOUT_S, make_engine

    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):  # the dask handshake it rejects is no news
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    server.daemon_threads = True  # a handler left waiting on the client does not hold the shutdown
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        engine = make_engine(scheduler=f"tcp://127.0.0.1:{server.server_address[1]}")
        start = time.monotonic()
        with pytest.raises(ConfigError, match=r"--scheduler tcp://127.0.0.1:\d+: cannot connect") as info:
            engine._client()
        assert time.monotonic() - start < CONNECT_TIMEOUT_S + 10 and "\n" not in str(info.value)
    finally:
        server.shutdown()
        server.server_close()
