"""Commands that benchmark designs: simulate, compare, ddp, sweep, and the main job (run)."""


from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Optional

import pandas as pd
import typer

from splitsearch.cli.app import run_folder, Command, DEFAULT_CONFIG, DEFAULT_DDP_RUN, DEFAULT_SIMULATE_RUN, EXIT_NOTHING_BENCHMARKED, Charge, MG1Control, ModeRule, BatteryRuleOption, CycleOption, DesignOption, EndOption, JobsOption, K1Option, K2Option, Mg1KwOption, Mg2KwOption, NoPlotsOption, RunOption, VehicleOption, _infeasible_text, _overridden, _with_progress, _with_sweep_progress, a_shifts, app
from splitsearch.dp.infeasibility import describe as describe_infeasibility
from splitsearch.study.jobs import DDPJob, SimulationJob
from splitsearch.study.pipeline import ddp_run, ddp_screen_run, simulate_run
from splitsearch.study.compare import compare_run
from splitsearch.study.main_job import main_run
from splitsearch.study.three_pg import three_pg_run
from splitsearch.study.three_pg_config import config_pgs
from splitsearch.powertrain.vehicle import load_vehicle_config
from splitsearch.study.sweep import apply_overrides, run_sweep
from splitsearch.study.sweep_report import best_points




def _written(run: Path, since: float) -> str:
    """The files this command wrote into ``run`` (changed since ``since``), named once: "RUN/: a, b, c"."""
    names = sorted(p.name for p in Path(run).iterdir() if p.is_file() and not p.name.startswith(".") and p.stat().st_mtime >= since - 1.0)
    return f"{run}/: {', '.join(names)}" if names else f"nothing new in {run}"


