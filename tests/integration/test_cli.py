"""The CLI end to end on the real two-PG space (in-process via ``main(argv)``, plus one subprocess)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from splitsearch.cli import main

ROOT = Path(__file__).resolve().parents[2]  # the repository root: tests do not depend on the working folder


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def screened_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    assert main(["enumerate", "--run", str(run)]) == 0
    assert main(["screen", "--stage", "rank", "--run", str(run), "--jobs", "2"]) == 0
    return run


def test_enumerate_and_rank_write_tables_and_summary(screened_run):
    run = screened_run
    for name in ("enumerate", "rank"):
        parquet = pd.read_parquet(run / f"{name}.parquet")
        csv = pd.read_csv(run / f"{name}.csv", keep_default_na=False)
        assert len(parquet) == len(csv) == 1164
        assert list(parquet["design"]) == list(csv["design"])
    enum = pd.read_parquet(run / "enumerate.parquet")
    assert {"design_id", "design", "kind", "D", "mirror"} <= set(enum.columns)
    rank = pd.read_parquet(run / "rank.parquet")
    assert rank["passed"].dtype == bool
    assert (rank.loc[rank["passed"], "reason"] == "").all()
    assert (rank.loc[~rank["passed"], "reason"] != "").all()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["enumerate"]["total_found"] == 1164
    assert summary["enumerate"]["thesis_total"] == 1152
    assert summary["rank"]["in"] == 1164 and summary["rank"]["passed"] == int(rank["passed"].sum())
    assert not list(run.glob(".*tmp"))  # no temporary files left behind


def test_rank_tables_do_not_depend_on_jobs(screened_run, tmp_path):
    run1 = tmp_path / "seq"
    assert main(["enumerate", "--run", str(run1)]) == 0
    assert main(["screen", "--stage", "rank", "--run", str(run1), "--jobs", "1"]) == 0
    a = pd.read_parquet(run1 / "rank.parquet")
    b = pd.read_parquet(screened_run / "rank.parquet")
    assert a.equals(b)
    assert (run1 / "rank.csv").read_bytes() == (screened_run / "rank.csv").read_bytes()


def test_show_worked_example_json(capsys):
    code, out, _ = run_cli(capsys, "show", "R0 CC S0 0R", "--k1", "2", "--k2", "2", "--json")
    assert code == 0
    info = json.loads(out)
    assert info["mechanical_points"] == {"MG1_standstill": "3/2", "MG2_standstill": None}
    assert info["D_at_K"] == "[[-2, 0], [3, 3], [-1, 0], [0, -2]]"
    code, out, _ = run_cli(capsys, "show", "R0 CC SS 0R", "--json")
    assert json.loads(out)["mechanical_points"] == {"MG1_standstill": "3/2", "MG2_standstill": "0"}


def test_show_text_names_published_design(capsys):
    code, out, _ = run_cli(capsys, "show", "C0 0C SR RS")
    assert code == 0
    assert "GM 2-PG two-mode" in out and "mode 2" in out
    assert "w_MG1 =" in out and "mechanical point, MG1" in out


def test_main_job_on_a_config(tmp_path, capsys):
    config = tmp_path / "job.toml"
    config.write_text(f'[run]\ndir = "{tmp_path / "out"}"\njobs = 1\n[search]\npgs = 2\nstages = ["rank"]\n')
    code, out, err = run_cli(capsys, "run", "--config", str(config))
    assert code == 0, err
    assert (tmp_path / "out" / "rank.parquet").is_file()
    assert "passed" in out


def _one_line_error(code, err):
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["enumerate", "--bogus"], "No such option"),
        (["show", "C0 0C SO RS"], "digit 0"),
        (["show", "C0 CC S0 RS"], "one shaft only"),
        (["screen", "--stage", "warp"], "--stage"),
        (["enumerate", "--pgs", "4"], "allowed: 2 or 3"),
        (["show", "C0 0C S0 RS", "--k1", "-2"], "--k1 -2: must be > 1"),
        (["show", "C0 0C S0 RS", "--k1", "0.5"], "--k1 0.5: must be > 1"),
        (["screen", "--stage", "rank", "--jobs", "0"], "must be >= 1"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, fragment):
    code, _, err = run_cli(capsys, *argv)
    _one_line_error(code, err)
    assert fragment in err


def test_missing_input_table(tmp_path, capsys):
    run = tmp_path / "empty"
    code, _, err = run_cli(capsys, "screen", "--stage", "rank", "--run", str(run))
    _one_line_error(code, err)
    assert "missing input table" in err and "splitsearch enumerate" in err
    assert not run.exists()  # nothing created for a failed stage


def test_unwritable_run_folder(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    code, _, err = run_cli(capsys, "enumerate", "--run", str(blocker / "run"))
    _one_line_error(code, err)
    assert "cannot write to run folder" in err


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[run]\njobz = 2\n", "[run.jobz] unknown key; did you mean 'jobs'?"),
        ("[run]\njobs = 0\n", "[run.jobs] 0"),
        ("[search]\nstages = []\n", "[search.stages]"),
        ("[search]\npgs = 4\n", "[search.pgs] 4"),
        ("[run\n", "not valid TOML"),
    ],
)
def test_bad_config_is_one_line_and_exit_2(tmp_path, capsys, text, fragment):
    config = tmp_path / "bad.toml"
    config.write_text(text)
    code, _, err = run_cli(capsys, "run", "--config", str(config))
    _one_line_error(code, err)
    assert fragment in err


def test_interrupted_write_leaves_old_table_intact(tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    assert main(["enumerate", "--run", str(run)]) == 0
    before = (run / "enumerate.csv").read_bytes()

    def interrupted(self, path, *args, **kwargs):
        Path(path).write_text("half a tab")
        raise KeyboardInterrupt

    def disk_full(self, path, *args, **kwargs):
        Path(path).write_text("half a tab")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_csv", interrupted)
    assert main(["enumerate", "--run", str(run)]) == 130  # Ctrl-C
    assert (run / "enumerate.csv").read_bytes() == before
    assert not [p for p in run.iterdir() if p.name.startswith(".")]
    capsys.readouterr()
    monkeypatch.setattr(pd.DataFrame, "to_csv", disk_full)
    code, _, err = run_cli(capsys, "enumerate", "--run", str(run))
    _one_line_error(code, err)
    assert "No space left" in err
    assert (run / "enumerate.csv").read_bytes() == before
    assert not [p for p in run.iterdir() if p.name.startswith(".")]


def test_console_script_exit_codes():
    exe = Path(sys.executable).with_name("splitsearch")
    if not exe.exists():
        pytest.skip("console script not installed next to this interpreter")
    ok = subprocess.run([str(exe), "show", "C R S out"], capture_output=True, text=True)
    assert ok.returncode == 0 and "mechanical point" in ok.stdout
    bad = subprocess.run([str(exe), "show", "XX"], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and bad.stderr.startswith("error: ")
    helped = subprocess.run([str(exe), "screen", "--help"], capture_output=True, text=True)
    assert helped.returncode == 0 and "rank" in helped.stdout


def test_screen_all_stages_and_from(screened_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(screened_run, run)  # the module's run folder stays as the fixture made it
    code, out, err = run_cli(capsys, "screen", "--stage", "all", "--run", str(run), "--config", str(ROOT / "configs/screening_thesis.toml"), "--jobs", "2")
    assert code == 0, err
    for name in ("drivability", "mechanical-point", "mode-shift"):
        assert (run / f"{name}.parquet").is_file() and (run / f"{name}.csv").is_file()
    assert (run / "funnel.png").stat().st_size > 5000
    summary = json.loads((run / "summary.json").read_text())
    assert summary["screening_criteria"]["hash"] == summary["drivability"]["criteria_hash"]
    drv = pd.read_parquet(run / "drivability.parquet")
    assert len(drv) == summary["rank"]["passed"]  # every rank survivor examined, none dropped
    assert (drv.loc[~drv["passed"], "reason"] != "").all()
    # the mechanical-point and mode-shift stages on the rank survivors
    code, out, _ = run_cli(capsys, "screen", "--stage", "mechanical-point", "--from", "rank", "--run", str(run))
    assert code == 0 and "(from rank)" in out
    code, out, _ = run_cli(capsys, "screen", "--stage", "mode-shift", "--run", str(run))
    assert code == 0
    shift = pd.read_parquet(run / "mode-shift.parquet")
    survivors = shift[shift["passed"]]
    assert {"C0 0C S0 RS", "R0 CC S0 0S"} <= set(survivors["design"])
    assert {"mode2", "mp_mode1", "mp_mode2", "split_type_mode1", "split_type_mode2"} <= set(shift.columns)
    assert "GM 2-PG two-mode" in out and "Timken two-mode" in out


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[mechanical_point]\nlaunch = { low = 4.0, high = 1.5 }\n", "empty range"),
        ("[drivability]\npower_kw = -100\n", "[drivability.power_kw] -100: must be > 0"),
        ("[drivability]\npowr_kw = 100\n", "did you mean 'power_kw'?"),
        ("[drivability]\nengine_speed_rpm = { start = 3000, stop = 1000, step = 50 }\n", "empty grid"),
    ],
)
def test_bad_screening_criteria(screened_run, tmp_path, capsys, text, fragment):
    config = tmp_path / "criteria.toml"
    config.write_text(text)
    before = (screened_run / "summary.json").read_text()
    code, _, err = run_cli(capsys, "screen", "--stage", "drivability", "--run", str(screened_run), "--config", str(config))
    _one_line_error(code, err)
    assert fragment in err
    assert (screened_run / "summary.json").read_text() == before


def test_from_must_come_before_the_stage(screened_run, capsys):
    code, _, err = run_cli(capsys, "screen", "--stage", "rank", "--from", "rank", "--run", str(screened_run))
    _one_line_error(code, err)
    assert "must be another step than rank" in err


def test_show_plot_writes_a_png(tmp_path, capsys):
    out_png = tmp_path / "gm.png"
    code, out, err = run_cli(capsys, "show", "C0 0C S0 RS", "--mode2", "C0 0C SR RS", "--plot", "--out", str(out_png))
    assert code == 0, err
    assert out_png.stat().st_size > 20_000 and "plot:" in out


def test_screen_from_mode_shift_is_accepted(tmp_path, capsys):
    """The main job runs drivability on the mode-shift survivors; `screen --from mode-shift` does the same
    (it used to refuse the choice): here the table is missing, so the error names it."""
    code, _, err = run_cli(capsys, "screen", "--stage", "drivability", "--from", "mode-shift", "--run", str(tmp_path / "run"))
    _one_line_error(code, err)
    assert "mode-shift.parquet" in err and "Invalid value" not in err


def test_the_thesis_config_report_names_the_binding_limits_and_says_sizing_is_off(tmp_path, capsys, repo_root):
    """configs/thesis.toml runs drivability second and sizes nothing: the report used to say the
    binding limit was "none" (it read the last stage's table) and that sizing found ratings."""
    text = (repo_root / "configs/thesis.toml").read_text().replace('dir = "../results/thesis"', f'dir = "{tmp_path / "out"}"')
    text = text.replace('criteria = "screening_thesis.toml"', f'criteria = "{repo_root / "configs/screening_thesis.toml"}"')
    text = text.replace('vehicle = "hmmwv.toml"', f'vehicle = "{repo_root / "configs/hmmwv.toml"}"')
    config = tmp_path / "thesis.toml"
    config.write_text(text)
    code, out, err = run_cli(capsys, "run", "--config", str(config))
    assert code == 0, err
    report_text = (tmp_path / "out" / "report.md").read_text()
    drivability = pd.read_parquet(tmp_path / "out" / "drivability.parquet")
    top = drivability.loc[~drivability["passed"], "binding_constraint"].value_counts().index[0]
    assert f"Limit binding most often: {top} (" in report_text
    assert "Sizing is off in the criteria" in report_text and "Sizing finds" not in report_text


def test_off_a_terminal_progress_comes_as_paced_lines(monkeypatch, capsys):
    """A long DDP or comparison in a log: one line per interval, not per update, and none sooner."""
    import importlib

    app = importlib.import_module("splitsearch.cli.app")  # the module (the package's `app` is the Typer app)
    clock = [100.0]
    monkeypatch.setattr(app.time, "monotonic", lambda: clock[0])

    def work(progress):
        for i in range(1, 11):
            clock[0] += 10.0  # an update every 10 s, 100 s in all
            progress(i / 10)
        return "done"

    assert app._with_progress("ddp", work, interval_s=30.0) == "done"
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["ddp: 30 %, elapsed 0:30", "ddp: 60 %, elapsed 1:00", "ddp: 90 %, elapsed 1:30"]


def test_show_out_implies_plot(tmp_path, capsys):
    """Newcomer-style slip: `show CODE --out x.png` printed the text and drew nothing (--plot was needed too)."""
    out = tmp_path / "lever.png"
    code, text, _ = run_cli(capsys, "show", "C0 0C S0 RS", "--mode2", "C0 0C SR RS", "--out", str(out))
    assert code == 0 and out.is_file() and f"plot: {out}" in text
