"""Reports of a sweep (thesis section 5.2, Fig. 5.6, Appendix C) from its merged table.

* ``appendix_c.{csv,parquet}`` and ``appendix_c.md``: SOC-corrected mpg in Appendix C's layout,
  rows MG split x K2, columns K1, one block per design and cycle; N/A where infeasible.
* ``best.csv``: the best feasible point per design and cycle, with its ratings, ratios and the
  command that reruns it.
* ``infeasible.csv``: every point that is not feasible, with the first blocking step, its time,
  the binding limit (the DDP's diagnosis) or the error.
* ``contour_DESIGN_CYCLE.png``: one panel per MG split, SOC-corrected mpg over (K1, K2),
  infeasible points marked x (Fig. 5.6 style).
* ``sweep_report.md``: the above in one page.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from splitsearch.plotting import _pyplot
from splitsearch.study import report
from splitsearch.study.sweep_config import slug


_slug = slug  # the config refuses design names whose file names would clash

# the files :func:`write_reports` writes (besides the contour plots, CONTOUR_PREFIX*.png): a run
# folder reused by another sweep loses the ones this sweep does not write again
REPORT_FILES = ("appendix_c.csv", "appendix_c.parquet", "appendix_c.md", "best.csv", "infeasible.csv", "sweep_report.md")
CONTOUR_PREFIX = "contour_"


def is_report(name: str) -> bool:
    """A file name :func:`write_reports` may write (so one left by an earlier sweep is stale)."""
    return (name.startswith(CONTOUR_PREFIX) and name.endswith(".png")) or name in REPORT_FILES


def _cell(row) -> str:
    if row["status"] == "ok":
        return f"{row['soc_corrected_mpg']:.2f}"
    return {"infeasible": "N/A", "error": "error"}.get(row["status"], "—")


def appendix_c(table: pd.DataFrame) -> pd.DataFrame:
    """Appendix C's layout: one row per (design, cycle, MG split, K2), one column per K1 (mpg, NaN = N/A)."""
    if not len(table):
        return pd.DataFrame()
    index = ["design_name", "cycle", "mg1_kw", "mg2_kw", "k2"]
    k1s = list(dict.fromkeys(table["k1"]))
    rows = []
    for keys, group in table.groupby(index, sort=False):  # config order
        by_k1 = dict(zip(group["k1"], group["soc_corrected_mpg"]))
        rows.append({**dict(zip(index, keys)), **{f"K1={k:g}": by_k1.get(k, np.nan) for k in k1s}})
    return pd.DataFrame(rows)


def best_points(table: pd.DataFrame) -> pd.DataFrame:
    """The feasible point with the highest SOC-corrected mpg per design and cycle (first in config order on ties)."""
    ok = table[(table["status"] == "ok") & np.isfinite(table["soc_corrected_mpg"].astype(float))]  # NaN: no finite figure (e.g. no fuel)
    cols = ["design_name", "design", "mode2", "cycle", "mg1_kw", "mg2_kw", "k1", "k2", "soc_corrected_mpg", "fuel_economy_mpg",
            "engine_on_share", "battery_strings", "command"]
    if not len(ok):
        return pd.DataFrame(columns=cols)
    idx = ok.groupby(["design_name", "cycle"], sort=False)["soc_corrected_mpg"].idxmax()
    return ok.loc[idx, cols].reset_index(drop=True)


def infeasible_points(table: pd.DataFrame) -> pd.DataFrame:
    cols = ["design_name", "cycle", "mg1_kw", "mg2_kw", "k1", "k2", "status", "infeasible_step", "infeasible_time_s",
            "binding_constraint", "reason", "command"]
    return table.loc[table["status"] != "ok", cols].reset_index(drop=True)


def _blocks(table: pd.DataFrame):
    for (name, cycle), group in table.groupby(["design_name", "cycle"], sort=False):
        yield name, cycle, group


