"""What a cold probe of ``enumerate --pgs 3``, the screens and ``estimate`` found (defects D1-D9): each
test fails on the code before the fix."""

from __future__ import annotations

import itertools
import json

import pandas as pd
import pytest

from splitsearch.cli import main
from splitsearch.config import ratios_for
from splitsearch.design.codes import Design, code_id
from splitsearch.design.pg_space import canonical_code, canonical_pair
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.screen.criteria import ScreeningCriteria
from splitsearch.study import report
from splitsearch.study.pipeline import enumerate_run
from splitsearch.study.sweep import apply_overrides

GM3 = "R00 00C SR0 0SS CC0"  # Table 3.1's GM three-PG, mode 1, in the thesis's PG order
GM3_CANONICAL = "0R0 00C RS0 S0S CC0"  # its row in the enumerate table (d9a80ff5376)
RANK_FAILS = "00C 00R CC0 RR0 SSS"  # a three-PG design of the space the rank stage rejects
FAST = ["--end", "30", "--engine-speed-step-rpm", "500", "--throttle-step", "0.25", "--mg1-torque-step-nm", "150"]


def _estimate(repo_root, run, *extra):
    return main(["estimate", "--vehicle", str(repo_root / "configs/hmmwv.toml"), "--run", str(run), *FAST, *extra])


def _one_error_line(capsys, needle):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and needle in err[0], err


# ------------------------------------------------------------------ D5: one gear-ratio rule
def test_a_vehicle_file_meets_a_three_pg_design_as_the_screens_do(repo_root):
    config = load_vehicle_config(repo_root / "configs/hmmwv.toml")  # gear_ratios = [2.0, 2.0]
    pt = build_powertrain(config, GM3)
    assert list(pt.gear_ratios) == ScreeningCriteria(gear_ratios=config.design.gear_ratios).ratios_for(3) == [2.0, 2.0, 2.0]
    assert list(build_powertrain(apply_overrides(config, k3=2.5), GM3).gear_ratios) == [2.0, 2.0, 2.5]
    assert list(build_powertrain(apply_overrides(config, k2=3.0), GM3).gear_ratios) == [2.0, 3.0, 3.0]  # the last K repeated
    assert ratios_for([2.0, 2.5, 3.0], 2) == [2.0, 2.5]


# ------------------------------------------------------------------ D6: canonical codes and ids
def test_canonical_pair_equals_canonical_code_for_every_pg_order():
    """Slow twin: the PG relabelling (a sort of the columns) against the enumerator's code of the sorted
    column indices, over every order of the GM three-PG's PGs; the second mode follows the same order."""
    design = Design.parse(GM3)
    for order in itertools.permutations(range(3)):
        code = " ".join("".join(row[j] for j in order) for row in design.rows)
        first, _ = canonical_pair(code)
        assert first.code == canonical_code(code) == GM3_CANONICAL
        assert first.design_id == "d9a80ff5376"
    first, second = canonical_pair("0C C0 0S SR", "0C C0 RS SR")  # the GM two-mode with its PGs swapped
    assert (first.code, second.code) == ("C0 0C S0 RS", "C0 0C SR RS")


def test_estimate_prints_and_writes_the_canonical_code_and_id(repo_root, tmp_path, capsys):
    assert _estimate(repo_root, tmp_path / "run", "--design", GM3) == 0
    out = capsys.readouterr().out
    assert f"{GM3_CANONICAL} (given as {GM3})" in out
    row = pd.read_parquet(tmp_path / "run" / "estimate.parquet").iloc[0]
    assert (row["design"], row["design_id"], row["design_as_given"]) == (GM3_CANONICAL, "d9a80ff5376", GM3)


# ------------------------------------------------------------------ D2, D5, D7: --from-screen on a three-PG run
def _stage(tmp_path, designs, name="mechanical-point"):
    table = pd.DataFrame({"design_id": [code_id(d) for d in designs], "design": designs,
                          "kind": "split+split+ratio", "passed": True})
    report.write_table(table, tmp_path / "screen", name)
    return tmp_path / "screen"


