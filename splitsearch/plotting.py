"""Figures of the result objects (matplotlib, imported inside the functions only; Agg backend).

Base layer: duck-typed on the results (``frame``, ``summary``), so that :class:`SimulationResult`
and :class:`DDPResult` can offer ``.plot()`` without importing the study layer.
"""

from __future__ import annotations

import re

from pathlib import Path

import numpy as np

from splitsearch.units import MPS_PER_MPH, RPM_PER_RADPS


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    tmp = path.with_name(f".{path.name}.tmp.png")
    try:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def plot_simulation(result, folder, prefix: str = "simulate_") -> list[Path]:
    """PREFIXspeed.png (speed vs the cycle and the error), PREFIXsoc.png, PREFIXengine_map.png (operating points on BSFC)."""
    plt = _pyplot()
    folder = Path(folder)
    f = result.frame
    s = result.summary
    out = []
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    # the vehicle under the cycle (dashed, on top) so both stay visible; the legend above the axes, off the trace
    ax.plot(f["time_s"], f["speed_mps"] / MPS_PER_MPH, color="C0", lw=1.6, label="vehicle", zorder=2)
    ax.plot(f["time_s"], f["speed_ref_mps"] / MPS_PER_MPH, color="k", lw=0.8, ls="--", label=f"cycle {s['cycle']}", zorder=3)
    ax.set_ylabel("speed [mph]")
    ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=2, fontsize=8, frameon=False)
    # the title above the legend's row (beside it, a long name ran under the legend)
    fig.suptitle(f"{s['vehicle']} — {s['design']}" + (f" / {s['mode2']}" if s.get("mode2") else ""), x=0.01, ha="left", fontsize=10)
    err = (f["speed_mps"] - f["speed_ref_mps"]) / MPS_PER_MPH
    ax2.plot(f["time_s"], err, color="C3", lw=0.8)
    ax2.axhspan(-2, 2, color="C2", alpha=0.15, label="±2 mph")
    ax2.set_ylabel("error [mph]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper right")
    out.append(_save(fig, folder / f"{prefix}speed.png"))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(10, 3.5))
    ax.plot(f["time_s"], f["soc"], color="C1")
    b = result.powertrain.config.battery
    ax.axhline(b.soc_min, color="0.5", ls=":", label=f"SOC window {b.soc_min:g}-{b.soc_max:g}")
    ax.axhline(b.soc_max, color="0.5", ls=":")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_ylabel("SOC [-]")
    ax.set_xlabel("time [s]")
    if "mode" in f and (s.get("mode2") or f["mode"].max() > 1):  # a two-mode design: its mode trace, shifted or not
        ax3 = ax.twinx()
        ax3.step(f["time_s"], f["mode"], color="C4", lw=0.7, where="post")
        ax3.set_ylabel("mode")
        ax3.set_yticks([1, 2])
    out.append(_save(fig, folder / f"{prefix}soc.png"))
    plt.close(fig)

    out.append(plot_engine_map(result.powertrain.engine, f["engine_speed_radps"], f["engine_torque_nm"], f["fuel_rate_gps"] > 0, folder / f"{prefix}engine_map.png"))
    return out


