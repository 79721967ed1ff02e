"""The ``splitsearch`` command line: a thin layer over :mod:`splitsearch.study.pipeline`.

Only this module prints and sets exit codes: 0 on success, 2 on bad input (one line on stderr,
no traceback), 1 on an unexpected internal error.
"""

from __future__ import annotations

import contextlib
from dataclasses import replace
import json
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from splitsearch import __version__
from splitsearch.design.codes import Design
from splitsearch.design.clutch import Topology
from splitsearch.errors import ConfigError, SplitsearchError
from splitsearch.screen.registry import PREVIOUS, STAGE_NAMES, STEPS
from splitsearch.powertrain.vehicle import load_vehicle_config
from splitsearch.study.jobs import DDPJob, SimulationJob
from splitsearch.study.pipeline import ddp_run, ddp_screen_run, describe_design, enumerate_run, screen_run, simulate_run
from splitsearch.study.plots import plot_design, plot_funnel
from splitsearch.study.clutches import clutches_run, describe_modes, load_topology
from splitsearch.study.compare import compare_run
from splitsearch.study.main_job import main_run
from splitsearch.study.report import prepare_run_dir, read_summary
from splitsearch.study.sweep import apply_overrides, run_sweep
from splitsearch.study.sweep_report import best_points

DEFAULT_RUN = Path("results/default")
DEFAULT_CONFIG = Path("configs/default.toml")

