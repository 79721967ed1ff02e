"""Figures of the study layer: the screening funnel and a design's lever diagram (matplotlib via
:mod:`splitsearch.plotting`); the result objects' figures live in :mod:`splitsearch.plotting`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from splitsearch.design.codes import gear_substitutions
from splitsearch.design.model import analyze_mode, mg_speed_matrix, mg_torque_matrix
from splitsearch.plotting import _pyplot, _save, plot_ddp, plot_engine_map, plot_simulation
from splitsearch.units import MPS_PER_MPH, RPM_PER_RADPS

__all__ = ["plot_ddp", "plot_design", "plot_engine_map", "plot_estimate", "plot_estimate_vs_ddp", "plot_funnel", "plot_simulation", "rank_agreement"]


def kw_range(lo, hi) -> str:
    """A range of ratings: "45 kW", "45-68 kW", or "" where there is none."""
    return "" if lo is None else (f"{lo:g} kW" if lo == hi else f"{lo:g}-{hi:g} kW")


def plot_funnel(rows: list[dict], path: Path, subtitle: str = "") -> Path:
    """The screening funnel: designs in and passed per step; ``subtitle`` names the vehicle and criteria."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 0.6 * len(rows) + 1.5))
    names = [r["stage"] for r in rows][::-1]
    passed = [r["passed"] for r in rows][::-1]
    inn = [r["in"] for r in rows][::-1]
    # a log axis: the counts run from tens of thousands to a handful (a bar of 0 is drawn at 0.5, labelled 0)
    ax.barh(names, [max(a, 0.5) for a in inn], color="0.85", label="in")
    ax.barh(names, [max(b, 0.5) for b in passed], color="C0", label="passed")
    ax.set_xscale("log")
    top = max(inn + [1])
    for i, (a, b, r) in enumerate(zip(inn, passed, rows[::-1])):
        at = kw_range(*(r.get("sized_kw") or (None, None)))
        sized = "" if "sized" not in r else f";  {r['sized']} with sized MGs" + (f" ({at})" if at else "")
        ax.text(max(a, 1) * 1.15, i, f"{b} / {a}{sized}", va="center", fontsize=9)
    ax.set_xlabel("designs (log scale)")
    ax.set_xlim(0.5, top * 20)
    ax.set_title("screening funnel" + (f"\n{subtitle}" if subtitle else ""), fontsize=10)
    ax.legend(loc="lower right", fontsize=8)  # the last stages (smallest bars) are at the bottom
    out = _save(fig, path)
    plt.close(fig)
    return out


SHAFT_COLORS = {"engine": "C3", "output": "C0", "MG1": "C2", "MG2": "C1"}
MP_STYLES = ((":", "k", 1.4), ("-.", "0.6", 1.0))  # mechanical-point lines of mode 1 and mode 2: style, colour, width (in the legend)


