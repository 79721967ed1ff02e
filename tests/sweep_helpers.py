"""Small sweeps for the sweep tests: the HMMWV on coarse DP grids over the first seconds of FTP75,
and fault-injecting compute functions (pickled by value so dask and pool workers can run them)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

COARSE_DDP = {
    "engine_speed_rpm = { start = 1000, stop = 3000, step = 50 }": "engine_speed_rpm = { start = 1000, stop = 3000, step = 100 }",
    "soc = { start = 0.4, stop = 0.7, step = 0.003 }": "soc = { start = 0.4, stop = 0.7, step = 0.01 }",
    "throttle = { start = 0.0, stop = 1.0, step = 0.025 }": "throttle = { start = 0.0, stop = 1.0, step = 0.1 }",
    "mg1_torque_nm = { start = -300, stop = 300, step = 15 }": "mg1_torque_nm = { start = -300, stop = 300, step = 30 }",
}


def coarse_hmmwv(folder: Path, replace: dict | None = None) -> Path:
    text = Path("configs/hmmwv.toml").read_text()
    for old, new in {**COARSE_DDP, **(replace or {})}.items():
        assert old in text, old
        text = text.replace(old, new)
    path = Path(folder) / "hmmwv_coarse.toml"
    path.write_text(text)
    return path


def sweep_toml(vehicle: Path, end_s: float = 30, pairs=((20, 40), (40, 20)), k1=(1.6, 2.2), k2=(1.8,), designs=("PT1", "PT2"),
               extra: str = "") -> str:
    blocks = {
        "PT1": '[[designs]]\nname = "PT1"\ndesign = "C0 0C S0 RS"\nmode2 = "C0 0C SR RS"\n',
        "PT2": '[[designs]]\nname = "PT2"\ndesign = "R0 CC S0 0S"\nmode2 = "R0 CC SR 0S"\n',
    }
    return (f'[sweep]\nvehicle = "{vehicle}"\ncycles = ["FTP75"]\nend_s = {end_s}\n{extra}\n'
            + "\n".join(blocks[d] for d in designs)
            + f"\n[ratings]\npairs = {[list(p) for p in pairs]}\n\n[ratios]\nk1 = {list(k1)}\nk2 = {list(k2)}\n")


def write_sweep(folder: Path, **kwargs) -> Path:
    folder = Path(folder)
    vehicle = coarse_hmmwv(folder)
    path = folder / "sweep.toml"
    path.write_text(sweep_toml(vehicle, **kwargs))
    return path


def raising_at(bad_k1: float, bad_mg1_kw: float, vehicle, trace, charge, soc_target):
    """The real DDP, except that the point with K1 = bad_k1 and MG1 = bad_mg1_kw raises."""
    from splitsearch.study.sweep import ddp_point

    if vehicle.design.gear_ratios[0] == bad_k1 and vehicle.mg1.rated_power_kw == bad_mg1_kw:
        raise RuntimeError(f"injected failure at K1 = {bad_k1}")
    return ddp_point(vehicle, trace, charge, soc_target)


def killing_once(marker: str, kill_k1: float, kill_mg1_kw: float, vehicle, trace, charge, soc_target):
    """The real DDP, except that the first worker to reach the chosen point dies (SIGKILL) there."""
    from splitsearch.study.sweep import ddp_point

    if vehicle.design.gear_ratios[0] == kill_k1 and vehicle.mg1.rated_power_kw == kill_mg1_kw:
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass
        else:
            os.write(fd, str(os.getpid()).encode())
            os.close(fd)
            os.kill(os.getpid(), signal.SIGKILL)
    return ddp_point(vehicle, trace, charge, soc_target)
