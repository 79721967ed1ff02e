"""Tables and the one-page report of the three-PG search (:mod:`splitsearch.study.three_pg`): the
choice of the finalists by the estimator, the finalists table (estimator and DDP figures, the
relation to Table 3.1), the two-PG comparison, the funnel and ``report.md``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from splitsearch.design.catalog import relation
from splitsearch.design.codes import Design
from splitsearch.study import report
from splitsearch.study.plots import plot_design, plot_estimate_vs_ddp, plot_funnel, rank_agreement

CITY_SHARE = 0.55  # EPA combined: 55 % city (FTP75), 45 % highway (HWFET), weighted by fuel


def combined_mpg(city: float, highway: float) -> float:
    """EPA-weighted combined fuel economy, 55 % city and 45 % highway by fuel: 1 / (0.55/city + 0.45/hwy);
    NaN unless both are finite and > 0."""
    if not (math.isfinite(city) and math.isfinite(highway)) or city <= 0 or highway <= 0:
        return float("nan")
    return 1.0 / (CITY_SHARE / city + (1 - CITY_SHARE) / highway)


def _combined(values: list[float]) -> float:
    """The combined figure of a design's per-cycle mpg: EPA-weighted for two cycles, else the harmonic mean."""
    values = [float(v) for v in values]
    if len(values) == 2:
        return combined_mpg(*values)
    if not all(math.isfinite(v) and v > 0 for v in values):
        return float("nan")
    return len(values) / sum(1 / v for v in values)


def estimate_wide(est: pd.DataFrame, cycles: list[str]) -> pd.DataFrame:
    """One row per design (table order): its rating and the estimator's SOC-corrected mpg per cycle (NaN where infeasible), combined."""
    rows = []
    for design, part in est.groupby("design", sort=False):
        row = {"design_id": part["design_id"].iloc[0], "design": design, "mg_kw_used": float(part["mg_kw_used"].iloc[0])}
        by_cycle = {str(c).lower(): r for c, r in zip(part["cycle_name"], part.to_dict("records"))}
        for c in cycles:
            r = by_cycle.get(c.lower(), {})
            row[f"{c.lower()}_est_mpg"] = float(r["soc_corrected_mpg"]) if r.get("feasible") else float("nan")
        row["combined_est_mpg"] = _combined([row[f"{c.lower()}_est_mpg"] for c in cycles])
        rows.append(row)
    return pd.DataFrame(rows, columns=["design_id", "design", "mg_kw_used", *[f"{c.lower()}_est_mpg" for c in cycles], "combined_est_mpg"])


def choose_best(est: pd.DataFrame, cycles: list[str], n: int, vehicle_key=None) -> pd.DataFrame:
    """The best ``n`` designs by the estimator's combined mpg (ties by code, so the choice is
    deterministic), feasible on every cycle. With ``vehicle_key(design, mg_kw)`` (one vehicle, one
    key: :func:`splitsearch.study.three_pg_ddp.same_vehicle_key`) a design that is the same vehicle
    as one already chosen is passed over and named in that one's ``same_vehicle`` column."""
    wide = estimate_wide(est, cycles)
    wide = wide[np.isfinite(wide["combined_est_mpg"])]
    wide = wide.sort_values(["combined_est_mpg", "design"], ascending=[False, True], kind="mergesort")
    chosen, taken = [], {}
    for _, r in wide.iterrows():
        key = vehicle_key(r["design"], float(r["mg_kw_used"])) if vehicle_key is not None else r["design"]
        if key in taken:
            taken[key]["same_vehicle"] = ";".join(filter(None, [taken[key]["same_vehicle"], r["design"]]))
            continue
        if len(chosen) == n:
            break
        chosen.append({**r.to_dict(), "same_vehicle": ""})
        taken[key] = chosen[-1]
    out = pd.DataFrame(chosen, columns=[*wide.columns, "same_vehicle"])
    out.insert(0, "estimate_rank", np.arange(1, len(out) + 1))
    return out.reset_index(drop=True)


