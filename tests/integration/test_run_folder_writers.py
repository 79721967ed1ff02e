"""Run-folder writers (``splitsearch.study.report``): a live generation is left alone by others'
recovery, a generation replaces a folder whole (and a kill mid-move rolls forward), a second main
job on a folder is refused, and a DDP run replaces every file of the DDP run before it."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pandas as pd
import pytest

from splitsearch.cli import main
from splitsearch.design.codes import code_id
from splitsearch.study import report

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")


def test_a_live_generation_survives_another_process_recovering_the_folder(tmp_path):
    """The main job's finalists generation stays open through its DDPs; a `screen` or reader in another
    process recovers the folder meanwhile and used to delete every ``.gen-*`` it found."""
    run = tmp_path / "run"
    run.mkdir()
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            with report.Generation(run) as gen:
                (gen.folder / "a.txt").write_text("mine")
                os.write(write, b"1")
                time.sleep(1.5)  # the other process recovers now
        finally:
            os._exit(0)
    os.read(read, 1)
    live = list(run.glob(".gen-*"))
    report.recover(run)  # another process: the folder is locked by its owner
    assert live and all(p.is_dir() for p in live)
    os.waitpid(pid, 0)
    assert (run / "a.txt").read_text() == "mine" and not list(run.glob(".gen-*"))
    (run / ".gen-dead").mkdir()  # a dead generation's folder: nobody holds it
    report.recover(run)
    assert not (run / ".gen-dead").exists()


def test_a_generation_replaces_a_folder_whole(tmp_path):
    run = tmp_path / "run"
    (run / "finalists" / "old_design").mkdir(parents=True)
    (run / "finalists" / "old_design" / "x.parquet").write_text("old")
    with report.Generation(run) as gen:
        (gen.folder / "finalists" / "new_design").mkdir(parents=True)
        (gen.folder / "finalists" / "new_design" / "x.parquet").write_text("new")
    assert sorted(p.name for p in (run / "finalists").iterdir()) == ["new_design"]
    with report.Generation(run) as gen:
        gen.remove(["finalists"])
    assert not (run / "finalists").exists() and not [p for p in run.iterdir() if p.name.startswith(".gen")]


@pytest.mark.parametrize("moment", ["before the old folder moved", "old folder moved, new one not yet"])
def test_a_folder_commit_killed_half_way_rolls_forward(tmp_path, moment):
    run = tmp_path / "run"
    (run / "finalists" / "old").mkdir(parents=True)
    gen = run / ".gen-abc"
    (gen / "finalists" / "new").mkdir(parents=True)
    (gen / "finalists.csv").write_text("new")
    if moment != "before the old folder moved":
        os.rename(run / "finalists", run / ".gen-abc.old-finalists")
    (run / ".commit-abc.json").write_text(json.dumps({"files": ["finalists", "finalists.csv"], "remove": []}))
    report.recover(run)
    assert sorted(p.name for p in run.iterdir()) == ["finalists", "finalists.csv"]
    assert sorted(p.name for p in (run / "finalists").iterdir()) == ["new"]


def test_a_second_main_job_on_the_same_folder_is_refused(tmp_path, capsys):
    run = tmp_path / "out"
    config = tmp_path / "job.toml"
    config.write_text(f'[run]\ndir = "{run}"\njobs = 1\n[search]\npgs = 2\nstages = ["rank"]\n')
    with report.sole_writer(report.prepare_run_dir(run), "main job"):  # the first job (its lock: a new open file, as in another process)
        code = main(["run", "--config", str(config)])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "is in use by another main job" in err and str(run) in err
        assert not (run / "enumerate.parquet").exists()
    with report.sole_writer(run, "main job"):  # released at the first one's end: the next one may run
        pass


def test_a_killed_main_job_releases_the_folder(tmp_path):
    run = report.prepare_run_dir(tmp_path / "out")
    pid = os.fork()
    if pid == 0:
        with report.sole_writer(run, "main job"):
            os.kill(os.getpid(), signal.SIGKILL)
    os.waitpid(pid, 0)
    with report.sole_writer(run, "main job"):  # the kernel released the dead job's lock
        pass


def test_each_ddp_run_replaces_the_files_of_the_one_before(repo_root, tmp_path, capsys):
    """Attacker probe: a single-design `ddp` after `ddp --from-screen` left the survivors'
    trajectories and the summary's ddp entry beside the new ``ddp.csv``; the other way round left
    ``ddp.json``, ``ddp_trajectory.parquet`` and the plots."""
    text = (repo_root / "configs/prius_ths.toml").read_text()
    vehicle = tmp_path / "prius.toml"
    vehicle.write_text(text[: text.index("[ddp]")] + text[text.index("[simulation]"):]
                       + '[ddp]\nengine_speed_rpm = { start = 1000, stop = 2000, step = 250 }\nsoc = { start = 0.5, stop = 0.7, step = 0.02 }\n'
                       'throttle = { start = 0.0, stop = 1.0, step = 0.25 }\nmg1_torque_nm = { start = -50, stop = 50, step = 10 }\n')
    cycle = tmp_path / "cyc.csv"
    pd.DataFrame({"time_s": np.arange(8, dtype=float), "speed_mps": [0, 1, 2.5, 4, 4.5, 3, 1, 0]}).to_csv(cycle, index=False)
    screen = tmp_path / "screen"
    screen.mkdir()
    pd.DataFrame({"design_id": [code_id("C R S out")], "design": ["C R S out"], "mode2": [""], "passed": [True]}).to_parquet(screen / "mode-shift.parquet")
    run = tmp_path / "ddp"
    common = ["--vehicle", str(vehicle), "--cycle", str(cycle), "--run", str(run), "--charge", "penalty", "--soc-target", "0.6"]

    def files():
        return sorted(p.name for p in run.iterdir() if not p.name.startswith("."))

    assert main(["ddp", *common]) == 0
    single = files()
    assert "ddp.json" in single and "ddp_trajectory.parquet" in single
    assert main(["ddp", "--from-screen", str(screen), *common]) == 0
    screened = files()
    assert "ddp.json" not in screened and "ddp_trajectory.parquet" not in screened and not [n for n in screened if n.endswith(".png")]
    assert [n for n in screened if n.startswith("ddp_trajectory_")] and "ddp" in report.read_summary(run)
    assert main(["ddp", *common]) == 0
    assert files() == single and "ddp" not in report.read_summary(run)
    capsys.readouterr()


def test_the_main_job_redoes_no_finalist_ddp_it_has_done(tmp_path, capsys, monkeypatch):
    """Newcomer probe: a second main job on the same config redid all eight DDPs (324 s) for the
    same figures. A DDP done with the same inputs is now taken from RUN/ddp_cache; one whose entry
    is missing or damaged, or whose inputs differ (another cut of the cycle), is computed."""
    import shutil

    import main_job_helpers

    run, (argv, other) = main_job_helpers.prepare(tmp_path, monkeypatch)
    assert main(argv) == 0
    first = pd.read_parquet(run / "finalists.parquet")
    assert first["required_mg_kw"].notna().all() and "MG-relabelled twin" in (run / "report.md").read_text()  # why twins' ratings differ
    entries = sorted((run / "ddp_cache").iterdir())
    assert len(entries) == len(first) and "taken from" not in capsys.readouterr().out
    assert main(argv) == 0
    assert f"{len(first)} of {len(first)} taken from" in capsys.readouterr().out
    pd.testing.assert_frame_equal(pd.read_parquet(run / "finalists.parquet"), first)
    shutil.rmtree(entries[0])  # as a run killed before that DDP was done
    (entries[1] / "result.json").write_text('{"key": "truncat')
    assert main(argv) == 0
    assert f"{len(first) - 2} of {len(first)} taken from" in capsys.readouterr().out
    pd.testing.assert_frame_equal(pd.read_parquet(run / "finalists.parquet").drop(columns="solve_s"), first.drop(columns="solve_s"))
    assert main(other) == 0
    assert "taken from" not in capsys.readouterr().out and len(list((run / "ddp_cache").iterdir())) == 2 * len(first)


def test_the_main_job_compiles_the_kernels_before_its_workers_start(tmp_path, capsys, monkeypatch):
    """Newcomer probe: after an install the first finalist's solve_s was 274 s (the others 62-91):
    its worker compiled the kernels. The main job now compiles them itself first, on a few seconds
    of the cycle, and says so."""
    import main_job_helpers
    from splitsearch.study import main_job

    run, (argv, _) = main_job_helpers.prepare(tmp_path, monkeypatch)
    monkeypatch.setattr(main_job, "kernels_cached", lambda: False)
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "compiling the DP's kernels first" in out and "ddp               compiled (" in out
    assert out.index("compiled (") < out.index("ddp               1/")


def test_an_output_name_taken_by_a_folder_is_refused_before_anything_moves(tmp_path, capsys):
    """Attacker probe: with enumerate.parquet replaced by a folder, `enumerate` exited 2 but had
    already replaced enumerate.csv, and left its journal: the commit found the folder half-way."""
    run = tmp_path / "run"
    assert main(["enumerate", "--run", str(run)]) == 0
    (run / "enumerate.csv").write_text((run / "enumerate.csv").read_text() + "marker\n")
    before = (run / "enumerate.csv").read_text()
    (run / "enumerate.parquet").unlink()
    (run / "enumerate.parquet").mkdir()
    capsys.readouterr()
    assert main(["enumerate", "--run", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "enumerate.parquet' : it is a folder".replace("' :", "':") in err
    assert (run / "enumerate.csv").read_text() == before
    report.recover(run)
    assert not [p.name for p in run.iterdir() if p.name.startswith(".")] and (run / "enumerate.csv").read_text() == before


def test_a_stage_run_by_hand_is_refused_while_a_main_job_runs_in_the_folder(tmp_path, capsys):
    """Attacker probe: `screen --stage rank` into a folder where a main job ran was accepted and
    committed between the job's own stages."""
    run = tmp_path / "run"
    assert main(["enumerate", "--run", str(run)]) == 0
    capsys.readouterr()
    with report.sole_writer(run, "main job"):  # as the main job holds it (the stage does not make the lock file)
        for argv in (["screen", "--stage", "rank", "--run", str(run)], ["enumerate", "--run", str(run)]):
            assert main(argv) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and "is in use by another main job or stage; wait for it or use another --run" in err
    assert not (run / "rank.parquet").exists()
    assert main(["screen", "--stage", "rank", "--run", str(run)]) == 0  # released


@pytest.mark.parametrize("damage", [b"\xff\xfe{not json", b"[1, 2]", b'"text"'])
def test_a_damaged_summary_is_read_as_empty_and_rewritten_whole(tmp_path, damage):
    """Attacker probe: summary.json of bytes that are not UTF-8, or JSON that is not an object,
    ended a stage in a traceback (exit 1) after it had run. It reads as absent, as unparsable JSON did."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_bytes(damage)
    assert report.read_summary(run) == {}
    report.update_summary(run, "rank", {"in": 3, "passed": 1})
    assert json.loads((run / "summary.json").read_text())["rank"] == {"in": 3, "passed": 1}