app = typer.Typer(
    name="splitsearch",
    help=(
        "Search the design space of planetary-gear power-split hybrid powertrains "
        "(after J. Liu, 2007): enumerate every two-PG design, screen it in stages, inspect one design."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


# choices from the stage registry (splitsearch.screen.registry); "clutches" (the clutch-placement
# search, issue 15) runs on its own, it is not part of "all"
Stage = Enum("Stage", {name.replace("-", "_"): name for name in (*STAGE_NAMES, "all", "clutches")}, type=str)
FromStep = Enum("FromStep", {name.replace("-", "_"): name for name in STEPS[:-1]}, type=str)


RunOption = Annotated[
    Path,
    typer.Option("--run", help="Run folder: tables, summary.json and plots go here.", show_default=True),
]
VehicleOption = Annotated[Path, typer.Option("--vehicle", help="Vehicle config (TOML), e.g. configs/prius_ths.toml; its \\[ddp] section holds the DP grids.")]
CycleOption = Annotated[str, typer.Option("--cycle", help="Shipped cycle name (FTP75, UDDS, HWFET, US06, ...) or a CSV time_s,speed_mps.")]
DesignOption = Annotated[Optional[str], typer.Option("--design", help="Design code; default: the vehicle file's \\[design] code.")]
EndOption = Annotated[Optional[float], typer.Option("--end", help="Stop the cycle at this time in s (e.g. the first 125 s).")]
NoPlotsOption = Annotated[bool, typer.Option("--no-plots", help="Skip the PNG plots.")]
K1Option = Annotated[Optional[float], typer.Option("--k1", help="Override PG1's ratio K = R/S (Eq. 5.13; > 1).")]
K2Option = Annotated[Optional[float], typer.Option("--k2", help="Override PG2's ratio K = R/S (> 1).")]
Mg1KwOption = Annotated[Optional[float], typer.Option("--mg1-kw", help="Override MG1's rated power in kW (the map is torque-scaled).")]
Mg2KwOption = Annotated[Optional[float], typer.Option("--mg2-kw", help="Override MG2's rated power in kW.")]
BatteryRuleOption = Annotated[str, typer.Option("--battery-rule", help=(
    "With --mg1-kw/--mg2-kw: carry-mg-power (fewest parallel strings whose charge and discharge limits carry MG1 + MG2 "
    "rated power over the SOC window; pack mass counted) or fixed (the vehicle file's pack)."))]
JobsOption = Annotated[
    int,
    typer.Option("--jobs", "-j", min=-1, help="Parallel workers (1: sequential, -1: all cores). Results do not depend on it."),
]


def _version(value: bool):
    if value:
        typer.echo(f"splitsearch {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        Optional[bool], typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = None,
):
    """splitsearch: power-split powertrain design-space search."""


@app.command("enumerate")
def enumerate_cli(
    pgs: Annotated[int, typer.Option("--pgs", help="Number of planetary gears (only 2 for now).")] = 2,
    run: RunOption = DEFAULT_RUN,
):
    """Enumerate every design with PGS planetary gears (thesis section 4.1).

    Writes RUN/enumerate.parquet and RUN/enumerate.csv (design_id, design code, kind, mirror code,
    D matrix) and the count per class, reconciled with the thesis's 1152, in RUN/summary.json.
    """

    table, summary = enumerate_run(run, pgs)
    for kind, count in summary["found"].items():
        typer.echo(f"{kind:<12} {count:>5}")
    typer.echo(f"{'total':<12} {summary['total_found']:>5}   (thesis Eq. 4.5: {summary['thesis_total']})")
    typer.echo(f"wrote {run / 'enumerate.parquet'} and .csv ({summary['seconds']:.2f} s)")


@app.command("screen")
def screen_cli(
    stage: Annotated[Stage, typer.Option("--stage", help="Screening stage to run, or all four in order.", case_sensitive=False)],
    run: RunOption = DEFAULT_RUN,
    config: Annotated[
        Optional[Path], typer.Option("--config", help="Screening criteria (TOML); default: the thesis's values (configs/screening.toml).")
    ] = None,
    from_step: Annotated[
        Optional[FromStep], typer.Option("--from", help="Start from this earlier table's survivors instead of the previous stage's.")
    ] = None,
    jobs: JobsOption = 1,
):
    """Run screening stages on the designs of a run folder (thesis ch. 4).

    rank: D_EV and D_MG have full rank for generic gear ratios (two DOF, section 4.1).
    drivability: the 0-50 mph launch at 100 kW meets Eq. (4.11) and the battery limit at every
    sample for some engine point and MG1 torque (section 4.2).
    mechanical-point: the mode is input-split with an MP in the launch range (section 4.3).
    mode-shift: a synchronous second mode is compound-split with an MP in the cruise range.
    clutches (not in "all"): every brake/clutch placement on the grounded nodes of the rank
    survivors, every clutch state's mode classified; a design passes with a launch mode, a cruise
    mode and a synchronous shift between them (RUN/clutched.*, RUN/modes.*).
    Each writes RUN/STAGE.parquet and .csv (every design examined, passed, reason, metrics);
    RUN/summary.json keeps the counts, the criteria with their hash and the funnel
    (also drawn as RUN/funnel.png).
    """
    if stage is Stage.clutches:
        return _screen_clutches(run, jobs, config, from_step)

    with _status(f"screening: {stage.value}"):
        table, info = screen_run(run, stage.value, jobs, config, from_step.value if from_step else None)

    rows = read_summary(run).get("funnel", [])
    typer.echo(f"{'step':<18}{'in':>6}{'passed':>8}")
    for row in rows:
        typer.echo(f"{row['stage']:<18}{row['in']:>6}{row['passed']:>8}" + (f"   (from {row['from']})" if row.get("from") and row["stage"] != "rank" and row["from"] != _previous(row["stage"]) else ""))
    plot_funnel(rows, run / "funnel.png")
    last = stage.value if stage.value != "all" else "mode-shift"
    survivors = table[table["passed"]]
    if last == "mode-shift" and len(survivors):
        typer.echo("survivors:")
        for _, r in survivors.iterrows():
            named = f"  = {r['published']}" if r.get("published") else ""
            typer.echo(
                f"  {r['design']:<12} -> {r['mode2']:<12} MPs {r['mp_mode1']} | {r['mp_mode2']}  "
                f"({r['split_type_mode1']} -> {r['split_type_mode2']}){named}"
            )
    typer.echo(f"wrote {run / (last + '.parquet')} and .csv, summary.json, funnel.png ({info['seconds']:.2f} s, jobs={jobs})")


def _screen_clutches(run: Path, jobs: int, config: Optional[Path], from_step) -> None:
    if from_step is not None and from_step.value != "rank":
        raise ConfigError(f"--from {from_step.value!r}: the clutches stage reads the rank survivors (allowed: rank)")
    with _status("screening: clutches"):
        info = clutches_run(run, jobs, config)
    typer.echo(f"{info['designs_in']} rank survivors, {info['designs_with_placements']} with a grounded node; "
               f"placements of up to {info['max_clutches']} clutches at K = {info['gear_ratios_K']}")
    typer.echo(f"{'placement':<16}" + "".join(f"{s:>8}" for s in ("in", "launch", "cruise", "shift")))
    for name, steps in [*info["by_placement"].items(), ("all", info["steps"])]:
        typer.echo(f"{name:<16}" + "".join(f"{steps[s]:>8}" for s in ("in", "launch", "cruise", "shift")))
    for pair, count in info["passed_by_shift"].items():
        typer.echo(f"  passed, {pair}: {count}")
    typer.echo(f"passed: {info['steps']['shift']} clutched designs on {info['passed_base_designs']} base designs; "
               f"{info['passed_mg_twins_counted_once']} counting MG-relabelled twins once")
    degenerate = sum(info.get("modes_degenerate_at_K", {}).values())
    typer.echo(f"{info.get('modes', 0)} modes; {degenerate} take another class at generic gear ratios (degenerate at K), "
               f"{info.get('passed_with_a_degenerate_mode', 0)} passing designs have one (modes.parquet: class_generic)")
    for entry in info["thesis_mode_shift"]:
        where = ", ".join(entry["clutched"]) or "NOT among the survivors"
        typer.echo(f"  thesis mode shift {entry['design']} -> {entry['mode2']}: {where}")
    typer.echo(f"wrote {run / 'clutched.parquet'}, modes.parquet and .csv, summary.json ({info['seconds']:.2f} s, jobs={jobs})")


@app.command("modes")
def modes_cli(
    code: Annotated[Optional[str], typer.Argument(help="Design code of the permanent connections, e.g. 'C0 0C S0 RS' (quote it).")] = None,
    clutch: Annotated[Optional[list[str]], typer.Option("--clutch", help="A clutch A-B (repeatable): nodes S1 C1 R1 S2 ..., engine, output, MG1, MG2, G (ground).")] = None,
    k1: Annotated[Optional[float], typer.Option("--k1", help="Gear ratio K = R/S of PG1 (default 2).")] = None,
    k2: Annotated[Optional[float], typer.Option("--k2", help="Gear ratio K of PG2 (default 2).")] = None,
    k: Annotated[Optional[list[float]], typer.Option("--k", help="Gear ratios K, one per PG, repeated in PG order (instead of --k1/--k2).")] = None,
    file: Annotated[Optional[Path], typer.Option("--file", help="A topology file (TOML: code, clutches, gear_ratios) instead of CODE/--clutch.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON: one object per clutch state.")] = False,
):
    """Every mode of a clutched topology: one per clutch state (2^k), classified.

    Classes: locked, neutral, ev (with the MGs coupled to the output), series, fixed_gear (with w_e/w_out), input_split, compound_split, output_split (Appendix B, exact MPs: w_e/w_out with MG1 or MG2 at rest) and one_mg_split.

    Example, the GM two-mode: splitsearch modes "C0 0C S0 RS" --clutch R2-G --clutch R2-MG1
    """
    if file is not None:
        if code is not None or clutch:
            raise ConfigError("--file: give either a topology file or CODE with --clutch terms, not both")
        topo, ratios, _ = load_topology(file)
    elif code is None:
        raise ConfigError("missing CODE (or --file); e.g. splitsearch modes \"C0 0C S0 RS\" --clutch R2-G --clutch R2-MG1")
    else:
        topo, ratios = Topology.parse(code, clutch or []), [2.0, 2.0]
    if k and (k1 is not None or k2 is not None):
        raise ConfigError("--k and --k1/--k2: give the gear ratios one way")
    if k:
        ratios = list(k)
    elif k1 is not None or k2 is not None:
        ratios = [k1 if k1 is not None else ratios[0], k2 if k2 is not None else (ratios[1] if len(ratios) > 1 else 2.0)]
    records = describe_modes(topo, ratios[: max(topo.n_pgs, 1)])
    if as_json:
        typer.echo(json.dumps(records, indent=2))
        return
    ks = ", ".join(f"K{i + 1}={v:g}" for i, v in enumerate(ratios[: topo.n_pgs]))
    typer.echo(f"topology  {topo.text}   ({ks})")
    typer.echo(f"{'engaged':<24}{'class':<16}{'dof':>3}  {'design':<14}{'ratio':<8}MPs (w_e/w_out, MG1 | MG2 at rest)")
    for r in records:
        mps = "" if not r["mps"] else f"{r['mp_mg1'] or '-'} | {r['mp_mg2'] or '-'}"
        label = r["class"] + (f" ({r['mgs']} MG)" if r["class"] == "ev" else "")
        typer.echo(f"{' '.join(r['engaged']) or '(none)':<24}{label:<16}{r['dof']:>3}  {r['design'] or '-':<14}{r['ratio'] or '':<8}{mps}")


def _previous(stage: str) -> str:

    return PREVIOUS.get(stage, "")


@app.command("show")
def show_cli(
    code: Annotated[str, typer.Argument(help="Design code, e.g. 'C0 0C S0 RS' (quote it).")],
    k1: Annotated[float, typer.Option("--k1", help="Gear ratio K = R/S of PG1.")] = 2.0,
    k2: Annotated[float, typer.Option("--k2", help="Gear ratio K of PG2.")] = 2.0,
    k3: Annotated[float, typer.Option("--k3", help="Gear ratio K of PG3 (three-PG designs).")] = 2.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for scripts.")] = False,
    plot: Annotated[bool, typer.Option("--plot", help="Draw the lever diagram and MG speed/torque/power vs ratio (PNG).")] = False,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="A second mode to plot beside the first.")] = None,
    out: Annotated[Path, typer.Option("--out", help="Where --plot writes its PNG.")] = Path("results/show.png"),
):
    """Print a design's D matrix, kinematic relations (Eqs. 4.8/4.9) and mechanical points.

    Mechanical points are the engine/output speed ratios with MG1 or MG2 at standstill, computed
    exactly at the given gear ratios.
    """

    info = describe_design(code, [k1, k2, k3])
    if plot:

        prepare_run_dir(out.parent)
        second = Design.parse(mode2) if mode2 else None
        plot_design(Design.parse(code), [k1, k2, k3], out, second)
        info["plot"] = str(out)
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    typer.echo(f"design      {info['design']}   ({info['kind']}, {info['n_pgs']} PG)")
    for name in info["published"]:
        typer.echo(f"published   {name}")
    typer.echo(f"D (Rules 1-4)  {info['D_rules_1_4']}")
    if info["D"] != info["D_rules_1_4"]:
        typer.echo(f"D (Rule 5)     {info['D']}")
    ks = ", ".join(f"K{i + 1}={k:g}" for i, k in enumerate(info["gear_ratios_K"]))
    typer.echo(f"D at {ks}: {info['D_at_K']}")
    verdict = "passes" if info["rank_passed"] else f"fails: {info['rank_reason']}"
    typer.echo(f"rank check  {verdict}")
    if info["singular_when"]:
        typer.echo(f"singular when {info['singular_when']}")
    typer.echo("kinematics (Eqs. 4.8, 4.9):")
    for name, rhs in info["kinematics_eq_4_8_4_9"].items():
        typer.echo(f"  {name} = {rhs}")
    for name, rhs in info["kinematics_at_K"].items():
        typer.echo(f"  at {ks}: {name} = {rhs}")
    mp = info["mechanical_points"]
    if "error" in mp:
        typer.echo(f"mechanical points: {mp['error']}")
    else:
        for mg in ("MG1", "MG2"):
            value = mp[f"{mg}_standstill"]
            text = "none (this MG stands still only with the output)" if value is None else value
            typer.echo(f"mechanical point, {mg} at standstill: w_e/w_out = {text}")
    if plot:
        typer.echo(f"plot: {out}")