def _ddp_cells(points: pd.DataFrame, design: str, mode2: str, cycles: list[str], prefix: str = "") -> dict:
    row, solve = {}, 0.0
    for c in cycles:
        hit = points[(points["design"] == design) & (points["mode2"] == (mode2 or "")) & (points["cycle_name"].str.lower() == c.lower())]
        p = hit.iloc[0] if len(hit) else None
        key = c.lower()
        ok = p is not None and bool(p["feasible"])
        row[f"{prefix}{key}_mpg"] = float(p["soc_corrected_mpg"]) if ok else float("nan")
        row[f"{prefix}{key}_feasible"] = ok
        row[f"{prefix}{key}_engine_on_share"] = float(p["engine_on_share"]) if ok else float("nan")
        row[f"{prefix}{key}_reason"] = "" if ok else (str(p["reason"]) if p is not None else "not computed")
        solve += float(p["solve_s"]) if p is not None and np.isfinite(p["solve_s"]) else 0.0
    row[f"{prefix}combined_mpg"] = _combined([row[f"{prefix}{c.lower()}_mpg"] for c in cycles])
    row[f"{prefix}solve_s"] = round(solve, 1)
    return row


def finalists_table(best: pd.DataFrame, points: pd.DataFrame, cycles: list[str], drive: pd.DataFrame) -> pd.DataFrame:
    """The finalists in estimator order: drivability's sizing, the relation to Table 3.1, estimator and DDP figures."""
    drv = drive.set_index("design")
    rows = []
    for _, b in best.iterrows():
        d = drv.loc[b["design"]]
        row = {"estimate_rank": int(b["estimate_rank"]), "design_id": b["design_id"], "design": b["design"],
               "published": relation(b["design"]), "same_vehicle": b["same_vehicle"], "launch_mp": d.get("launch_mp", ""),
               "required_mg_kw": float(d["required_mg_kw"]), "mg_kw_used": float(b["mg_kw_used"]),
               "required_binding": d["required_binding"], "passes_launch_at_screening_rating": bool(d["passed"])}
        row.update({f"{c.lower()}_est_mpg": float(b[f"{c.lower()}_est_mpg"]) for c in cycles})
        row["combined_est_mpg"] = float(b["combined_est_mpg"])
        row.update(_ddp_cells(points, b["design"], "", cycles))
        rows.append(row)
    frame = pd.DataFrame(rows)
    if len(frame):
        frame["ddp_rank"] = frame["combined_mpg"].rank(ascending=False, method="min").astype("Int64")
    return frame


def compare_table(requests, points: pd.DataFrame, winner: pd.Series, cycles: list[str], estimates: dict, launch: dict) -> pd.DataFrame:
    """The two-PG designs at the best three-PG finalist's rating beside it: estimator and DDP figures
    and whether each passes the launch at that rating."""
    rows = [{"name": "best three-PG", "design": winner["design"], "mode2": "", "published": winner["published"], "mg_kw": winner["mg_kw_used"],
             "passes_launch": True, **{f"{c.lower()}_est_mpg": winner[f"{c.lower()}_est_mpg"] for c in cycles},
             **{k: winner[k] for k in winner.index if k.endswith(("_mpg", "_feasible")) and not k.endswith("est_mpg")}}]
    for r in requests:
        row = {"name": r.name, "design": Design.parse(r.design).code, "mode2": Design.parse(r.mode2).code if r.mode2 else "",
               "published": relation(r.design), "mg_kw": r.mg_kw, "passes_launch": launch[r.name]}
        row.update({f"{c.lower()}_est_mpg": estimates[r.name].get(c.lower(), float("nan")) for c in cycles})
        row.update({k: v for k, v in _ddp_cells(points, row["design"], row["mode2"], cycles).items()
                    if k.endswith(("_mpg", "_feasible"))})
        rows.append(row)
    return pd.DataFrame(rows)


def funnel_rows(summary: dict, n_best: int) -> list[dict]:
    """Designs in and out of every step of the search, from summary.json."""
    e = summary.get("enumerate", {})
    rows = [{"stage": "enumerate", "in": e.get("designs", 0), "passed": e.get("designs", 0)},
            {"stage": "two-DOF (rank)", "in": e.get("designs", 0), "passed": e.get("two_dof", 0)},
            {"stage": "power split (rank)", "in": e.get("two_dof", 0), "passed": e.get("power_split", 0)}]
    if "mechanical-point" in summary:
        rows.append({"stage": "mechanical-point", "in": summary["mechanical-point"]["in"], "passed": summary["mechanical-point"]["passed"]})
    d = summary.get("drivability", {})
    rows.append({"stage": "drivability: sized", "in": d.get("in", 0), "passed": d.get("sized", 0)})
    rows.append({"stage": "estimate: every cycle", "in": summary.get("estimate", {}).get("in", 0), "passed": summary.get("estimate", {}).get("passed", 0)})
    rows.append({"stage": "DDP (best by estimate)", "in": summary.get("estimate", {}).get("passed", 0), "passed": n_best})
    return rows