def plot_design(design, ratios, path: Path, mode2=None) -> Path:
    """Lever diagram (one lever per PG) and the MG speed, torque and power against the
    input/output speed ratio, normalised to the engine (speed 1, torque 1: Figs. 3.2, B.2-B.5),
    for each mode given (mode 1 solid, mode 2 dashed)."""

    plt = _pyplot()
    modes = [design] + ([mode2] if mode2 is not None else [])
    fig = plt.figure(figsize=(13, 7.5))
    grid = fig.add_gridspec(3, 2 + len(modes), width_ratios=[1.0] * len(modes) + [1.6, 1.6], wspace=0.45)  # room for the labels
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
        ls, color, lw = MP_STYLES[m]
        for i, mp in enumerate(analysis.mechanical_points):
            for ax in axes:  # mode 1's on top of mode 2's where they coincide, its dots over the dashes
                ax.axvline(float(mp), color=color, ls=ls, lw=lw, zorder=3 - m,
                           label=f"mechanical point{'s' if len(analysis.mechanical_points) > 1 else ''}, mode {m + 1}" if i == 0 else None)
    for ax, label in zip(axes, ("speed / engine speed", "torque / engine torque", "power / engine power")):
        ax.set_ylabel(label)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylim(-4, 4)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2, loc="upper right")
    axes[-1].set_xlabel("input/output speed ratio ω_e/ω_out")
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
        # labels outside the levers: the first PG's to its left, the others' to their right, so no
        # label runs into the next lever's nodes
        side, align = (-1, "right") if j == 0 and design.n_pgs > 1 else (1, "left")
        ax.plot([x, x], [0, 1], color="k", lw=2)
        for node, y in ys.items():
            row = next((i for i, rw in enumerate(design.rows) if rw[j] == node), None)
            if row is None:
                ax.plot([x - 0.15, x + 0.15], [y, y], color="k", lw=1)
                ax.text(x + side * 0.18, y, f"{node}{j + 1} (ground)", va="center", ha=align, fontsize=7)
                ax.plot([x - 0.1, x - 0.05, x, x + 0.05, x + 0.1], [y - 0.03] * 5, "k|", ms=4)
                continue
            shaft = labels[row]
            color = SHAFT_COLORS.get(shaft, "0.4")
            ax.plot(x, y, "o", color=color, ms=9)
            ax.text(x + side * 0.17, y, f"{node}{j + 1}: {shaft}", va="center", ha=align, fontsize=8, color=color)  # clear of the marker
            positions.setdefault(shaft, []).append((x, y))
    if design.mg2_on_output:
        for x, y in positions.get("output", []):
            ax.text(x + 0.17, y - 0.06, "+ MG2", fontsize=8, color=SHAFT_COLORS["MG2"])
    for shaft, pts in positions.items():
        if len(pts) > 1:
            xs, ys = zip(*pts)
            ax.plot(xs, ys, color=SHAFT_COLORS.get(shaft, "0.4"), lw=1, ls=":")
    ax.set_xlim(-1.0 if design.n_pgs > 1 else -0.5, design.n_pgs)
    ax.set_ylim(-0.15, 1.15)
    ax.axis("off")


def rank_agreement(reference, estimate) -> dict:
    """Spearman's rank correlation (average ranks for ties; NaN under 3 points, where it says
    nothing) and the mean absolute and mean signed error of ``estimate`` in % of ``reference``
    (from one point on), over the points where both are finite."""
    ref, est = np.asarray(reference, dtype=float), np.asarray(estimate, dtype=float)
    keep = np.isfinite(ref) & np.isfinite(est)
    ref, est = ref[keep], est[keep]
    err = 100 * (est - ref) / ref
    if ref.size < 3:
        mae, bias = (float(np.abs(err).mean()), float(err.mean())) if ref.size else (float("nan"), float("nan"))
        return {"n": int(ref.size), "spearman": float("nan"), "mae_pct": mae, "bias_pct": bias}

    def ranks(x):
        order = np.argsort(x, kind="stable")
        r = np.empty(x.size)
        r[order] = np.arange(x.size, dtype=float)
        for value in np.unique(x):  # ties share their mean rank
            tied = x == value
            r[tied] = r[tied].mean()
        return r

    rho = float(np.corrcoef(ranks(ref), ranks(est))[0, 1])
    return {"n": int(ref.size), "spearman": rho, "mae_pct": float(np.abs(err).mean()), "bias_pct": float(err.mean())}