@app.command("simulate")
def simulate_cli(
    vehicle: VehicleOption,
    cycle: CycleOption,
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design.")] = None,
    controller: Annotated[Optional[str], typer.Option("--controller", help=(
        "System controller: rule-based (Table 2.1), ecms (section 6.3, offline map) or sdp (section 6.2, policy iteration); "
        "default: the vehicle file's \\[controller] type."))] = None,
    policy: Annotated[Optional[Path], typer.Option("--policy", help="sdp: reuse this saved policy (RUN/sdp_policy.npz of an earlier run) instead of solving.")] = None,
    equivalence_factor: Annotated[Optional[float], typer.Option("--equivalence-factor", help="ecms: the factor s on FC/eta_trans (default \\[ecms] equivalence_factor).")] = None,
    tune_equivalence: Annotated[Optional[str], typer.Option("--tune-equivalence", help="ecms: bisect the factor that makes this cycle charge-sustaining, then simulate with it.")] = None,
    step: Annotated[Optional[float], typer.Option("--step", help="Integration step in s (default: the vehicle file's).")] = None,
    end: EndOption = None,
    k1: K1Option = None,
    k2: K2Option = None,
    mg1_kw: Mg1KwOption = None,
    mg2_kw: Mg2KwOption = None,
    battery_rule: BatteryRuleOption = "carry-mg-power",
    run: RunOption = DEFAULT_RUN,
    no_plots: NoPlotsOption = False,
):
    """Forward-looking simulation of a vehicle with any design over a drive cycle (thesis ch. 2).

    Writes RUN/simulate.parquet (time series), RUN/simulate.json (fuel, L/100 km, mpg, SOC,
    SOC-corrected mpg, cycle following, limits, energy audit) and RUN/simulate_{speed,soc,engine_map}.png.
    """

    vehicle = _overridden(vehicle, k1, k2, mg1_kw, mg2_kw, battery_rule)
    info = _with_progress(
        "simulating",
        lambda progress: simulate_run(SimulationJob(vehicle, cycle, run, design, mode2, controller, step, end, not no_plots,
                                                    policy, equivalence_factor, tune_equivalence), progress),
    )
    s, a = info["summary"], info["energy_audit"]
    typer.echo(f"{s['vehicle']} | {s['design']}" + (f" / {s['mode2']}" if s["mode2"] else "") + f" | {s['cycle']} | {info['controller']}")
    rec = info.get("controller_record") or {}
    if info["controller"] == "sdp":
        typer.echo(f"SDP policy: {rec.get('grid', '')}; " + ("loaded from " + rec["policy_file"] if rec.get("loaded") else
                   f"{rec['iterations']} policy iterations, {rec['solve_s']:.1f} s ({rec['seconds_per_iteration']:.2f} s each), saved to {rec.get('policy_file')}"))
    if info["controller"] == "ecms":
        tuning = rec.get("tuning")
        typer.echo(f"ECMS equivalence factor {rec['equivalence_factor']:.4f}" + (
            f" (tuned on {tuning['cycle']} in {len(tuning['iterations'])} simulations: SOC change {tuning['soc_change']:+.4f}"
            + ("" if tuning["converged"] else ", NOT within tolerance") + ")" if tuning else ""))
    typer.echo(
        f"fuel {s['fuel_g']:.1f} g, {s['fuel_l_per_100km']:.2f} L/100 km, {s['fuel_economy_mpg']:.1f} mpg; "
        f"SOC {s['soc_start']:.3f} -> {s['soc_end']:.3f}; SOC-corrected {s['soc_corrected_mpg']:.1f} mpg"
    )
    typer.echo(s["verdict"])
    typer.echo(
        f"energy audit: imbalance {a['imbalance_relative']:.2e} of throughput (tolerance {a['tolerance_relative']:.0e}) "
        + ("ok" if a["balanced"] else "NOT BALANCED")
    )
    typer.echo(f"wrote {run / 'simulate.parquet'}, simulate.json and plots ({info['seconds']:.1f} s)")