def _num(x, digits: int = 1) -> str:
    x = float(x)
    return "" if not np.isfinite(x) else f"{x:.{digits}f}"


def scatter_table(frame: pd.DataFrame, cycles: list[str]) -> pd.DataFrame:
    rows = [{"design": r["design"], "group": c, "ddp_mpg": r[f"{c.lower()}_mpg"], "estimate_mpg": r[f"{c.lower()}_est_mpg"]}
            for _, r in frame.iterrows() for c in cycles]
    return pd.DataFrame(rows, columns=["design", "group", "ddp_mpg", "estimate_mpg"])


def write_report(run: Path, cfg, criteria, frame: pd.DataFrame, compare: pd.DataFrame | None, funnel: list[dict], times: dict) -> Path:
    """``report.md``: the search in one page (settings, funnel, stage times, finalists, scatter, the two-PG comparison)."""
    run = Path(run)
    cycles = list(cfg.ddp.cycles)
    plot_funnel(funnel, run / "funnel.png", f"three PGs, K = {criteria.ratios_for(3)}, {criteria.drivability.power_kw:g} kW launch")
    lines = ["# Three-PG search: the HMMWV of Table 4.1" if "HMMWV" in str(cfg.ddp.vehicle).upper() else "# Three-PG search", ""]
    lines += [f"Every three-PG design of permanent connections (issue 16), screened by chapter 4's filters (stages: "
              f"{' -> '.join(cfg.search.stages)}), sized by the launch, estimated on {', '.join(cycles)} at its own rating, and the best "
              f"{cfg.estimate.best} by the estimator benchmarked by the DDP (section 5.1).", ""]
    lines += [f"- criteria: {cfg.search.criteria} (K = {criteria.ratios_for(3)}; launch {criteria.drivability.power_kw:g} kW to "
              f"{criteria.drivability.final_speed_mph:g} mph in {criteria.drivability.duration_s:g} s; MP launch range "
              f"{criteria.mechanical_point.launch.low:g}-{criteria.mechanical_point.launch.high:g}; sizing MG1 = MG2 up to {criteria.sizing.cap_kw:g} kW)",
              f"- DDP: {cfg.ddp.vehicle}, {cfg.ddp.charge} charge sustaining, rating rounded up to {cfg.ddp.rating_step_kw:g} kW"
              + (f", first {cfg.ddp.end_s:g} s" if cfg.ddp.end_s else "") + (f", grid steps {cfg.ddp.grid_steps}" if cfg.ddp.grid_steps else ""),
              "- combined mpg: EPA weighting, 55 % FTP75 and 45 % HWFET by fuel", ""]
    lines += ["## Funnel", "", "![funnel](funnel.png)", "", "| step | in | passed |", "|---|---:|---:|"]
    lines += [f"| {r['stage']} | {r['in']} | {r['passed']} |" for r in funnel]
    lines += ["", "## Stage times", "", "| stage | seconds | |", "|---|---:|---|"]
    lines += [f"| {k} | {v['seconds']:.1f} | " + (f"reused (computed in {v['computed_s']} s)" if v.get("computed_s") else "reused" if v.get("reused") else "")
              + " |" for k, v in times.items()]
    lines += ["", "## Finalists", ""]
    if not len(frame):
        lines += ["No design reached the DDP."]
    else:
        heads = ["#", "design", "published (Table 3.1)", "MP", "required kW", "used kW"] + [f"{c} est" for c in cycles] + ["comb. est"]
        heads += [f"{c} DDP" for c in cycles] + ["comb. DDP", "DDP rank"]
        lines += ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
        for _, r in frame.iterrows():
            cells = [r["estimate_rank"], f"`{r['design']}`", r["published"] or "",
                     r["launch_mp"], _num(r["required_mg_kw"], 0), _num(r["mg_kw_used"], 0)]
            cells += [_num(r[f"{c.lower()}_est_mpg"], 2) for c in cycles] + [_num(r["combined_est_mpg"], 2)]
            cells += [_num(r[f"{c.lower()}_mpg"], 2) if r[f"{c.lower()}_feasible"] else "cannot follow" for c in cycles]
            cells += [_num(r["combined_mpg"], 2), "" if pd.isna(r["ddp_rank"]) else int(r["ddp_rank"])]
            lines.append("| " + " | ".join(str(c) for c in cells) + " |")
        lines += ["", "mpg: SOC-corrected, at the used rating (MG1 = MG2, torque-scaled; battery by the sizing rule). "
                  "Designs that are the same vehicle as a finalist (mode matrices equal after relabelling the identical MGs or "
                  "reversing one; `same_vehicle` in finalists.csv) are not run again" + (":" if frame["same_vehicle"].astype(bool).any() else " (none here)."), ""]
        lines += [f"- #{r['estimate_rank']}: " + ", ".join(f"`{c}`" for c in r["same_vehicle"].split(";")) for _, r in frame.iterrows() if r["same_vehicle"]]
        lines += [""]
        scatter = scatter_table(frame, cycles)
        plot_estimate_vs_ddp(scatter, run / "estimate_vs_ddp.png", title="three-PG finalists: estimator against the DDP")
        stats = rank_agreement(scatter["ddp_mpg"], scatter["estimate_mpg"])
        per = {c: rank_agreement(scatter.loc[scatter["group"] == c, "ddp_mpg"], scatter.loc[scatter["group"] == c, "estimate_mpg"]) for c in cycles}
        lines += ["## Estimator against the DDP", "", "![estimate vs DDP](estimate_vs_ddp.png)", ""]
        rho = lambda st: f"Spearman {st['spearman']:.3f}" if st["n"] >= 3 else f"Spearman: too few points (n = {st['n']})"  # noqa: E731
        lines += [f"All {stats['n']} points: {rho(stats)}, MAE {stats['mae_pct']:.1f} %, bias {stats['bias_pct']:+.1f} %. "
                  + "; ".join(f"{c}: {rho(p)}, MAE {p['mae_pct']:.1f} %" for c, p in per.items()) + ".", ""]
        for _, r in frame.head(3).iterrows():
            folder = report.prepare_run_dir(run / "finalists" / str(r["design_id"]))
            lever = plot_design(Design.parse(r["design"]), criteria.ratios_for(3), folder / "lever.png")
            lines += [f"### #{r['estimate_rank']} `{r['design']}`" + (f" — {r['published']}" if r["published"] else ""), "",
                      f"![lever diagram]({lever.relative_to(run)})", ""]
    lines += _compare_lines(compare, cycles)
    path = run / "report.md"
    report.write_text("\n".join(lines) + "\n", path)
    return path