def test_three_pg_from_screen_defaults_to_the_last_stage_and_fills_failed_rows(repo_root, tmp_path, capsys):
    screen = _stage(tmp_path, [GM3_CANONICAL, RANK_FAILS])
    report.write_table(pd.DataFrame({"design_id": [code_id(GM3_CANONICAL)], "design": [GM3_CANONICAL], "kind": ["k"], "passed": [True]}), screen, "rank")
    assert _estimate(repo_root, tmp_path / "run", "--from-screen", str(screen)) == 0
    out = capsys.readouterr().out
    assert "survivors of mechanical-point" in out
    table = pd.read_parquet(tmp_path / "run" / "estimate.parquet")
    assert table["design_id"].tolist() == [Design.parse(GM3_CANONICAL).design_id, Design.parse(RANK_FAILS).design_id]
    assert table["feasible"].iloc[0] and table["vehicle"].notna().all() and table["seconds"].notna().all()
    assert table["reason"].iloc[1].startswith("cannot build the powertrain") and table["cycle"].nunique() == 1


def test_from_screen_without_a_stage_table_names_what_is_there(repo_root, tmp_path, capsys):
    report.write_table(pd.DataFrame({"design_id": [code_id(GM3)], "design": [GM3], "kind": ["k"]}), tmp_path / "screen", "enumerate")
    assert _estimate(repo_root, tmp_path / "run", "--from-screen", str(tmp_path / "screen")) == 2
    _one_error_line(capsys, "it has enumerate")


@pytest.mark.parametrize("designs, needle", [
    (["ZZZ 00C SR0 0SS CC0"], "row 0"),  # a tampered code
    ([GM3_CANONICAL, GM3], "the same design"),  # one design twice (another PG order)
])
def test_a_tampered_stage_table_is_refused(repo_root, tmp_path, capsys, designs, needle):
    screen = _stage(tmp_path, designs)
    assert _estimate(repo_root, tmp_path / "run", "--from-screen", str(screen), "--from-stage", "mechanical-point") == 2
    _one_error_line(capsys, needle)
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ D3, D9: refused in advance
@pytest.mark.parametrize("extra, needle", [
    (["--throttle-step", "1e-9"], "--throttle-step"),
    (["--engine-speed-step-rpm", "1e-6", "--throttle-step", "1e-6"], "--engine-speed-step-rpm"),
    (["--mg1-torque-step-nm", "1e-9"], "--mg1-torque-step-nm"),
    (["--throttle-step", "2e-5", "--engine-speed-step-rpm", "20"], "option table"),  # 5e6 options a step: over the 1 GB limit
    (["--cycles", "FTP75,FTP75"], "given twice"),
])
def test_huge_grids_are_refused_before_allocating(repo_root, tmp_path, capsys, monkeypatch, extra, needle):
    monkeypatch.setenv("SPLITSEARCH_MEMORY_LIMIT_GB", "1")
    assert _estimate(repo_root, tmp_path / "run", "--design", "C0 0C S0 RS", *extra) == 2
    _one_error_line(capsys, needle)


# ------------------------------------------------------------------ D4, D9: results, not errors
def test_nothing_feasible_is_a_result_and_the_wrote_line_is_exact(repo_root, tmp_path, capsys):
    run = tmp_path / "run"
    assert _estimate(repo_root, run, "--design", "C0 0C S0 RS", "--mg1-kw", "2", "--mg2-kw", "2") == 0
    out = capsys.readouterr().out
    assert "no design is feasible on any cycle" in out and "infeasible:" in out
    wrote = next(line for line in out.splitlines() if line.startswith("wrote "))[len("wrote "):].split(", ")
    assert sorted(wrote) == sorted(str(p) for p in run.iterdir() if not p.name.startswith("."))


def test_a_vehicle_at_rest_reports_no_distance(repo_root, tmp_path, capsys):
    assert _estimate(repo_root, tmp_path / "run", "--design", "C0 0C S0 RS", "--end", "15") == 0
    out = capsys.readouterr().out
    assert "no distance driven" in out and "inf mpg" not in out


# ------------------------------------------------------------------ D1: a rerun replaces the earlier run's files
def test_an_estimate_rerun_leaves_no_file_of_the_earlier_run(repo_root, tmp_path):
    run = tmp_path / "run"
    assert _estimate(repo_root, run, "--design", "C0 0C S0 RS", "--cycles", "FTP75") == 0
    (run / "notes.txt").write_text("mine")
    assert _estimate(repo_root, run, "--design", "C0 0C S0 RS", "--cycles", "HWFET", "--no-plots") == 0
    assert sorted(p.name for p in run.iterdir() if not p.name.startswith(".")) == [
        "estimate.csv", "estimate.json", "estimate.parquet", "estimate_trajectory_HWFET.parquet", "notes.txt"]