@app.command("compare")
def compare_cli(
    vehicle: VehicleOption,
    cycles: Annotated[str, typer.Option("--cycles", help="Comma-separated cycles, e.g. FTP75,HWFET.")] = "FTP75,HWFET",
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design.")] = None,
    tune_equivalence: Annotated[Optional[str], typer.Option("--tune-equivalence", help="ECMS: tune the equivalence factor on this cycle (bisection) and use it on every cycle.")] = None,
    mg1_control: Annotated[Optional[str], typer.Option("--mg1-control", help="DDP engine-on control: torque_grid or next_speed (see `ddp --help`).")] = None,
    step: Annotated[Optional[float], typer.Option("--step", help="Simulation step in s (default: the vehicle file's).")] = None,
    end: EndOption = None,
    run: RunOption = DEFAULT_RUN,
    no_plots: NoPlotsOption = False,
):
    """Table 6.1: rule-based, SDP and ECMS in the forward simulation against the DDP benchmark (thesis section 6.4).

    Solves the SDP policy once (RUN/sdp_policy.npz) and the ECMS map once, simulates each causal
    controller and solves the DDP on every cycle, and writes RUN/compare.csv and .parquet (controller,
    cycle, fuel_g, mpg, soc_start, soc_end, soc_corrected_mpg, follows_cycle, solve_s, ...), RUN/compare.md
    (Table 6.1 layout), RUN/compare.json, RUN/compare_mpg.png and RUN/compare_engine_power.png (Fig. 6.13 style).
    Every SOC-corrected figure uses one energy-equivalent correction (stated in compare.json).
    """
    names = [c.strip() for c in cycles.split(",") if c.strip()]
    info = _with_progress(
        "comparing controllers",
        lambda progress: compare_run(vehicle, names, run, design, mode2, tune_equivalence, mg1_control, step, end, not no_plots, progress),
    )
    typer.echo((run / "compare.md").read_text().split("\n\n")[0])
    e = info["ecms"]
    tuned = f", tuned on {e['tuning']['cycle']} in {len(e['tuning']['iterations'])} simulations" if e["tuning"] else ""
    typer.echo(f"SDP: {info['sdp']['iterations']} policy iterations, {info['sdp_solve_s']:.1f} s; ECMS factor {e['equivalence_factor']:.4f}{tuned}")
    typer.echo(f"SOC correction: {info['soc_correction']}")
    typer.echo(f"wrote {run / 'compare.csv'}, compare.parquet, compare.md, compare.json and plots")