@app.command("simulate", cls=Command)
def simulate_cli(
    vehicle: VehicleOption,
    cycle: CycleOption,
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design.")] = None,
    controller: Annotated[Optional[str], typer.Option("--controller", metavar="<rule-based|ecms|sdp>", help=(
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
    run: RunOption = DEFAULT_SIMULATE_RUN,
    no_plots: NoPlotsOption = False,
):
    """Forward-looking simulation of a vehicle with any design over a drive cycle (thesis ch. 2).

    Writes RUN/simulate.parquet (time series), RUN/simulate.json (fuel, L/100 km, mpg, SOC,
    SOC-corrected mpg, cycle following, limits, energy audit) and RUN/simulate_{speed,soc,engine_map}.png.
    """

    started = time.time()
    vehicle = _overridden(vehicle, k1, k2, mg1_kw, mg2_kw, battery_rule, design=design)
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
    typer.echo(f"wrote {_written(run, started)} ({info['seconds']:.1f} s)")


SOC_DRIFT = 0.05  # compare: a causal controller whose SOC moves more than this over a cycle is flagged


@app.command("compare", cls=Command)
def compare_cli(
    vehicle: VehicleOption,
    cycles: Annotated[str, typer.Option("--cycles", help="Comma-separated cycles, e.g. FTP75,HWFET.")] = "FTP75,HWFET",
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design.")] = None,
    tune_equivalence: Annotated[Optional[str], typer.Option("--tune-equivalence", help="ECMS: tune the equivalence factor on this cycle (bisection) and use it on every cycle.")] = None,
    mg1_control: Annotated[Optional[str], typer.Option("--mg1-control", help="DDP engine-on control: torque_grid or next_speed (see `ddp --help`).")] = None,
    step: Annotated[Optional[float], typer.Option("--step", help="Simulation step in s (default: the vehicle file's).")] = None,
    end: EndOption = None,
    run: RunOption = Path("results/compare"),
    no_plots: NoPlotsOption = False,
):
    """Table 6.1: rule-based, SDP and ECMS in the forward simulation against the DDP benchmark (thesis section 6.4).

    Solves the SDP policy once (RUN/sdp_policy.npz) and the ECMS map once, simulates each causal
    controller and solves the DDP on every cycle, and writes RUN/compare.csv and .parquet (controller,
    cycle, fuel_g, mpg, soc_start, soc_end, soc_corrected_mpg, follows_cycle, solve_s, ...), RUN/compare.md
    (Table 6.1 layout), RUN/compare.json, RUN/compare_mpg.png and RUN/compare_engine_power.png (Fig. 6.13 style).
    Every SOC-corrected figure uses one energy-equivalent correction (stated in compare.json).
    """
    started = time.time()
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
    table = pd.read_parquet(run / "compare.parquet")
    for _, r in table[table["controller"] != "ddp"].iterrows():  # a figure that leans on the SOC correction is worth saying
        if abs(r["soc_end"] - r["soc_start"]) > SOC_DRIFT:
            hint = " (tune its factor: --tune-equivalence CYCLE)" if r["controller"] == "ecms" and not e["tuning"] else ""
            typer.echo(f"warning: {r['controller']} on {r['cycle']} ends at SOC {r['soc_end']:.3f} from {r['soc_start']:.3f}: its "
                       f"SOC-corrected mpg leans on the correction{hint}", err=True)
    typer.echo(f"wrote {_written(run, started)}")


@app.command("ddp", cls=Command)
def ddp_cli(
    vehicle: VehicleOption,
    cycle: CycleOption,
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design (the mode becomes a decision).")] = None,
    charge: Annotated[Charge, typer.Option("--charge", help="Charge sustaining: interpolate (thesis Figs. 5.3-5.4), hard (SOC_N = SOC_0), penalty (Eq. 5.11).")] = Charge.interpolate,
    no_engine_off: Annotated[bool, typer.Option("--no-engine-off", metavar="", help="Drop the engine-off state (the thesis's grid exactly).")] = False,
    soc_target: Annotated[Optional[float], typer.Option("--soc-target", help="Target/initial SOC (default: the vehicle's initial SOC).")] = None,
    end: EndOption = None,
    from_screen: Annotated[Optional[Path], typer.Option("--from-screen", help="Benchmark every survivor (mode-shift table) of this screening run folder, at the vehicle file's machines or at --mg1-kw/--mg2-kw. Writes RUN/ddp.parquet and .csv (a row per survivor) and RUN/ddp_trajectory_<design_id>.parquet; no plots and no ddp.json (those are one design's).")] = None,
    mode_rule: Annotated[Optional[ModeRule], typer.Option("--mode-rule", help="Dual mode: optimal (a DP decision, synchronous shifts) or thesis (from speed and power).")] = None,
    mg1_control: Annotated[Optional[MG1Control], typer.Option("--mg1-control", help=(
        "Engine-on control (default: the vehicle file's \\[ddp] mg1_control, next_speed in the shipped files): next_speed "
        "(the next grid engine speed is the decision and MG1's torque is solved to land on it: no engine-speed "
        "interpolation, no grid dead ends) or torque_grid (MG1 torque from the \\[ddp] grid, Table 5.2, the thesis's "
        "control; faster, can dead-end on grid effects)."))] = None,
    k1: K1Option = None,
    k2: K2Option = None,
    mg1_kw: Mg1KwOption = None,
    mg2_kw: Mg2KwOption = None,
    battery_rule: BatteryRuleOption = "carry-mg-power",
    jobs: JobsOption = 1,
    run: RunOption = DEFAULT_DDP_RUN,
    no_plots: NoPlotsOption = False,
):
    """Deterministic dynamic programming fuel benchmark of one design over a cycle (thesis section 5.1).

    Writes RUN/ddp.parquet and .csv (fuel_g, fuel_economy_mpg, SOC, SOC-corrected mpg, solve_s),
    RUN/ddp_trajectory.parquet, RUN/ddp.json (with the energy audit) and Fig. 5.2-style plots.
    """

    started = time.time()
    job = DDPJob(vehicle, cycle, run, design, mode2, charge.value, False if no_engine_off else None, soc_target, end, not no_plots,
                 mode_rule.value if mode_rule else None, mg1_control.value if mg1_control else None)
    if from_screen is not None:
        if design or mode2:
            raise typer.BadParameter("give either --from-screen or --design/--mode2", param_hint="--from-screen")
        if k1 is not None or k2 is not None:
            raise typer.BadParameter("--k1/--k2 apply to one design: not with --from-screen (--mg1-kw/--mg2-kw rate every survivor)",
                                     param_hint="--from-screen")
        if mg1_kw is not None or mg2_kw is not None:  # every survivor at these ratings (the sweep's rule and range)
            apply_overrides(load_vehicle_config(vehicle), mg1_kw=mg1_kw, mg2_kw=mg2_kw, battery=battery_rule)
            job = replace(job, mg1_kw=mg1_kw, mg2_kw=mg2_kw, battery_rule=battery_rule)
        table = _with_progress("dynamic programming of the survivors", lambda progress: ddp_screen_run(job, from_screen, jobs, progress),
                               interval_s=10.0)
        typer.echo(_screen_header(cycle, end, mg1_kw, mg2_kw, len(table), from_screen))
        for _, r in table.iterrows():
            verdict = f"{r['soc_corrected_mpg']:.2f} mpg SOC-corrected" if r["feasible"] else _infeasible_text(r["infeasibility"])
            typer.echo(f"{r['design']:<12} {str(r['mode2'] or ''):<12} {verdict}")
        typer.echo(f"wrote {_written(run, started)}")
        if not len(table) or not table["feasible"].any():
            why = f"no survivors in {from_screen / 'mode-shift.parquet'}" if not len(table) else f"all {len(table)} survivors are infeasible"
            typer.echo(f"error: nothing benchmarked: {why} (exit code {EXIT_NOTHING_BENCHMARKED})", err=True)
            raise typer.Exit(EXIT_NOTHING_BENCHMARKED)
        return
    job = replace(job, vehicle=_overridden(vehicle, k1, k2, mg1_kw, mg2_kw, battery_rule, design=design))
    s = _with_progress("dynamic programming", lambda progress: ddp_run(job, progress)).summary
    if not s["feasible"]:
        typer.echo(f"error: {s['design']} cannot follow {s['cycle']}: {describe_infeasibility(s['infeasibility'])} "
                   f"(diagnostics kept in {run / 'ddp.json'})", err=True)
        raise typer.Exit(2)
    modes = f" / {s['mode2']} ({a_shifts(s)} shifts)" if s["mode2"] else ""
    typer.echo(f"{s['vehicle']} | {s['design']}{modes} | {s['cycle']} | {s['grid']} | {s['charge_sustaining']}")
    typer.echo(f"fuel {s['fuel_g']:.1f} g, {s['fuel_economy_mpg']:.2f} mpg, SOC {s['soc_start']:.3f} -> {s['soc_end']:.3f}; "
               f"SOC-corrected {s['soc_corrected_mpg']:.2f} mpg" + (f" (thesis interpolation {s['interpolated_mpg']:.2f})" if s["charge_sustaining"] == "interpolate" else ""))
    typer.echo(f"SOC correction: {s['soc_correction']}")
    if s.get("interpolation_note"):
        typer.echo(f"warning: thesis interpolation {s['interpolation_note']}", err=True)
    a = s["audit"]
    typer.echo(f"energy audit: mechanical imbalance {a['mechanical_imbalance_relative']:.1e} (tolerance {a['tolerance_relative']:.0e})")
    typer.echo(f"wrote {_written(run, started)} ({s['solve_s']:.1f} s)")


def _screen_header(cycle, end, mg1_kw, mg2_kw, n: int, from_screen: Path) -> str:
    """What ``ddp --from-screen`` benchmarked: the cycle (and its window), the ratings, the survivors."""
    given = [f"MG{i} {kw:g} kW" for i, kw in ((1, mg1_kw), (2, mg2_kw)) if kw is not None]
    rating = ", ".join(given) + (" (the other as the vehicle file)" if len(given) == 1 else "") if given else "the vehicle file's MGs"
    return f"{cycle}{f', first {end:g} s' if end else ''}, {rating}: {n} survivor{'s' if n != 1 else ''} of {from_screen}"


@app.command("sweep", cls=Command)
def sweep_cli(
    config: Annotated[Path, typer.Option("--config", help="Sweep config (TOML), e.g. configs/sweep_appendix_c.toml.")],
    run: Annotated[Path, typer.Option("--run", help="Run folder: points/, sweep.parquet/.csv, reports and plots go here.", parser=run_folder)],
    jobs: Annotated[Optional[int], typer.Option("--jobs", "-j", help="Local worker processes (1: in this process; -1 or default: all cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help=(
        "tcp://HOST:PORT of a running dask scheduler (workers with splitsearch installed), or local:N for a "
        "dask LocalCluster of N workers on this machine."))] = None,
    force: Annotated[bool, typer.Option("--force", metavar="", help="Recompute every point, even those already in RUN/points/.")] = False,
):
    """Sizing and gear-ratio sweep of DDP benchmarks (thesis section 5.2, Appendix C).

    Every point (design x cycle x MG rating x K1 x K2) is one DDP run stored as RUN/points/KEY.json,
    KEY the sha256 of everything that determines it; rerunning skips points already done (resume),
    --force recomputes. Writes RUN/sweep.parquet and .csv (config order, independent of the engine),
    RUN/appendix_c.{csv,md} (rows MG split x K2, columns K1), RUN/best.csv, RUN/infeasible.csv (first
    blocking step and binding limit), RUN/contour_*.png (Fig. 5.6 style) and RUN/sweep_report.md.
    The `command` column reruns any point alone with `splitsearch ddp`.
    """
    if jobs is not None and (jobs == 0 or jobs < -1):
        raise typer.BadParameter(f"{jobs}: must be >= 1, or -1 for all cores", param_hint="--jobs")
    if jobs == -1:
        jobs = None  # all cores, the default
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


@app.command("run", cls=Command)
def run_cli(
    config: Annotated[Path, typer.Option("--config", help="Main-job config (TOML).")] = DEFAULT_CONFIG,
):
    """The main job on a config: the design study from enumeration to benchmarked finalists.

    Enumerates the design space, runs the configured screening stages in their order, then the DDP of
    every finalist on each cycle at its own MG rating, and writes RUN/report.md (the study in one page),
    RUN/finalists.{csv,parquet}, RUN/finalists/<design_id>/ (plots) and the stage tables. Paths in the
    config are taken from its folder; every value is checked before the first stage writes. For one
    design use `splitsearch simulate` (forward, rule-based/ECMS/SDP) or `splitsearch ddp` (the DP
    optimum); they write to results/simulate and results/ddp unless --run says otherwise.

    With `[search] pgs = 3` (configs/three_pg.toml) it runs the three-PG search: enumerate, rank
    and power split, the mechanical-point and drivability (sizing) stages, the fuel estimator on every
    sized survivor, the DDP of the best by the estimator (content-addressed points in RUN/points/, on
    a local pool or on dask with `[run] scheduler`), the two-PG designs at the best finalist's
    rating, and RUN/report.md. Run it again after an interruption: finished stages and DDP points
    are reused.
    """
    if config_pgs(config) == 3:
        three_pg_run(config, typer.echo, live=sys.stderr.isatty())
        return
    main_run(config, typer.echo)


