"""Figures (matplotlib, imported here only; Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from splitsearch.powertrain.cycles import MPS_PER_MPH

RPM_PER_RADPS = 30.0 / np.pi


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    tmp.replace(path)
    return path


def plot_simulation(result, folder, prefix: str = "simulate_") -> list[Path]:
    """PREFIXspeed.png (speed vs the cycle and the error), PREFIXsoc.png, PREFIXengine_map.png (operating points on BSFC)."""
    plt = _pyplot()
    folder = Path(folder)
    f = result.frame
    s = result.summary
    out = []
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot(f["time_s"], f["speed_ref_mps"] / MPS_PER_MPH, color="0.6", lw=2, label=f"cycle {s['cycle']}")
    ax.plot(f["time_s"], f["speed_mps"] / MPS_PER_MPH, color="C0", lw=1, label="vehicle")
    ax.set_ylabel("speed [mph]")
    ax.legend(loc="upper right")
    ax.set_title(f"{s['vehicle']} — {s['design']}" + (f" / {s['mode2']}" if s.get("mode2") else ""))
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
    ax.axhline(b.soc_min, color="0.5", ls=":")
    ax.axhline(b.soc_max, color="0.5", ls=":")
    ax.set_ylabel("SOC [-]")
    ax.set_xlabel("time [s]")
    if "mode" in f and f["mode"].max() > 1:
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
    ax.clabel(cs, fmt="%d", fontsize=7)
    ax.plot(engine.speed_radps * RPM_PER_RADPS, engine.max_torque_nm_vs_speed, "k-", lw=1.5, label="max torque")
    ool = engine.optimal_line()
    ax.plot(ool.speed_radps * RPM_PER_RADPS, ool.torque_nm, "k--", lw=1, label="optimal operating line")
    m = np.asarray(mask, dtype=bool)
    ax.plot(np.asarray(speed_radps)[m] * RPM_PER_RADPS, np.asarray(torque_nm)[m], ".", ms=2, color="C3", alpha=0.4, label="operating points")
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel("engine torque [N·m]")
    ax.set_title(f"{title} — {engine.name} (BSFC contours, g/kWh)")
    ax.legend(loc="lower right", fontsize=8)
    out = _save(fig, path)
    plt.close(fig)
    return out


def plot_funnel(rows: list[dict], path: Path) -> Path:
    """The screening funnel: designs in and passed per step."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 0.6 * len(rows) + 1.5))
    names = [r["stage"] for r in rows][::-1]
    passed = [r["passed"] for r in rows][::-1]
    inn = [r["in"] for r in rows][::-1]
    ax.barh(names, inn, color="0.85", label="in")
    ax.barh(names, passed, color="C0", label="passed")
    for i, (a, b) in enumerate(zip(inn, passed)):
        ax.text(max(a, 1) * 1.01, i, f"{b} / {a}", va="center", fontsize=9)
    ax.set_xlabel("designs")
    ax.set_xlim(0, max(inn + [1]) * 1.2)
    ax.set_title("screening funnel")
    ax.legend(loc="lower right")
    out = _save(fig, path)
    plt.close(fig)
    return out


SHAFT_COLORS = {"engine": "C3", "output": "C0", "MG1": "C2", "MG2": "C1"}