def plot_engine_map(engine, speed_radps, torque_nm, mask, path: Path, title: str = "engine operating points") -> Path:
    """Operating points over the BSFC map (g/kWh), with the max-torque curve and the optimal line."""
    plt = _pyplot()
    w = np.linspace(engine.min_speed_radps, engine.max_speed_radps, 120)
    t = np.linspace(max(1.0, engine.torque_nm[0] * 0.2), float(engine.max_torque_nm_vs_speed.max()) * 1.02, 120)
    W, T = np.meshgrid(w, t)
    fuel = engine.fuel_rate(W, T)
    bsfc = np.where(T <= engine.max_torque(W), fuel * 3.6e6 / np.maximum(W * T, 1e-9), np.nan)
    fig, ax = plt.subplots(figsize=(8, 5.5))
    levels = np.unique(np.percentile(bsfc[np.isfinite(bsfc)], [1, 5, 10, 20, 35, 50, 70, 90]).round(0))
    cs = ax.contour(W * RPM_PER_RADPS, T, bsfc, levels=levels, cmap="viridis_r", linewidths=0.8)
    ax.clabel(cs, fmt="%d", fontsize=7, colors="k")  # the colormap's yellow labels were unreadable on white
    ax.plot(engine.speed_radps * RPM_PER_RADPS, engine.max_torque_nm_vs_speed, "k-", lw=1.5, label="max torque")
    ool = engine.optimal_line()
    ax.plot(ool.speed_radps * RPM_PER_RADPS, ool.torque_nm, "k--", lw=1, label="optimal operating line")
    m = np.asarray(mask, dtype=bool)
    shown, rpm = np.asarray(torque_nm)[m], np.asarray(speed_radps)[m] * RPM_PER_RADPS
    lo_rpm, hi_rpm = engine.min_speed_radps * RPM_PER_RADPS, engine.max_speed_radps * RPM_PER_RADPS
    off = (rpm < lo_rpm - 1e-6) | (rpm > hi_rpm + 1e-6)  # outside the map's speed range: the model extrapolates there
    ax.plot(rpm[~off], shown[~off], ".", ms=3, color="C3", alpha=0.5, label="operating points")
    if off.any():
        ax.plot(rpm[off], shown[off], "x", ms=4, color="C1", label=f"outside the map's {lo_rpm:.0f}-{hi_rpm:.0f} rpm ({int(off.sum())} samples)")
    lo_x, hi_x = (min(float(rpm.min()), lo_rpm), max(float(rpm.max()), hi_rpm)) if rpm.size else (lo_rpm, hi_rpm)
    ax.set_xlim(lo_x - 0.02 * (hi_x - lo_x), hi_x + 0.02 * (hi_x - lo_x))  # points at the map's edge speeds shown whole
    # the same torque axis for every plot, from 0 (or below it, to show points of negative engine torque)
    low = min(0.0, float(shown.min()) if shown.size else 0.0)
    ax.set_ylim(50.0 * np.floor(low * 1.05 / 50.0), float(engine.max_torque_nm_vs_speed.max()) * 1.08)
    if low < 0:
        ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel("engine torque [N·m]")
    name = re.sub(r"x(\d+\.\d+)$", lambda m: f" torque-scaled ×{float(m.group(1)):.2f}", engine.name)  # Engine.scaled's "NAMEx1.4882"
    ax.set_title(f"{title} — {name} (BSFC contours, g/kWh)")
    ax.legend(loc="lower right", fontsize=8)
    out = _save(fig, path)
    plt.close(fig)
    return out


def _mpg_caption(summary: dict) -> str:
    """The fuel economy as the tables give it: SOC-corrected first, the raw figure and SOC change beside it."""
    raw = f"{summary['fuel_economy_mpg']:.1f} mpg raw"
    if summary.get("soc_start") is not None and summary.get("soc_end") is not None:
        raw += f", SOC {summary['soc_start']:.3f} → {summary['soc_end']:.3f}"
    corrected = summary.get("soc_corrected_mpg")
    return raw if corrected is None or corrected != corrected else f"{corrected:.1f} mpg SOC-corrected; {raw}"


def plot_ddp(bench, powertrain, folder, prefix: str = "ddp_") -> list[Path]:
    """Fig. 5.2-style panels (speed, SOC, engine command, MG1 torque) and the engine points on BSFC
    (``{prefix}fig52.png``, ``{prefix}engine_map.png``)."""
    plt = _pyplot()
    folder = Path(folder)
    f = bench.trajectory.frame
    s = bench.summary
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    axes[0].plot(f["time_s"], f["speed_mps"] / MPS_PER_MPH, color="C0")
    axes[0].set_ylabel("speed [mph]")
    axes[1].plot(f["time_s"], f["soc"], color="C1")
    axes[1].set_ylabel("SOC [-]")
    axes[2].plot(f["time_s"], f["throttle"], color="C3", lw=0.8)
    axes[2].set_ylabel("engine throttle [-]")
    axes[3].plot(f["time_s"], f["mg1_torque_nm"], color="C2", lw=0.8)
    axes[3].set_ylabel("MG1 torque [N·m]")
    axes[3].set_xlabel("time [s]")
    axes[0].set_title(f"DDP — {s['vehicle']} — {s['design']}" + (f" / {s['mode2']}" if s.get("mode2") else "")
                      + f" — {s['cycle']}\n{_mpg_caption(s)}")
    if s.get("mode2") and "mode" in f:  # a two-mode design: which mode, on the speed panel
        twin = axes[0].twinx()
        twin.step(f["time_s"], f["mode"], color="C4", lw=0.8, where="post", label="mode")
        twin.set_ylabel("mode")
        twin.set_yticks([1, 2])
        twin.set_ylim(0.5, 2.5)
    out = [_save(fig, folder / f"{prefix}fig52.png")]
    plt.close(fig)
    speed, torque, on = ddp_engine_points(f)
    out.append(plot_engine_map(powertrain.engine, speed, torque, on, folder / f"{prefix}engine_map.png", "DDP engine operating points"))
    return out


def ddp_engine_points(frame):
    """(speed, torque, fuelled) of a DDP trajectory's engine points, each at the speed its torque
    was evaluated at: the DP takes the engine torque from the throttle at the step's start speed
    (``engine_speed_radps``), so plotting it at the mid-step speed put full-throttle points of an
    accelerating engine above the max-torque curve."""
    return frame["engine_speed_radps"], frame["engine_torque_nm"], frame["fuel_g"] > 0