@app.command("ddp")
def ddp_cli(
    vehicle: VehicleOption,
    cycle: CycleOption,
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design (the mode becomes a decision).")] = None,
    charge: Annotated[str, typer.Option("--charge", help="Charge sustaining: interpolate (thesis Figs. 5.3-5.4), hard (SOC_N = SOC_0), penalty (Eq. 5.11).")] = "interpolate",
    no_engine_off: Annotated[bool, typer.Option("--no-engine-off", help="Drop the engine-off state (the thesis's grid exactly).")] = False,
    soc_target: Annotated[Optional[float], typer.Option("--soc-target", help="Target/initial SOC (default: the vehicle's initial SOC).")] = None,
    end: EndOption = None,
    from_screen: Annotated[Optional[Path], typer.Option("--from-screen", help="Benchmark every survivor of this screening run folder.")] = None,
    mode_rule: Annotated[Optional[str], typer.Option("--mode-rule", help="Dual mode: optimal (a DP decision, synchronous shifts) or thesis (from speed and power).")] = None,
    mg1_control: Annotated[Optional[str], typer.Option("--mg1-control", help=(
        "Engine-on control: torque_grid (MG1 torque from the \\[ddp] grid, Table 5.2) or next_speed (the MG1 torque "
        "that lands the engine exactly on each grid speed: no engine-speed interpolation, slower)."))] = None,
    k1: K1Option = None,
    k2: K2Option = None,
    mg1_kw: Mg1KwOption = None,
    mg2_kw: Mg2KwOption = None,
    battery_rule: BatteryRuleOption = "carry-mg-power",
    jobs: JobsOption = 1,
    run: RunOption = DEFAULT_RUN,
    no_plots: NoPlotsOption = False,
):
    """Deterministic dynamic programming fuel benchmark of one design over a cycle (thesis section 5.1).

    Writes RUN/ddp.parquet and .csv (fuel_g, fuel_economy_mpg, SOC, SOC-corrected mpg, solve_s),
    RUN/ddp_trajectory.parquet, RUN/ddp.json (with the energy audit) and Fig. 5.2-style plots.
    """

    job = DDPJob(vehicle, cycle, run, design, mode2, charge, False if no_engine_off else None, soc_target, end, not no_plots,
                 mode_rule, mg1_control)
    if from_screen is not None:
        if design or mode2:
            raise typer.BadParameter("give either --from-screen or --design/--mode2", param_hint="--from-screen")
        if any(v is not None for v in (k1, k2, mg1_kw, mg2_kw)):
            raise typer.BadParameter("--k1/--k2/--mg1-kw/--mg2-kw apply to one design: not with --from-screen", param_hint="--from-screen")
        table = ddp_screen_run(job, from_screen, jobs)
        if not len(table):
            typer.echo(f"no survivors in {from_screen / 'mode-shift.parquet'}: nothing to benchmark")
        for _, r in table.iterrows():
            verdict = f"{r['soc_corrected_mpg']:.2f} mpg SOC-corrected" if r["feasible"] else _infeasible_text(r["infeasibility"])
            typer.echo(f"{r['design']:<12} {str(r['mode2'] or ''):<12} {verdict}")
        typer.echo(f"wrote {run / 'ddp.parquet'} and .csv")
        return
    job = replace(job, vehicle=_overridden(vehicle, k1, k2, mg1_kw, mg2_kw, battery_rule))
    s = _with_progress("dynamic programming", lambda progress: ddp_run(job, progress)).summary
    if not s["feasible"]:
        d = s["infeasibility"]
        typer.echo(
            f"error: {s['design']} cannot follow {s['cycle']}: {d['cause']} at step {d['step']} "
            f"(t = {d['time_s']:g} s, {d['speed_mps'][0]:.2f} -> {d['speed_mps'][1]:.2f} m/s); binding: {d['binding_constraint']} "
            f"(diagnostics kept in {run / 'ddp.json'})",
            err=True,
        )
        raise typer.Exit(2)
    modes = f" / {s['mode2']} ({a_shifts(s)} shifts)" if s["mode2"] else ""
    typer.echo(f"{s['vehicle']} | {s['design']}{modes} | {s['cycle']} | {s['grid']} | {s['charge_sustaining']}")
    typer.echo(f"fuel {s['fuel_g']:.1f} g, {s['fuel_economy_mpg']:.2f} mpg, SOC {s['soc_start']:.3f} -> {s['soc_end']:.3f}; "
               f"SOC-corrected {s['soc_corrected_mpg']:.2f} mpg")
    a = s["audit"]
    typer.echo(f"energy audit: mechanical imbalance {a['mechanical_imbalance_relative']:.1e} (tolerance {a['tolerance_relative']:.0e})")
    typer.echo(f"wrote {run / 'ddp.parquet'}, ddp_trajectory.parquet, ddp.json ({s['solve_s']:.1f} s)")