def plot_estimate_vs_ddp(table, path: Path, x: str = "ddp_mpg", y: str = "estimate_mpg", group: str = "group", title: str = "") -> Path:
    """Scatter of the estimator's SOC-corrected mpg against the DDP's (one point per design and size,
    coloured by ``group``), the line y = x, and Spearman's ρ and the MAE in the legend's title."""
    plt = _pyplot()
    stats = rank_agreement(table[x], table[y])
    fig, ax = plt.subplots(figsize=(6.2, 5.6))
    for i, (name, part) in enumerate(table.groupby(group, sort=False)):
        both = np.isfinite(part[x].to_numpy(dtype=float)) & np.isfinite(part[y].to_numpy(dtype=float))
        ax.scatter(part[x][both], part[y][both], s=28, color=f"C{i}", label=f"{name} ({int(both.sum())})", alpha=0.85, edgecolor="k", linewidth=0.4)
    xs, ys = table[x].to_numpy(dtype=float), table[y].to_numpy(dtype=float)
    only = [f"{int((np.isfinite(ys) & ~np.isfinite(xs)).sum())} feasible in the estimate only",
            f"{int((np.isfinite(xs) & ~np.isfinite(ys)).sum())} in the DDP only", f"{int((~np.isfinite(xs) & ~np.isfinite(ys)).sum())} in neither"]
    both = np.r_[table[x].to_numpy(dtype=float), table[y].to_numpy(dtype=float)]
    both = both[np.isfinite(both)]
    if both.size:
        lo, hi = both.min() * 0.97, both.max() * 1.03
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="estimate = DDP")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
    ax.set_xlabel("DDP SOC-corrected fuel economy (mpg)")
    ax.set_ylabel("estimate SOC-corrected fuel economy (mpg)")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8, title=(f"n = {stats['n']}: Spearman {stats['spearman']:.3f}, MAE {stats['mae_pct']:.1f} %, "
                                                   f"bias {stats['bias_pct']:+.1f} %"), title_fontsize=8)
    ax.set_title((title or "fuel estimator against the DDP") + "\nnot shown: " + ", ".join(only), fontsize=9)
    ax.grid(alpha=0.3)
    out = _save(fig, Path(path))
    plt.close(fig)
    return out


def plot_estimate(result, powertrain, folder, prefix: str = "estimate_") -> list[Path]:
    """An estimate's per-step choices: speed, SOC, engine speed and mode over the cycle
    (``{prefix}trace.png``) and the engine points on the BSFC map (``{prefix}engine_map.png``)."""
    f = result.to_pandas()
    folder = Path(folder)
    if not len(f):
        return []
    plt = _pyplot()
    s = result.summary
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(f["time_s"], f["speed_mps"] / MPS_PER_MPH, "k-", lw=0.8)
    axes[0].set_ylabel("speed [mph]")  # as the DDP and simulation plots
    axes[1].plot(f["time_s"], f["soc"], "C0-", lw=0.9)
    axes[1].axhline(s["soc_start"], color="0.5", lw=0.6, ls="--")
    axes[1].set_ylabel("SOC")
    on = f["engine_on"].to_numpy(dtype=bool)
    axes[2].plot(f["time_s"][on], f["engine_speed_radps"][on] * RPM_PER_RADPS, ".", ms=2, color="C3", label="engine speed (on)", zorder=3)
    axes[2].set_ylabel("engine [rpm]")
    if f["mode"].nunique() > 1 or int(f["mode"].max()) > 1:
        twin = axes[2].twinx()
        twin.step(f["time_s"], f["mode"], "C2-", lw=0.6, where="post", alpha=0.6)
        axes[2].set_zorder(twin.get_zorder() + 1)  # the engine-speed dots over the mode line, not under it
        axes[2].patch.set_visible(False)
        twin.set_ylabel("mode", color="C2")
        twin.set_yticks([1, 2])
    axes[2].set_xlabel("time [s]")
    name = s["design"] + (f" / {s['mode2']}" if s["mode2"] else "")
    axes[0].set_title(f"estimate: {name} on {s['cycle']}, {s['soc_corrected_mpg']:.2f} mpg SOC-corrected, "
                      f"equivalence factor {s['equivalence_factor']:.3f}", fontsize=9)
    paths = [_save(fig, folder / f"{prefix}trace.png")]
    plt.close(fig)
    paths.append(plot_engine_map(powertrain.engine, f["engine_speed_radps"], f["engine_torque_nm"], on, folder / f"{prefix}engine_map.png",
                                 f"estimate: {name} on {s['cycle']}"))
    return paths