def markdown(table: pd.DataFrame, setup: list[str] | None = None) -> str:
    """The sweep report: ``setup`` (bullets of what was swept and how, :func:`splitsearch.study.sweep.sweep_setup`),
    the best point per design, the Appendix C tables and the infeasible points."""
    lines = ["# Sweep report", ""] + (["## Setup", "", *setup, ""] if setup else [])
    best = best_points(table)
    lines += ["## Best point per design (SOC-corrected mpg)", "", "| design | cycle | MG1 kW | MG2 kW | K1 | K2 | mpg |", "|---|---|---|---|---|---|---|"]
    for _, b in best.iterrows():
        lines.append(f"| {b['design_name']} | {b['cycle']} | {b['mg1_kw']:g} | {b['mg2_kw']:g} | {b['k1']:g} | {b['k2']:g} | {b['soc_corrected_mpg']:.2f} |")
    if not len(best):
        lines.append("| (no feasible point) | | | | | | |")
    lines.append("")
    ok = table[(table["status"] == "ok") & np.isfinite(table["interpolated_mpg"].astype(float))] if "interpolated_mpg" in table.columns else table.iloc[:0]
    if len(ok):
        gap = (ok["interpolated_mpg"] - ok["soc_corrected_mpg"]).abs()
        share = float((gap / ok["soc_corrected_mpg"]).max())
        lines += [f"The thesis's interpolation (`interpolated_mpg`, Figs. 5.3-5.4) differs from the SOC-corrected figure by at most "
                  f"{gap.max():.2f} mpg ({100 * share:.1f} %) over the {len(ok)} feasible points"
                  + ("; that much means the cycle is too short for the traces' SOC spread: prefer `soc_corrected_mpg`." if share > 0.05 else "."), ""]
    for name, cycle, group in _blocks(table):
        first = group.iloc[0]
        k1s = list(dict.fromkeys(group["k1"]))
        title = f"{first['design']}" + (f" / {first['mode2']}" if first["mode2"] else "")
        lines += [f"## {name} ({title}), {cycle}: SOC-corrected mpg (Appendix C layout)", "",
                  "| MG1/MG2 kW | K2 | " + " | ".join(f"K1={k:g}" for k in k1s) + " |",
                  "|---|---|" + "---|" * len(k1s)]
        for (mg1, mg2, k2), rows in group.groupby(["mg1_kw", "mg2_kw", "k2"], sort=False):
            by_k1 = {r["k1"]: _cell(r) for _, r in rows.iterrows()}
            lines.append(f"| {mg1:g}/{mg2:g} | {k2:g} | " + " | ".join(by_k1.get(k, "") for k in k1s) + " |")
        counts = group["status"].value_counts()
        lines += ["", f"{counts.get('ok', 0)} feasible, {counts.get('infeasible', 0)} infeasible (N/A), {counts.get('error', 0)} errors.", ""]
    bad = infeasible_points(table)
    if len(bad):
        lines += ["## Infeasible points: binding limit at the first blocking step", "",
                  "| design | cycle | binding limit | points | blocking steps (t in s) |", "|---|---|---|---|---|"]
        for (name, cycle, binding), rows in bad.groupby(["design_name", "cycle", "binding_constraint"], sort=False):
            times = sorted({int(t) for t in rows["infeasible_time_s"].dropna()})
            shown = ", ".join(str(t) for t in times[:8]) + (" ..." if len(times) > 8 else "")
            lines.append(f"| {name} | {cycle} | {binding or rows['reason'].iloc[0]} | {len(rows)} | {shown} |")
        lines.append("")
    lines += ["Rerun any point alone with the `command` column of sweep.csv.", ""]
    return "\n".join(lines)


MIN_SPAN_MPG = 0.1  # the contour plots' least colour-scale span
LEGEND_ENTRY_IN = 2.9  # width of one legend entry (inches, at font size 8): entries per legend row


