"""Table 6.1: rule-based, SDP and ECMS in the forward simulation against the DDP benchmark (section 6.4).

For one vehicle (and design) and several cycles, :func:`compare_run` solves the SDP policy once
(saved to ``RUN/sdp_policy.npz``), builds the ECMS map once (optionally tuning its equivalence
factor on one cycle by bisection), simulates the three causal controllers at the vehicle's
simulation step, and solves the DDP (1 s steps, the ``[ddp]`` grids, terminal penalty of
Eq. 5.11 towards the initial SOC). Every row is SOC-corrected by the *same* energy-equivalent
rule (:mod:`splitsearch.sim.soc_correction`), applied to the simulation's energies and to the DDP
trajectory's.

Writes ``compare.csv``/``.parquet``, ``compare.md`` (Table 6.1 style), ``compare.json``,
``compare_mpg.png`` (bar chart) and ``compare_engine_power.png`` (Fig. 6.13 style).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

import splitsearch.sim.ecms as ecms
import splitsearch.sim.sdp as sdp
import splitsearch.sim.soc_correction as soc_correction
from splitsearch.dp import solve as ddp_solve
from splitsearch.errors import ConfigError
from splitsearch.plotting import _pyplot, _save
from splitsearch.powertrain import cycles
from splitsearch.sim import RuleBasedController, simulate
from splitsearch.study import report
from splitsearch.study.jobs import DDPJob
from splitsearch.study.pipeline import _ddp_setup, load_cycle, _soc_target
from splitsearch.units import MPS_PER_MPH, fuel_economy_mpg

CONTROLLERS = ("rule-based", "sdp", "ecms", "ddp")
LABELS = {"rule-based": "rule-based", "sdp": "SDP", "ecms": "ECMS", "ddp": "DDP benchmark"}
COLUMNS = ("controller", "cycle", "fuel_g", "mpg", "soc_start", "soc_end", "soc_corrected_mpg", "follows_cycle", "solve_s")
LAUNCH_S = 200.0  # the Fig. 6.13-style plot shows the first seconds of the cycle (a vehicle launch)


def ddp_soc_corrected_fuel_g(powertrain, frame: pd.DataFrame, dt_s: float = 1.0) -> tuple[float, dict]:
    """The energy-equivalent correction of :mod:`splitsearch.sim.soc_correction` on a DDP trajectory:
    battery chemical energy from its SOC path (Coulomb count at the mid-step open-circuit voltage),
    engine and generating-path efficiencies from its torques and mid-step speeds."""
    pt = powertrain
    soc0, soc1 = frame["soc"].to_numpy(), frame["soc_next"].to_numpy()
    chem = float(np.sum(pt.battery.voc(0.5 * (soc0 + soc1)) * (soc0 - soc1) * pt.battery.capacity_c))
    fuel = float(frame["fuel_g"].sum())
    shaft = float(np.sum(frame["engine_torque_nm"] * frame["engine_speed_mid_radps"]) * dt_s)
    elec_out = mech_in = 0.0
    for machine, t_col, w_col in ((pt.mg1, "mg1_torque_nm", "mg1_speed_mid_radps"), (pt.mg2, "mg2_torque_nm", "mg2_speed_mid_radps")):
        t, w = frame[t_col].to_numpy(), frame[w_col].to_numpy()
        p = np.asarray(machine.electrical_power(w, t))
        gen = p < 0
        elec_out += float(-p[gen].sum() * dt_s)
        mech_in += float(-(t * w)[gen].sum() * dt_s)
    corrected, eta_e, eta_g = soc_correction.corrected_fuel_g(fuel, chem, shaft, fuel * pt.engine.fuel_lhv_j_per_g, elec_out, mech_in,
                                                               pt.engine.fuel_lhv_j_per_g)
    return corrected, {"battery_chemical_mj": chem / 1e6, "engine_efficiency": eta_e, "generating_efficiency": eta_g,
                       "soc_correction": soc_correction.describe(chem, eta_e, eta_g)}


def _mpg(powertrain, distance_m: float, fuel_g: float) -> float:
    return fuel_economy_mpg(distance_m, fuel_g, powertrain.engine.fuel_density_g_per_l)


def compare_run(
    vehicle: Path,
    cycle_names: list[str],
    run_dir: Path,
    design: str | None = None,
    mode2: str | None = None,
    tune_equivalence: str | None = None,
    mg1_control: str | None = None,
    step_s: float | None = None,
    end_s: float | None = None,
    plots: bool = True,
    progress=None,
) -> dict:
    """Run the four controllers on every cycle (module docstring); validates before writing."""
    if not cycle_names:
        raise ConfigError("--cycles: give at least one cycle, e.g. FTP75,HWFET")
    cycles.check_distinct(cycle_names)
    if step_s is not None and not 0 < step_s <= 1:
        raise ConfigError(f"--step {step_s}: must be in (0, 1] s")
    powertrain, config, section, grids = _ddp_setup(DDPJob(vehicle, cycle_names[0] if cycle_names else "", run_dir, design, mode2, mg1_control=mg1_control))
    traces = [load_cycle(name, end_s) for name in cycle_names]
    tune_trace = load_cycle(tune_equivalence, end_s) if tune_equivalence else None
    soc_target = _soc_target(None, section, config, grids)
    sdp.check_size(powertrain)
    run_dir = report.prepare_run_dir(run_dir)
    total = 2 + 4 * len(traces)
    done = [0]

    def tick():
        done[0] += 1
        if progress:
            progress(done[0] / total)

    def part(fraction):  # within the current part: the SDP's policy iterations, ECMS's tuning simulations
        if progress:
            progress((done[0] + min(fraction, 1.0)) / total)

    # offline parts, once per vehicle
    start = time.perf_counter()
    policy, sdp_record = sdp.solve(powertrain, part)
    sdp_s = time.perf_counter() - start
    policy.save(run_dir / "sdp_policy.npz", sdp.policy_meta(powertrain, sdp_record))
    tick()
    start = time.perf_counter()
    tables = ecms.build_tables(powertrain)
    factor = config.ecms.equivalence_factor
    tuning = None
    if tune_trace is not None:
        tuning = ecms.tune_equivalence(powertrain, tune_trace, step_s, tables, part)
        factor = tuning.factor
    ecms_s = time.perf_counter() - start
    tick()

    rows, details, frames = [], [], {}
    makers = {"rule-based": lambda: RuleBasedController(powertrain),
              "sdp": lambda: sdp.SDPController(powertrain, policy, sdp_record),
              "ecms": lambda: ecms.ECMSController(powertrain, factor, tables)}
    offline = {"rule-based": 0.0, "sdp": sdp_s, "ecms": ecms_s}
    for trace in traces:
        for name in ("rule-based", "sdp", "ecms"):
            row, detail, frame = _simulated_row(powertrain, trace, name, makers[name](), offline[name], step_s)
            rows.append(row)
            details.append(detail)
            frames[(name, trace.name)] = frame
            tick()
        row, detail, frame = _ddp_row(powertrain, trace, grids, soc_target, section.soc_weight, part)
        rows.append(row)
        details.append(detail)
        if frame is not None:
            frames[("ddp", trace.name)] = frame
        tick()

    table = pd.DataFrame(rows)
    table = table[[*COLUMNS, *[c for c in table.columns if c not in COLUMNS]]]
    report.write_table(table, run_dir, "compare")
    markdown = to_markdown(table, powertrain)
    report.write_text(markdown, run_dir / "compare.md")
    summary = {
        "vehicle": powertrain.vehicle.name, "design": powertrain.design.code, "mode2": powertrain.mode2.code if powertrain.mode2 else None,
        "vehicle_file": str(vehicle), "cycles": [t.name for t in traces],
        "soc_correction": "energy-equivalent (splitsearch.sim.soc_correction): fuel + E_batt / (eta_engine * eta_gen * LHV), "
                          "each run's own mean efficiencies; the same rule for the simulations and the DDP trajectory",
        "sdp": sdp_record, "sdp_solve_s": round(sdp_s, 2),
        "ecms": {"equivalence_factor": factor, "fuel_factor_g_per_kwh": tables.fuel_factor_g_per_j * 3.6e6,
                 "transmission_efficiency": tables.transmission_efficiency, "map_s": round(tables.build_s, 3),
                 "offline_s": round(ecms_s, 2),
                 "tuning": None if tuning is None else {"cycle": tune_equivalence, "factor": tuning.factor, "soc_change": tuning.soc_change,
                                                         "iterations": tuning.iterations, "converged": tuning.converged,
                                                         "seconds": round(tuning.seconds, 1)}},
        "ddp": {"soc_target": soc_target, "grid": grids.mg1_control},
        "rows": details,
        "table": table.to_dict(orient="records"),
    }
    report.write_json(summary, run_dir, "compare")
    if plots:
        summary["plots"] = [str(p) for p in plot_compare(table, frames, traces[0].name, run_dir, powertrain)]
    return summary


def _simulated_row(powertrain, trace, name: str, controller, offline_s: float, step_s) -> tuple[dict, dict, pd.DataFrame]:
    """One causal controller in the forward simulation: its table row, details and engine-power series."""
    start = time.perf_counter()
    result = simulate(powertrain, trace, controller, step_s)
    sim_s = time.perf_counter() - start
    s = result.summary
    row = {"controller": name, "cycle": trace.name, "fuel_g": s["fuel_g"], "mpg": s["fuel_economy_mpg"],
           "soc_start": s["soc_start"], "soc_end": s["soc_end"], "soc_corrected_mpg": s["soc_corrected_mpg"],
           "follows_cycle": bool(s["follows_cycle_within_2mph"]), "solve_s": round(offline_s, 2),
           "simulate_s": round(sim_s, 2), "energy_balanced": bool(result.audit["balanced"]),
           "engine_on_fraction": s["engine_on_fraction"]}
    detail = {"controller": name, "cycle": trace.name, "verdict": s["verdict"], "soc_correction": s["soc_correction"],
              "energy_imbalance_relative": result.audit["imbalance_relative"], "distance_km": s["distance_km"]}
    f = result.frame
    frame = pd.DataFrame({"time_s": f["time_s"], "engine_power_w": f["engine_torque_nm"] * f["engine_speed_radps"] * f["engine_on"],
                          "speed_mps": f["speed_mps"]})
    return row, detail, frame


def _ddp_row(powertrain, trace, grids, soc_target: float, weight: float, progress=None) -> tuple[dict, dict, pd.DataFrame | None]:
    """The DDP benchmark on one cycle (terminal penalty of Eq. 5.11), SOC-corrected by the same rule."""
    start = time.perf_counter()
    bench = ddp_solve(powertrain, trace, grids, "penalty", soc_target, weight=weight, progress=progress)
    ddp_s = time.perf_counter() - start
    b = bench.summary
    traj = bench.trajectory.frame
    row = {"controller": "ddp", "cycle": trace.name, "fuel_g": b["fuel_g"], "mpg": b["fuel_economy_mpg"],
           "soc_start": b["soc_start"], "soc_end": b["soc_end"], "soc_corrected_mpg": float("nan"),
           "follows_cycle": bool(b["feasible"]), "solve_s": round(ddp_s, 2), "simulate_s": 0.0,
           "energy_balanced": bool(b["audit"].get("balanced", False)) if b["audit"] else False,
           "engine_on_fraction": float(traj["engine_on"].mean()) if len(traj) else float("nan")}
    detail = {"controller": "ddp", "cycle": trace.name, "verdict": "feasible" if b["feasible"] else f"infeasible: {b['infeasibility']}",
              "grid": b["grid"], "ddp_own_charge_method": "penalty (Eq. 5.11)"}
    frame = None
    if b["feasible"] and len(traj):
        corrected, info = ddp_soc_corrected_fuel_g(powertrain, traj)
        distance = float(np.trapezoid(trace.speed_at(trace.time_s[0] + np.arange(len(traj) + 1) * 1.0), dx=1.0))
        row["soc_corrected_mpg"] = _mpg(powertrain, distance, corrected)
        detail.update(info)
        frame = pd.DataFrame({"time_s": traj["time_s"], "engine_power_w": traj["engine_torque_nm"] * traj["engine_speed_mid_radps"],
                              "speed_mps": traj["speed_mps"]})
    return row, detail, frame


def to_markdown(table: pd.DataFrame, powertrain) -> str:
    """Table 6.1 layout: vehicle × cycle rows, controllers as columns (SOC-corrected mpg), then the details."""
    name = powertrain.vehicle.name + f" ({powertrain.design.code}" + (f" / {powertrain.mode2.code}" if powertrain.mode2 else "") + ")"
    present = [c for c in CONTROLLERS if c in set(table["controller"])]
    lines = ["| vehicle | cycle | " + " | ".join(LABELS[c] for c in present) + " |",
             "|---|---|" + "---:|" * len(present)]
    for cycle, group in table.groupby("cycle", sort=False):
        cells = []
        for c in present:
            r = group[group["controller"] == c]
            if not len(r):
                cells.append("")
                continue
            r = r.iloc[0]
            mark = "" if r["follows_cycle"] else " (off cycle)"
            cells.append(f"{r['soc_corrected_mpg']:.1f}{mark}")
        lines.append(f"| {name} | {cycle} | " + " | ".join(cells) + " |")
    lines += ["", "SOC-corrected fuel economy in mpg (one energy-equivalent correction for all columns, splitsearch.sim.soc_correction).",
              "", "| controller | cycle | fuel g | mpg | SOC start | SOC end | SOC-corrected mpg | follows | offline/solve s | simulate s |",
              "|---|---|---:|---:|---:|---:|---:|---|---:|---:|"]
    for _, r in table.iterrows():
        lines.append(f"| {r['controller']} | {r['cycle']} | {r['fuel_g']:.1f} | {r['mpg']:.2f} | {r['soc_start']:.3f} | {r['soc_end']:.3f} | "
                     f"{r['soc_corrected_mpg']:.2f} | {'yes' if r['follows_cycle'] else 'no'} | {r['solve_s']:.1f} | {r['simulate_s']:.1f} |")
    return "\n".join(lines) + "\n"


def plot_compare(table: pd.DataFrame, frames: dict, cycle: str, folder: Path, powertrain) -> list[Path]:
    """compare_mpg.png (SOC-corrected mpg per cycle and controller) and compare_engine_power.png
    (engine power of the rule-based controller, SDP, ECMS and DDP over the first ``LAUNCH_S`` seconds of ``cycle``, Fig. 6.13)."""
    plt = _pyplot()
    out = []
    cycles_ = list(dict.fromkeys(table["cycle"]))
    present = [c for c in CONTROLLERS if c in set(table["controller"])]
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / len(present)
    for k, c in enumerate(present):
        values = [float(table[(table["controller"] == c) & (table["cycle"] == cy)]["soc_corrected_mpg"].iloc[0]) for cy in cycles_]
        bars = ax.bar(np.arange(len(cycles_)) + (k - (len(present) - 1) / 2) * width, values, width, label=LABELS[c])
        ax.bar_label(bars, fmt="%.1f", fontsize=7)
    ax.set_xticks(np.arange(len(cycles_)), cycles_)
    ax.set_ylabel("SOC-corrected fuel economy [mpg]")
    ax.set_title(f"{powertrain.vehicle.name}: controllers against the DDP benchmark", fontsize=9)
    ax.set_ylim(0, ax.get_ylim()[1] * 1.08)  # room for the bar labels
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)  # beside the bars, never over them
    out.append(_save(fig, Path(folder) / "compare_mpg.png"))
    plt.close(fig)
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for c, style in (("ddp", dict(color="k", lw=1.5)), ("rule-based", dict(color="0.55", lw=1, ls="--")), ("sdp", dict(color="C0", lw=1)),
                     ("ecms", dict(color="C3", lw=1, alpha=0.8))):
        f = frames.get((c, cycle))
        if f is None:
            continue
        f = f[f["time_s"] <= f["time_s"].iloc[0] + LAUNCH_S]
        ax.plot(f["time_s"], f["engine_power_w"] / 1e3, label=LABELS[c], **style)
    ax.set_ylabel("engine power [kW]")
    ax.legend(fontsize=8)
    ax.set_title(f"engine power over the first {LAUNCH_S:.0f} s of {cycle} (Fig. 6.13 style)", fontsize=9)
    f = frames.get(("sdp", cycle))
    if f is not None:
        f = f[f["time_s"] <= f["time_s"].iloc[0] + LAUNCH_S]
        ax2.plot(f["time_s"], f["speed_mps"] / MPS_PER_MPH, color="0.4")
    ax2.set_ylabel("speed [mph]")
    ax2.set_xlabel("time [s]")
    out.append(_save(fig, Path(folder) / "compare_engine_power.png"))
    plt.close(fig)
    return out