def test_an_interrupted_commit_rolls_forward_to_the_new_set(tmp_path):
    """The journal is the commit point: with it, recovery moves the new files in and removes the replaced ones."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "old_a.parquet").write_text("old")
    (run / "kept.parquet").write_text("old")
    gen = run / ".gen-abc"
    gen.mkdir()
    (gen / "kept.parquet").write_text("new")
    (run / ".commit-abc.json").write_text(json.dumps({"files": ["kept.parquet"], "remove": ["old_a.parquet"]}))
    report.recover(run)
    assert sorted(p.name for p in run.iterdir()) == ["kept.parquet"] and (run / "kept.parquet").read_text() == "new"


def test_a_tampered_journal_cannot_move_files_out_of_the_run_folder(tmp_path):
    """Attacker probe: a journal naming ../../victim.txt moved that file next to the folder's parent."""
    run = tmp_path / "a" / "run"
    (run / ".gen-abc").mkdir(parents=True)
    outside = tmp_path / "a" / "victim.txt"  # .gen-abc/../../victim.txt: the journal's "new file"
    outside.write_text("keep me here")
    (run / ".commit-abc.json").write_text(json.dumps({"files": ["../../victim.txt", "/etc/passwd", "ok.csv"], "remove": ["../../victim.txt"]}))
    report.recover(run)
    assert outside.read_text() == "keep me here" and not (tmp_path / "victim.txt").exists()
    assert not (run / ".commit-abc.json").exists() and not (run / ".gen-abc").exists()


def test_enumerate_over_a_run_drops_the_earlier_screening(tmp_path):
    run = tmp_path / "run"
    table = pd.DataFrame({"design_id": [code_id("C0 0C S0 RS")], "design": ["C0 0C S0 RS"], "kind": ["k"], "passed": [True]})
    for name in ("rank", "mechanical-point"):
        report.write_table(table, run, name)
        report.update_summary(run, name, {"in": 1, "passed": 1, "from": "enumerate"})
    report.update_summary(run, "funnel", [{"stage": "rank"}])
    (run / "funnel.png").write_bytes(b"png")
    enumerate_run(run, 2)
    assert sorted(p.name for p in run.iterdir() if not p.name.startswith(".")) == ["enumerate.csv", "enumerate.parquet", "summary.json"]
    assert set(report.read_summary(run)) == {"enumerate"}