def _decimals(span: float) -> int:
    """Decimals that tell apart about five ticks over ``span`` (mpg): 1 for 1-10 mpg, 2 for 0.1-1, ..."""
    return int(min(4, max(1, math.ceil(-math.log10(span / 5.0)) if span > 0 else 1)))


def _physics(rows: pd.DataFrame) -> pd.Series:
    """The infeasible points whose binding text names a limit and does not say "not physics" (red ×)."""
    binding = rows["binding_constraint"].fillna("").astype(str)
    return (rows["status"] == "infeasible") & (binding != "") & ~binding.str.contains("not physics")


def plot_contours(table: pd.DataFrame, run_dir: Path) -> list[Path]:
    """Fig. 5.6 style: per design and cycle one figure, one panel per MG split, mpg over (K1, K2)."""
    plt = _pyplot()
    out = []
    for name, cycle, group in _blocks(table):
        splits = list(dict.fromkeys(zip(group["mg1_kw"], group["mg2_kw"])))
        values = group.loc[group["status"] == "ok", "soc_corrected_mpg"]
        vmin, vmax = (float(values.min()), float(values.max())) if len(values) else (0.0, 1.0)
        if vmax - vmin < MIN_SPAN_MPG:  # a colour scale over less than this would show noise as contrast
            vmin, vmax = 0.5 * (vmin + vmax) - 0.5 * MIN_SPAN_MPG, 0.5 * (vmin + vmax) + 0.5 * MIN_SPAN_MPG
        fmt = f"%.{_decimals(vmax - vmin)}f"
        width_in = 3.6 * len(splits) + 1.2
        fig, axes = plt.subplots(1, len(splits), figsize=(width_in, 4.1), squeeze=False, constrained_layout=True)
        mappable = None
        feasible = group[group["status"] == "ok"]
        best = feasible.loc[feasible["soc_corrected_mpg"].idxmax()] if len(feasible) else None
        for ax, (mg1, mg2) in zip(axes[0], splits):
            rows = group[(group["mg1_kw"] == mg1) & (group["mg2_kw"] == mg2)]
            k1s, k2s = sorted(set(rows["k1"])), sorted(set(rows["k2"]))
            grid = np.full((len(k2s), len(k1s)), np.nan)
            for _, r in rows.iterrows():
                if r["status"] == "ok":
                    grid[k2s.index(r["k2"]), k1s.index(r["k1"])] = r["soc_corrected_mpg"]
            if len(k1s) >= 3 and len(k2s) >= 3 and np.isfinite(grid).sum() >= 4:  # smaller grids: the points alone (a 2 x 2 contour invents a field)
                mappable = ax.contourf(k1s, k2s, np.ma.masked_invalid(grid), levels=np.linspace(vmin, vmax, 12), cmap="viridis")
                lines = ax.contour(k1s, k2s, np.ma.masked_invalid(grid), levels=np.linspace(vmin, vmax, 12)[1:-1:2], colors="k", linewidths=0.5)
                ax.clabel(lines, fmt=fmt, fontsize=7)
            ok = rows[rows["status"] == "ok"]
            sc = ax.scatter(ok["k1"], ok["k2"], c=ok["soc_corrected_mpg"], vmin=vmin, vmax=vmax, cmap="viridis", edgecolors="k", s=22, zorder=3)
            mappable = mappable or sc
            bad = rows[rows["status"] != "ok"]
            physical = _physics(bad)
            ax.scatter(bad.loc[physical, "k1"], bad.loc[physical, "k2"], marker="x", color="red", s=50, zorder=4)
            effect = bad[(bad["status"] == "infeasible") & ~physical]
            ax.scatter(effect["k1"], effect["k2"], marker="o", facecolors="none", edgecolors="darkorange", linewidths=1.4, s=46, zorder=4)
            failed = bad[bad["status"] != "infeasible"]
            ax.scatter(failed["k1"], failed["k2"], marker="s", facecolors="none", edgecolors="k", s=46, zorder=4)
            if best is not None and best["mg1_kw"] == mg1 and best["mg2_kw"] == mg2:
                ax.scatter([best["k1"]], [best["k2"]], marker="*", s=260, color="white", edgecolors="k", linewidths=1.0, zorder=5)
                ax.annotate(f"{best['soc_corrected_mpg']:.2f}", (best["k1"], best["k2"]), textcoords="offset points", xytext=(7, 7),
                            fontsize=8, fontweight="bold", zorder=6)
            for axis, ks in ((ax.set_xlim, k1s), (ax.set_ylim, k2s)):
                pad = 0.06 * ((ks[-1] - ks[0]) or 1.0)
                axis(ks[0] - pad, ks[-1] + pad)
            ax.set_title(f"MG1 {mg1:g} kW, MG2 {mg2:g} kW", fontsize=9)
            ax.set_xlabel("K1 = R1/S1")
            ax.set_ylabel("K2 = R2/S2")
        from matplotlib.ticker import MaxNLocator

        fig.colorbar(mappable, ax=axes[0].tolist(), label="SOC-corrected fuel economy [mpg]", format=fmt, ticks=MaxNLocator(6))
        first = group.iloc[0]
        fig.suptitle(f"{name} ({first['design']}" + (f" / {first['mode2']}" if first["mode2"] else "") + f"), {cycle}: DDP fuel economy", fontsize=10)
        from matplotlib.lines import Line2D

        infeasible, physics = group["status"] == "infeasible", _physics(group)
        key = [Line2D([], [], marker="*", ls="", markersize=13, markerfacecolor="white", markeredgecolor="k", label="best point (mpg)")]
        if physics.any():
            key.append(Line2D([], [], marker="x", ls="", color="red", markersize=8, label="infeasible: physics (a limit binds)"))
        if (infeasible & ~physics).any():
            key.append(Line2D([], [], marker="o", ls="", markerfacecolor="none", markeredgecolor="darkorange", markersize=8,
                              label="infeasible: DP grid/path effect"))
        if (group["status"] == "error").any() or (group["status"] == "missing").any():
            key.append(Line2D([], [], marker="s", ls="", markerfacecolor="none", markeredgecolor="k", markersize=8, label="error / not computed"))
        fig.legend(handles=key, loc="outside lower center", ncol=max(1, min(len(key), int(width_in // LEGEND_ENTRY_IN))), fontsize=8, frameon=False)
        path = Path(run_dir) / f"{CONTOUR_PREFIX}{_slug(name)}_{_slug(cycle)}.png"
        tmp = path.with_name(f".{path.name}.tmp.png")
        fig.savefig(tmp, dpi=110)
        tmp.replace(path)
        plt.close(fig)
        out.append(path)
    return out


def write_reports(table: pd.DataFrame, run_dir: Path, plots: bool = True, setup: list[str] | None = None) -> list[Path]:
    """Write every report file of a sweep into ``run_dir`` (``setup``: see :func:`markdown`); return their paths."""
    run_dir = report.prepare_run_dir(run_dir)
    files = report.write_table(appendix_c(table), run_dir, "appendix_c")
    best, bad = best_points(table), infeasible_points(table)
    files.append(report.write_text(best.to_csv(index=False), run_dir / "best.csv"))
    files.append(report.write_text(bad.to_csv(index=False), run_dir / "infeasible.csv"))
    text = markdown(table, setup)
    files.append(report.write_text(text, run_dir / "sweep_report.md"))
    blocks = [line for line in text.splitlines()]
    start = next((i for i, line in enumerate(blocks) if "Appendix C layout" in line), None)
    files.append(report.write_text("\n".join(blocks[start:]) + "\n" if start is not None else "", run_dir / "appendix_c.md"))
    if plots and len(table):
        files += plot_contours(table, run_dir)
    return files