def _overridden(vehicle: Path, k1, k2, mg1_kw, mg2_kw, battery_rule):
    """The vehicle file, or its config with the --k1/--k2/--mg1-kw/--mg2-kw overrides (the sweep's rule)."""
    if all(v is None for v in (k1, k2, mg1_kw, mg2_kw)):
        return vehicle
    return apply_overrides(load_vehicle_config(vehicle), k1, k2, mg1_kw, mg2_kw, battery_rule)


@app.command("sweep")
def sweep_cli(
    config: Annotated[Path, typer.Option("--config", help="Sweep config (TOML), e.g. configs/sweep_appendix_c.toml.")],
    run: Annotated[Path, typer.Option("--run", help="Run folder: points/, sweep.parquet/.csv, reports and plots go here.")],
    jobs: Annotated[Optional[int], typer.Option("--jobs", "-j", help="Local worker processes (1: in this process; default: all cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help=(
        "tcp://HOST:PORT of a running dask scheduler (workers with splitsearch installed), or local:N for a "
        "dask LocalCluster of N workers on this machine."))] = None,
    force: Annotated[bool, typer.Option("--force", help="Recompute every point, even those already in RUN/points/.")] = False,
):
    """Sizing and gear-ratio sweep of DDP benchmarks (thesis section 5.2, Appendix C).

    Every point (design x cycle x MG rating x K1 x K2) is one DDP run stored as RUN/points/KEY.json,
    KEY the sha256 of everything that determines it; rerunning skips points already done (resume),
    --force recomputes. Writes RUN/sweep.parquet and .csv (config order, independent of the engine),
    RUN/appendix_c.{csv,md} (rows MG split x K2, columns K1), RUN/best.csv, RUN/infeasible.csv (first
    blocking step and binding limit), RUN/contour_*.png (Fig. 5.6 style) and RUN/sweep_report.md.
    The `command` column reruns any point alone with `splitsearch ddp`.
    """
    if jobs is not None and jobs < 1:
        raise typer.BadParameter(f"{jobs}: must be >= 1", param_hint="--jobs")
    result = _with_sweep_progress(lambda progress: run_sweep(config, run, jobs, scheduler, force, progress))
    t = result.table
    counts = t["status"].value_counts()
    typer.echo(f"{len(t)} points ({result.computed} computed, {result.skipped} already done) with {result.engine}: "
               f"{counts.get('ok', 0)} feasible, {counts.get('infeasible', 0)} infeasible, {counts.get('error', 0)} errors "
               f"({result.seconds:.1f} s)")
    for _, b in best_points(t).iterrows():
        typer.echo(f"best {b['design_name']} on {b['cycle']}: {b['soc_corrected_mpg']:.2f} mpg SOC-corrected at MG1 {b['mg1_kw']:g} kW, "
                   f"MG2 {b['mg2_kw']:g} kW, K1 {b['k1']:g}, K2 {b['k2']:g}")
        typer.echo(f"  rerun: {b['command']}")
    for name in t["design_name"].unique():
        if not (t[(t["design_name"] == name)]["status"] == "ok").any():
            typer.echo(f"{name}: no feasible point (see {run / 'infeasible.csv'})")
    errors = t[t["status"] == "error"]
    for _, e in errors.head(5).iterrows():
        typer.echo(f"error at {e['design_name']} MG1 {e['mg1_kw']:g} MG2 {e['mg2_kw']:g} K1 {e['k1']:g} K2 {e['k2']:g}: {e['reason']}", err=True)
    typer.echo(f"wrote {run / 'sweep.parquet'}, .csv, appendix_c.md, best.csv, infeasible.csv, contour_*.png, sweep_report.md")