# ------------------------------------------------------------------ D8: drivability says what it does, works outside the repo
def test_drivability_counts_its_designs_outside_the_repository(repo_root, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # no configs/ here: the default criteria's vehicle is the shipped copy
    codes = ["C0 0C S0 RS", "R0 CC 0S S0", "C0 0C SR RS"]
    rank = pd.DataFrame({"design_id": [code_id(c) for c in codes], "design": codes, "kind": "split+split",
                         "mirror": "", "passed": [True, True, False]})
    report.write_table(rank, tmp_path / "run", "rank")
    assert main(["screen", "--stage", "drivability", "--run", "run"]) == 0
    captured = capsys.readouterr()
    assert "drivability: 2 designs from rank" in captured.out
    assert "drivability: 2/2 (100%), elapsed" in captured.err  # the counted line, also off a terminal
    assert len(pd.read_parquet(tmp_path / "run" / "drivability.parquet")) == 2


def test_the_shipped_default_vehicle_is_the_repository_file(repo_root):
    from splitsearch.screen.criteria import SHIPPED_VEHICLE

    assert SHIPPED_VEHICLE.read_bytes() == (repo_root / "configs" / "hmmwv.toml").read_bytes()


# ------------------------------------------------------------------ D9: the small things
def test_estimate_help_fits_80_columns_and_promises_what_it_writes(monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "80")
    assert main(["estimate", "--help"]) == 0
    text = capsys.readouterr().out
    assert "--engine-speed-step-rpm" in text and "--k3" in text and "summary.json" not in text


def test_a_design_code_error_names_the_code(repo_root, tmp_path, capsys):
    assert _estimate(repo_root, tmp_path / "run", "--design", "R00 00C SR0 0SS 000") == 2
    _one_error_line(capsys, "'R00 00C SR0 0SS 000'")


def test_the_three_pg_funnel_title_gives_three_ratios(tmp_path, monkeypatch):
    from splitsearch.study import pipeline

    titles = []
    monkeypatch.setattr(pipeline, "plot_funnel", lambda rows, path, named: titles.append(named))
    rank = pd.DataFrame({"design_id": [code_id(GM3_CANONICAL)], "design": [GM3_CANONICAL], "kind": ["split+split+ratio"], "mirror": [""], "passed": [True]})
    report.write_table(rank, tmp_path / "run", "rank")
    pipeline.screen_run(tmp_path / "run", "mechanical-point", from_stage="rank")
    assert "K = [2.0, 2.0, 2.0]" in titles[0]


def test_show_repeats_the_last_ratio_for_a_third_pg(capsys):
    assert main(["show", GM3, "--k2", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["gear_ratios_K"] == [2.0, 3.0, 3.0]


@pytest.mark.parametrize("argv", [
    ["simulate", "--no-plots"],  # used to say "... and plots" with none written
    ["simulate"],
    ["ddp"],  # used to leave out ddp.csv and the plots
])
def test_the_wrote_line_names_the_files_written(repo_root, tmp_path, capsys, argv):
    run = tmp_path / "run"
    code = main([argv[0], "--vehicle", str(repo_root / "configs/prius_ths.toml"), "--cycle", "UDDS", "--end", "30", "--run", str(run), *argv[1:]])
    assert code == 0
    line = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("wrote "))
    names = line[len(f"wrote {run}/: "):].rsplit(" (", 1)[0].split(", ")
    assert sorted(names) == sorted(p.name for p in run.iterdir() if p.is_file() and not p.name.startswith("."))
    assert any(n.endswith(".png") for n in names) == ("--no-plots" not in argv)


def test_estimate_from_screen_rates_every_survivor_with_mg_kw(repo_root, tmp_path, capsys):
    """As `ddp --from-screen`: --mg1-kw/--mg2-kw rate every survivor (they used to be refused);
    a survivor's gear ratios stay its own (--k1 is still refused)."""
    screen = tmp_path / "screen"
    screen.mkdir()
    pd.DataFrame({"design_id": [code_id("C0 0C S0 RS")], "design": ["C0 0C S0 RS"], "mode2": ["C0 0C SR RS"], "passed": [True]}).to_parquet(screen / "mode-shift.parquet")
    fuel = {}
    for kw in (None, 60):
        extra = ["--mg1-kw", str(kw), "--mg2-kw", str(kw)] if kw else []
        assert _estimate(repo_root, tmp_path / f"out_{kw}", "--from-screen", str(screen), *extra) == 0
        fuel[kw] = float(pd.read_parquet(tmp_path / f"out_{kw}" / "estimate.parquet")["fuel_g"].iloc[0])
    assert fuel[None] != fuel[60]
    capsys.readouterr()
    assert _estimate(repo_root, tmp_path / "out_k", "--from-screen", str(screen), "--k1", "2.2") == 2
    _one_error_line(capsys, "--k1/--k2/--k3 apply to one design")


def test_screen_all_names_every_table_and_the_whole_time(repo_root, tmp_path, capsys, monkeypatch):
    """Newcomer probe: after 72 s, `screen --stage all` ended "wrote .../mode-shift.parquet ... (0.00 s)":
    the last stage's time and table only."""
    from splitsearch.design.space import enumerate_designs
    from splitsearch.screen.registry import STAGE_NAMES

    run = tmp_path / "run"
    enum = enumerate_designs(2)
    with report.Generation(run) as gen:
        gen.write_table(enum[enum["design"].isin(["C0 0C S0 RS", "R0 CC S0 0S"])].reset_index(drop=True), "enumerate")
    criteria = tmp_path / "criteria.toml"
    criteria.write_text(f'vehicle = "{repo_root / "configs/hmmwv.toml"}"\n[drivability]\nstep_s = 1.0\n'
                        'engine_speed_rpm = { start = 1000, stop = 3000, step = 500 }\nthrottle = { start = 0.0, stop = 1.0, step = 0.5 }\n'
                        'mg1_torque_nm = { start = -300, stop = 300, step = 100 }\n')
    assert main(["screen", "--stage", "all", "--run", str(run), "--config", str(criteria)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert all(f"{name}.parquet" in line for name in STAGE_NAMES)
    seconds = float(line.rsplit("(", 1)[1].split(" s")[0])
    assert seconds >= sum(report.read_summary(run)[name]["seconds"] for name in STAGE_NAMES) - 0.02


@pytest.mark.parametrize("argv, kind", [
    (["sweep", "--config", "configs/default.toml", "--run", "{run}"], "a main-job config (`splitsearch run --config FILE`)"),
    (["run", "--config", "configs/sweep_ci.toml"], "a sweep config (`splitsearch sweep --config FILE`)"),
    (["ddp", "--vehicle", "configs/screening.toml", "--cycle", "FTP75", "--run", "{run}"], "screening criteria (`splitsearch screen --config FILE`)"),
    (["screen", "--stage", "drivability", "--from", "enumerate", "--config", "configs/hmmwv.toml", "--run", "{run}"], "a vehicle file (`--vehicle FILE`)"),
])
def test_a_file_given_to_the_wrong_option_is_named_for_what_it_is(repo_root, tmp_path, capsys, monkeypatch, argv, kind):
    """Newcomer probe: `sweep --config configs/default.toml` said only "[run] unknown key; allowed: sweep, ...";
    the error comes before any work."""
    monkeypatch.chdir(repo_root)
    enumerate_run(tmp_path / "run")
    assert main([a.format(run=tmp_path / "run") for a in argv]) == 2
    _one_error_line(capsys, f"(this file looks like {kind})")


def test_a_sweep_is_held_to_the_memory_limit_as_a_ddp_is(repo_root, tmp_path, capsys, monkeypatch):
    """Attacker probe: `ddp` refused a point over --memory-limit that `sweep` then ran (sweep had no guard);
    the estimate counts the sweep's workers."""
    monkeypatch.setenv("SPLITSEARCH_MEMORY_LIMIT_GB", "0.6")  # one worker's DDP fits (0.58 GB), two do not
    config = repo_root / "configs/sweep_ci.toml"
    assert main(["sweep", "--config", str(config), "--run", str(tmp_path / "two"), "--jobs", "2"]) == 2
    _one_error_line(capsys, "2 worker(s)) would need about 1.17 GB")
    assert not (tmp_path / "two").exists()
    monkeypatch.setenv("SPLITSEARCH_MEMORY_LIMIT_GB", "0.3")
    assert main(["sweep", "--config", str(config), "--run", str(tmp_path / "one"), "--jobs", "1"]) == 2
    _one_error_line(capsys, "1 worker(s)) would need about 0.584 GB")


@pytest.mark.parametrize("value", ["abc", "nan", "-1"])
def test_a_malformed_memory_limit_in_the_environment_is_refused_by_every_command(tmp_path, capsys, monkeypatch, value):
    """Attacker probe: SPLITSEARCH_MEMORY_LIMIT_GB=abc was refused by `run` but ignored by commands that
    estimate no memory (`screen --stage rank`, `enumerate`), which ran and wrote."""
    monkeypatch.setenv("SPLITSEARCH_MEMORY_LIMIT_GB", value)
    code = main(["enumerate", "--run", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2 and "SPLITSEARCH_MEMORY_LIMIT_GB" in err and err.count("error:") == 1
    assert not (tmp_path / "run").exists()


def test_a_launch_grid_too_large_is_refused_before_the_main_job_writes(tmp_path, capsys, repo_root):
    """Attacker probe: a drivability throttle step of 1e-9 was refused only when the drivability stage
    began, after enumerate, rank, mechanical point and mode shift had written their tables."""
    import shutil

    configs = tmp_path / "configs"
    shutil.copytree(repo_root / "configs", configs)
    criteria = (configs / "screening.toml").read_text()
    (configs / "screening.toml").write_text(criteria.replace("throttle = { start = 0.0, stop = 1.0, step = 0.05 }",
                                                             "throttle = { start = 0.0, stop = 1.0, step = 1e-9 }"))
    assert "step = 1e-9" in (configs / "screening.toml").read_text()
    code = main(["run", "--config", str(configs / "ci.toml")])
    err = capsys.readouterr().err
    assert code == 2 and "drivability launch grid" in err and err.count("error:") == 1, err
    out = tmp_path / "results" / "ci"
    assert not out.exists() or not any(out.iterdir())


def test_a_config_with_a_utf8_byte_order_mark_reads_as_without(tmp_path, repo_root):
    """Attacker probe: a TOML file that a Windows editor saved with a UTF-8 byte-order mark was
    rejected as "not valid TOML"; the mark is not content (cycle CSVs and component JSON alike)."""
    text = (repo_root / "configs/hmmwv.toml").read_text()
    marked = tmp_path / "hmmwv.toml"
    marked.write_bytes(b"\xef\xbb\xbf" + text.encode())
    plain = tmp_path / "plain.toml"
    plain.write_text(text)
    assert load_vehicle_config(marked).model_dump() == load_vehicle_config(plain).model_dump()