def plot_design(design, ratios, path: Path, mode2=None) -> Path:
    """Lever diagram (one lever per PG) and the MG speed, torque and power against the
    input/output speed ratio, normalised to the engine (speed 1, torque 1: Figs. 3.2, B.2-B.5),
    for each mode given (mode 1 solid, mode 2 dashed)."""

    from splitsearch.design.codes import gear_substitutions
    from splitsearch.design.model import analyze_mode, mg_speed_matrix, mg_torque_matrix

    plt = _pyplot()
    modes = [design] + ([mode2] if mode2 is not None else [])
    fig = plt.figure(figsize=(13, 7.5))
    grid = fig.add_gridspec(3, 2 + len(modes), width_ratios=[1.0] * len(modes) + [1.6, 1.6])
    for m, mode in enumerate(modes):
        _lever(fig.add_subplot(grid[:, m]), mode, ratios, f"mode {m + 1}: {mode.code}")
    r = np.linspace(0.2, 5.0, 400)
    axes = [fig.add_subplot(grid[i, len(modes):]) for i in range(3)]
    for m, mode in enumerate(modes):
        D = mode.D_kinematic().subs(gear_substitutions(mode, ratios))
        N = np.array(mg_speed_matrix(D).evalf(), dtype=float)
        Ts = np.array(mg_torque_matrix(D).evalf(), dtype=float)
        w_out = 1.0 / r
        speed = N[:, 0][:, None] * 1.0 + N[:, 1][:, None] * w_out[None, :]
        torque = Ts[:, 0][:, None] * 1.0 + Ts[:, 1][:, None] * (-r)[None, :]  # output torque = r (power 1)
        power = speed * torque
        style = "-" if m == 0 else "--"
        for i, name in enumerate(("MG1", "MG2")):
            for ax, values in zip(axes, (speed, torque, power)):
                ax.plot(r, values[i], style, color=SHAFT_COLORS[name], label=f"{name} mode {m + 1}")
        analysis = analyze_mode(mode, ratios)
        for mp in analysis.mechanical_points:
            for ax in axes:
                ax.axvline(float(mp), color="0.5", ls=style, lw=0.7)
    for ax, label in zip(axes, ("speed / engine speed", "torque / engine torque", "power / engine power")):
        ax.set_ylabel(label)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylim(-4, 4)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2, loc="upper right")
    axes[-1].set_xlabel("input/output speed ratio ω_e/ω_out (mechanical points dotted)")
    ks = ", ".join(f"K{i + 1} = {k:g}" for i, k in enumerate(ratios[: design.n_pgs]))
    fig.suptitle(f"{design.code}" + (f"  /  {mode2.code}" if mode2 is not None else "") + f"   ({ks})")
    out = _save(fig, path)
    plt.close(fig)
    return out


def _lever(ax, design, ratios, title):
    """One vertical lever per PG: sun, carrier, ring at heights set by the tooth ratio (carrier
    between, S–C : C–R = R : S); shafts linked across PGs by coloured lines."""
    ax.set_title(title, fontsize=9)
    positions = {}
    labels = design.row_labels
    for j in range(design.n_pgs):
        k = float(ratios[j])
        ys = {"S": 0.0, "C": k / (1 + k), "R": 1.0}
        x = j * 1.0
        ax.plot([x, x], [0, 1], color="k", lw=2)
        for node, y in ys.items():
            row = next((i for i, rw in enumerate(design.rows) if rw[j] == node), None)
            if row is None:
                ax.plot([x - 0.15, x + 0.15], [y, y], color="k", lw=1)
                ax.text(x + 0.18, y, f"{node} (ground)", va="center", fontsize=7)
                ax.plot([x - 0.1, x - 0.05, x, x + 0.05, x + 0.1], [y - 0.03] * 5, "k|", ms=4)
                continue
            shaft = labels[row]
            color = SHAFT_COLORS.get(shaft, "0.4")
            ax.plot(x, y, "o", color=color, ms=9)
            ax.text(x + 0.1, y, f"{node}{j + 1}: {shaft}", va="center", fontsize=8, color=color)
            positions.setdefault(shaft, []).append((x, y))
    if design.mg2_on_output:
        for x, y in positions.get("output", []):
            ax.text(x + 0.1, y - 0.06, "+ MG2", fontsize=8, color=SHAFT_COLORS["MG2"])
    for shaft, pts in positions.items():
        if len(pts) > 1:
            xs, ys = zip(*pts)
            ax.plot(xs, ys, color=SHAFT_COLORS.get(shaft, "0.4"), lw=1, ls=":")
    ax.set_xlim(-0.5, design.n_pgs + 0.2)
    ax.set_ylim(-0.15, 1.15)
    ax.axis("off")


def plot_ddp(bench, powertrain, folder) -> list[Path]:
    """Fig. 5.2-style panels (speed, SOC, engine command, MG1 torque) and the engine points on BSFC."""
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
    axes[0].set_title(f"DDP — {s['vehicle']} — {s['design']} — {s['cycle']} ({s['fuel_economy_mpg']:.1f} mpg)")
    out = [_save(fig, folder / "ddp_fig52.png")]
    plt.close(fig)
    on = f["fuel_g"] > 0
    out.append(plot_engine_map(powertrain.engine, f["engine_speed_mid_radps"], f["engine_torque_nm"], on, folder / "ddp_engine_map.png", "DDP engine operating points"))
    return out