def _with_sweep_progress(work):
    """A bar with points done, failed and the ETA on a terminal; silent otherwise."""
    if not sys.stderr.isatty():
        return work(None)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    columns = (TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("failed {task.fields[failed]}"),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    with Progress(*columns, transient=True) as bar:
        state = {}

        def progress(done, failed, total):
            if "task" not in state:  # points already done count as done, not as speed (ETA)
                state["task"] = bar.add_task("sweep", total=total, completed=done, failed=failed)
            bar.update(state["task"], completed=done, failed=failed)

        return work(progress)


def a_shifts(summary: dict) -> int:
    return int(summary.get("audit", {}).get("mode_shifts", 0))


def _infeasible_text(diagnosis_json: str) -> str:
    d = json.loads(diagnosis_json)
    return (f"cannot follow the cycle: {d['cause']} at step {d['step']} (t = {d['time_s']:g} s, "
            f"{d['speed_mps'][0]:.2f} -> {d['speed_mps'][1]:.2f} m/s), binding {d['binding_constraint']}")


def _status(label: str):
    """A spinner on a terminal (quiet when stderr is not a terminal, e.g. in CI)."""

    if not sys.stderr.isatty():
        return contextlib.nullcontext()
    from rich.console import Console

    return Console(stderr=True).status(label)


def _with_progress(label: str, work):
    """Run ``work(progress)`` with a progress bar on a terminal, silently otherwise."""
    if not sys.stderr.isatty():
        return work(None)
    from rich.progress import Progress

    with Progress(transient=True) as bar:
        task = bar.add_task(label, total=1.0)
        return work(lambda fraction: bar.update(task, completed=fraction))


@app.command("run")
def run_cli(
    config: Annotated[Path, typer.Option("--config", help="Main-job config (TOML).")] = DEFAULT_CONFIG,
):
    """The main job on a config: enumerate the design space, the configured screening stages in their
    order, then the DDP benchmark of the finalists on each cycle at their own MG ratings, and
    RUN/report.md (the study in one page), RUN/finalists.{csv,parquet}, RUN/finalists/<design_id>/ (plots)."""
    main_run(config, typer.echo)


def main(argv: list[str] | None = None) -> int:
    """Console entry point (the console script passes the returned code to ``sys.exit``).

    Bad input becomes one line on stderr and exit code 2.
    """
    try:
        result = app(args=argv, prog_name="splitsearch", standalone_mode=False)
    except SplitsearchError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    except (typer.Exit, typer.Abort) as exc:
        return getattr(exc, "exit_code", 130)
    except Exception as exc:
        # Usage errors (unknown option, bad value) come from typer's bundled click: duck-typed
        # so this works whichever click typer ships.
        if getattr(exc, "exit_code", None) == 2 and hasattr(exc, "format_message"):
            if not exc.format_message():  # no arguments at all: help was printed
                return 2
            ctx = getattr(exc, "ctx", None)
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            typer.echo(f"error: {exc.format_message()}{hint}", err=True)
            return 2
        if type(exc).__name__ == "Exit":
            return int(getattr(exc, "exit_code", 0))
        if type(exc).__name__ == "Abort":
            typer.echo("aborted", err=True)
            return 130
        raise
    return result if isinstance(result, int) else 0


if __name__ == "__main__":
    sys.exit(main())