def _compare_lines(compare: pd.DataFrame | None, cycles: list[str]) -> list[str]:
    if compare is None or not len(compare):
        return []
    rating = float(compare["mg_kw"].iloc[0])
    lines = ["## Against the best two-PG designs at the same machines", "",
             f"The two-PG main job's finalists (its MG-relabelled twins left out: the same vehicles) re-run at the best three-PG "
             f"finalist's rating, {rating:g} kW for MG1 and MG2 (battery by the same rule): the same machines, battery and mass, so "
             "the difference is the gear train alone. (The reverse, the three-PG design at the two-PG ratings, would compare a "
             "three-PG design at a rating it was not sized for.)", ""]
    heads = ["", "design", "launch at this rating"] + [f"{c} est" for c in cycles] + [f"{c} DDP" for c in cycles] + ["comb. DDP"]
    lines += ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for _, r in compare.iterrows():
        code = f"`{r['design']}`" + (f" / `{r['mode2']}`" if r["mode2"] else "")
        cells = [r["name"], code, "passes" if r["passes_launch"] else "fails"]
        cells += [_num(r[f"{c.lower()}_est_mpg"], 2) for c in cycles]
        cells += [_num(r[f"{c.lower()}_mpg"], 2) if r[f"{c.lower()}_feasible"] else "cannot follow" for c in cycles]
        cells += [_num(r["combined_mpg"], 2)]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return lines + [""]
