"""A main job whose screening is read from a prepared folder (four designs, coarse launch and DDP
grids, FTP75 cut short), for tests of the finalists step: the stages' own behaviour is tested
elsewhere, and the full enumeration and rank would take most of each run."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from splitsearch.cli import main
from splitsearch.design.space import enumerate_designs
from splitsearch.study import main_job, report

REPO = Path(__file__).resolve().parents[1]
CODES = ["C0 0C S0 RS", "R0 CC S0 0S", "S0 CC R0 0S", "0C C0 SS RR"]
LAUNCH = """
[drivability]
power_kw = 20
step_s = 1.0
engine_speed_rpm = { start = 1000, stop = 3000, step = 200 }
throttle = { start = 0.0, stop = 1.0, step = 0.25 }
mg1_torque_nm = { start = -300, stop = 300, step = 50 }
"""


def prepare(tmp_path: Path, monkeypatch, ends=(25, 30)) -> tuple[Path, list[list[str]]]:
    """The run folder with the screening done, ``main_job`` reading it instead of screening, and
    one `run --config` argv per cut of FTP75 in ``ends``."""
    run = tmp_path / "run"
    enum = enumerate_designs(2)
    with report.Generation(run) as gen:
        gen.write_table(enum[enum["design"].isin(CODES)].reset_index(drop=True), "enumerate")
    criteria = tmp_path / "criteria.toml"
    criteria.write_text(f'vehicle = "{REPO / "configs/hmmwv.toml"}"\n' + LAUNCH)
    assert main(["screen", "--stage", "all", "--run", str(run), "--config", str(criteria)]) == 0
    monkeypatch.setattr(main_job, "enumerate_run", lambda folder, pgs: (None, {"total_found": 4, "thesis_total": 1152}))
    monkeypatch.setattr(main_job, "screen_run", lambda folder, stage, *a, **k: SimpleNamespace(
        table=report.read_table(folder, stage), info=report.read_summary(folder)[stage]))
    argv = []
    for end in ends:
        config = tmp_path / f"main_{end}.toml"
        config.write_text(f'[run]\ndir = "{run}"\njobs = 1\n[search]\npgs = 2\nstages = ["rank", "drivability"]\ncriteria = "{criteria}"\n'
                          f'[ddp]\nvehicle = "{REPO / "configs/hmmwv.toml"}"\ncycles = ["FTP75"]\nend_s = {end}\ncharge = "penalty"\n'
                          'grid_steps = { engine_speed_rpm = 250, soc = 0.02, throttle = 0.25, mg1_torque_nm = 50 }\n')
        argv.append(["run", "--config", str(config)])
    return run, argv
