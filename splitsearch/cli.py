"""The ``splitsearch`` command line: a thin layer over :mod:`splitsearch.study.pipeline`.

Only this module prints and sets exit codes: 0 on success, 2 on bad input (one line on stderr,
no traceback), 3 when ``ddp --from-screen`` benchmarked nothing (no survivor or none feasible),
1 on an unexpected internal error.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional, get_args

import typer

from splitsearch import __version__, memory
from splitsearch.design.codes import Design
from splitsearch.dp import CHARGE_METHODS
from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import DPGridSection
from splitsearch.errors import SplitsearchError
from splitsearch.screen.registry import PREVIOUS, STAGE_NAMES, STEPS
from splitsearch.study.jobs import DDPJob, SimulationJob, load_main_config
from splitsearch.study.pipeline import ddp_run, ddp_screen_run, describe_design, enumerate_run, screen_run, simulate_run
from splitsearch.study.plots import plot_design
from splitsearch.study.report import check_plot_path, prepare_run_dir, read_summary

DEFAULT_RUN = Path("results/default")
DEFAULT_SIMULATE_RUN = Path("results/simulate")  # simulate and ddp never overwrite the main job's folder by default
DEFAULT_DDP_RUN = Path("results/ddp")
EXIT_NOTHING_BENCHMARKED = 3  # ddp --from-screen: no survivor, or none feasible
DEFAULT_CONFIG = Path("configs/default.toml")

app = typer.Typer(
    name="splitsearch",
    help=(
        "Search the design space of planetary-gear power-split hybrid powertrains (after J. Liu, 2007): "
        "enumerate every two-PG design, screen it in stages, inspect one design (show), simulate a vehicle "
        "with any design over a drive cycle (simulate), and benchmark its best fuel economy by dynamic "
        "programming (ddp). 'run' does the main job from a config. Exit codes: 0 ok, 2 bad input (one "
        "error: line), 3 ddp --from-screen benchmarked nothing, 1 internal error."
    ),
    rich_markup_mode="markdown",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


# choices from the stage registry (splitsearch.screen.registry)
Stage = Enum("Stage", {name.replace("-", "_"): name for name in (*STAGE_NAMES, "all")}, type=str)
FromStep = Enum("FromStep", {name.replace("-", "_"): name for name in STEPS[:-1]}, type=str)
# choices of the [ddp] section's Literal fields and of the charge-sustaining methods
ModeRule = Enum("ModeRule", {v: v for v in get_args(DPGridSection.model_fields["mode_rule"].annotation)}, type=str)
MG1Control = Enum("MG1Control", {v: v for v in get_args(DPGridSection.model_fields["mg1_control"].annotation)}, type=str)
Charge = Enum("Charge", {v: v for v in CHARGE_METHODS}, type=str)


RunOption = Annotated[
    Path,
    typer.Option("--run", help="Run folder: tables, summary.json and plots go here.", show_default=True),
]
VehicleOption = Annotated[Path, typer.Option("--vehicle", help="Vehicle config (TOML), e.g. configs/prius_ths.toml; its \\[ddp] section holds the DP grids.")]
CycleOption = Annotated[str, typer.Option("--cycle", help=f"Shipped cycle name ({', '.join(cycles.names())}) or a CSV file with columns time_s,speed_mps.")]
DesignOption = Annotated[Optional[str], typer.Option("--design", help="Design code; default: the vehicle file's \\[design] code.")]
EndOption = Annotated[Optional[float], typer.Option("--end", help="Stop the cycle at this time in s (e.g. the first 125 s).")]
NoPlotsOption = Annotated[bool, typer.Option("--no-plots", metavar="", help="Skip the PNG plots.")]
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
        Optional[bool], typer.Option("--version", callback=_version, is_eager=True, metavar="", help="Print the version.")
    ] = None,
    memory_limit: Annotated[
        Optional[float], typer.Option("--memory-limit", metavar="GB", help=(
            "Refuse runs whose grids need more memory than this (default: half the machine's; also SPLITSEARCH_MEMORY_LIMIT_GB)."))
    ] = None,
):
    """splitsearch: power-split powertrain design-space search."""
    if memory_limit is not None:
        if not (memory_limit > 0 and memory_limit != float("inf")):
            raise typer.BadParameter(f"{memory_limit}: must be a number of GB > 0", param_hint="--memory-limit")
        os.environ[memory.ENV] = repr(memory_limit)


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

    - rank: D_EV and D_MG have full rank for generic gear ratios (two DOF, section 4.1).
    - drivability: the 0-50 mph launch at 100 kW meets Eq. (4.11) and the battery limit at every
      sample for some engine point and MG1 torque (section 4.2).
    - mechanical-point: the mode is input-split with an MP in the launch range (section 4.3).
    - mode-shift: a synchronous second mode is compound-split with an MP in the cruise range.

    Each writes RUN/STAGE.parquet and .csv (every design examined, passed, reason, metrics);
    RUN/summary.json keeps the counts, the criteria with their hash and the funnel
    (also drawn as RUN/funnel.png).
    """

    with _status(f"screening: {stage.value}"):
        table, info = screen_run(run, stage.value, jobs, config, from_step.value if from_step else None)

    rows = read_summary(run).get("funnel", [])
    typer.echo(f"{'step':<18}{'in':>6}{'passed':>8}")
    for row in rows:
        typer.echo(f"{row['stage']:<18}{row['in']:>6}{row['passed']:>8}" + (f"   (from {row['from']})" if row.get("from") and row["stage"] != "rank" and row["from"] != _previous(row["stage"]) else ""))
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


def _previous(stage: str) -> str:

    return PREVIOUS.get(stage, "")


@app.command("show")
def show_cli(
    code: Annotated[str, typer.Argument(help="Design code, e.g. 'C0 0C S0 RS' (quote it).")],
    k1: Annotated[float, typer.Option("--k1", help="Gear ratio K = R/S of PG1.")] = 2.0,
    k2: Annotated[float, typer.Option("--k2", help="Gear ratio K of PG2.")] = 2.0,
    k3: Annotated[float, typer.Option("--k3", help="Gear ratio K of PG3 (three-PG designs).")] = 2.0,
    as_json: Annotated[bool, typer.Option("--json", metavar="", help="Print JSON for scripts.")] = False,
    plot: Annotated[bool, typer.Option("--plot", metavar="", help="Draw the lever diagram and MG speed/torque/power vs ratio (PNG).")] = False,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="A second mode to plot beside the first.")] = None,
    out: Annotated[Path, typer.Option("--out", help="Where --plot writes its PNG.")] = Path("results/show.png"),
):
    """Print a design's D matrix, kinematic relations (Eqs. 4.8/4.9) and mechanical points.

    Mechanical points are the engine/output speed ratios with MG1 or MG2 at standstill, computed
    exactly at the given gear ratios.
    """

    second = Design.parse(mode2) if mode2 else None
    if plot:
        check_plot_path(out)
    info = describe_design(code, [k1, k2, k3])
    if second is not None:
        info["mode2"] = describe_design(mode2, [k1, k2, k3])
    if plot:
        prepare_run_dir(out.parent)
        plot_design(Design.parse(code), [k1, k2, k3], out, second)
        info["plot"] = str(out)
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    _print_design(info, "mode 1: " if second is not None else "")
    if second is not None:
        typer.echo("")
        _print_design(info["mode2"], "mode 2: ")
    if plot:
        typer.echo(f"plot: {out}")


def _print_design(info: dict, label: str = "") -> None:
    typer.echo(f"{label}design      {info['design']}   ({info['kind']}, {info['n_pgs']} PG)")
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


@app.command("simulate")
def simulate_cli(
    vehicle: VehicleOption,
    cycle: CycleOption,
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design.")] = None,
    controller: Annotated[str, typer.Option("--controller", help="Supervisory controller: rule-based (Table 2.1).")] = "rule-based",
    step: Annotated[Optional[float], typer.Option("--step", help="Integration step in s (default: the vehicle file's).")] = None,
    end: EndOption = None,
    run: RunOption = DEFAULT_SIMULATE_RUN,
    no_plots: NoPlotsOption = False,
):
    """Forward-looking simulation of a vehicle with any design over a drive cycle (thesis ch. 2).

    Writes RUN/simulate.parquet (time series), RUN/simulate.json (fuel, L/100 km, mpg, SOC,
    SOC-corrected mpg, cycle following, limits, energy audit) and RUN/simulate_{speed,soc,engine_map}.png.
    """

    info = _with_progress(
        "simulating",
        lambda progress: simulate_run(SimulationJob(vehicle, cycle, run, design, mode2, controller, step, end, not no_plots), progress),
    )
    s, a = info["summary"], info["energy_audit"]
    typer.echo(f"{s['vehicle']} | {s['design']}" + (f" / {s['mode2']}" if s["mode2"] else "") + f" | {s['cycle']}")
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


@app.command("ddp")
def ddp_cli(
    vehicle: VehicleOption,
    cycle: CycleOption,
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design (the mode becomes a decision).")] = None,
    charge: Annotated[Charge, typer.Option("--charge", help="Charge sustaining: interpolate (thesis Figs. 5.3-5.4), hard (SOC_N = SOC_0), penalty (Eq. 5.11).")] = Charge.interpolate,
    no_engine_off: Annotated[bool, typer.Option("--no-engine-off", metavar="", help="Drop the engine-off state (the thesis's grid exactly).")] = False,
    soc_target: Annotated[Optional[float], typer.Option("--soc-target", help="Target/initial SOC (default: the vehicle's initial SOC).")] = None,
    end: EndOption = None,
    from_screen: Annotated[Optional[Path], typer.Option("--from-screen", help="Benchmark every survivor of this screening run folder.")] = None,
    mode_rule: Annotated[Optional[ModeRule], typer.Option("--mode-rule", help="Dual mode: optimal (a DP decision, synchronous shifts) or thesis (from speed and power).")] = None,
    mg1_control: Annotated[Optional[MG1Control], typer.Option("--mg1-control", help=(
        "Engine-on control: torque_grid (MG1 torque from the \\[ddp] grid, Table 5.2) or next_speed (the MG1 torque "
        "that lands the engine exactly on each grid speed: no engine-speed interpolation, slower)."))] = None,
    jobs: JobsOption = 1,
    run: RunOption = DEFAULT_DDP_RUN,
    no_plots: NoPlotsOption = False,
):
    """Deterministic dynamic programming fuel benchmark of one design over a cycle (thesis section 5.1).

    Writes RUN/ddp.parquet and .csv (fuel_g, fuel_economy_mpg, SOC, SOC-corrected mpg, solve_s),
    RUN/ddp_trajectory.parquet, RUN/ddp.json (with the energy audit) and Fig. 5.2-style plots.
    """

    job = DDPJob(vehicle, cycle, run, design, mode2, charge.value, False if no_engine_off else None, soc_target, end, not no_plots,
                 mode_rule.value if mode_rule else None, mg1_control.value if mg1_control else None)
    if from_screen is not None:
        if design or mode2:
            raise typer.BadParameter("give either --from-screen or --design/--mode2", param_hint="--from-screen")
        table = ddp_screen_run(job, from_screen, jobs)
        for _, r in table.iterrows():
            verdict = f"{r['soc_corrected_mpg']:.2f} mpg SOC-corrected" if r["feasible"] else _infeasible_text(r["infeasibility"])
            typer.echo(f"{r['design']:<12} {str(r['mode2'] or ''):<12} {verdict}")
        typer.echo(f"wrote {run / 'ddp.parquet'} and .csv")
        if not len(table) or not table["feasible"].any():
            why = f"no survivors in {from_screen / 'mode-shift.parquet'}" if not len(table) else f"all {len(table)} survivors are infeasible"
            typer.echo(f"error: nothing benchmarked: {why} (exit code {EXIT_NOTHING_BENCHMARKED})", err=True)
            raise typer.Exit(EXIT_NOTHING_BENCHMARKED)
        return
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
               f"SOC-corrected {s['soc_corrected_mpg']:.2f} mpg" + (f" (thesis interpolation {s['interpolated_mpg']:.2f})" if s["charge_sustaining"] == "interpolate" else ""))
    typer.echo(f"SOC correction: {s['soc_correction']}")
    a = s["audit"]
    typer.echo(f"energy audit: mechanical imbalance {a['mechanical_imbalance_relative']:.1e} (tolerance {a['tolerance_relative']:.0e})")
    typer.echo(f"wrote {run / 'ddp.parquet'}, ddp_trajectory.parquet, ddp.json ({s['solve_s']:.1f} s)")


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
    """The main job on a config: enumerate the design space, every configured screening stage, then the DDP benchmark of the survivors.

    Paths in the config are taken from its folder; every value is checked before the first stage
    writes. For one design use `splitsearch simulate` (rule-based, forward) or `splitsearch ddp`
    (the DP optimum); they write to results/simulate and results/ddp unless --run says otherwise.
    """

    cfg = load_main_config(config)
    run = Path(cfg.run.dir)
    _, summary = enumerate_run(run, cfg.search.pgs)
    typer.echo(f"enumerate   {summary['total_found']:>5} designs (thesis Eq. 4.5: {summary['thesis_total']})")

    stages = [s for s in STAGE_NAMES if s in cfg.search.stages]
    previous = "enumerate"
    for stage in stages:
        table, info = screen_run(run, stage, cfg.run.jobs, Path(cfg.search.criteria), previous if previous != PREVIOUS[stage] else None)
        typer.echo(f"{stage:<17} in {info['in']:>5}  passed {info['passed']:>5}  ({info['seconds']:.2f} s)")
        previous = stage
    if cfg.ddp.enabled and "mode-shift" in stages:

        b = cfg.ddp
        job = DDPJob(Path(b.vehicle), b.cycle, run, charge=b.charge, engine_off=b.engine_off, end_s=b.end_s, grid_steps=dict(b.grid_steps))
        table = ddp_screen_run(job, run, cfg.run.jobs)
        if not len(table):
            typer.echo("ddp               no screening survivors to benchmark")
        for _, r in table.iterrows():
            verdict = f"{r['soc_corrected_mpg']:.2f} mpg SOC-corrected ({r['solve_s']:.0f} s)" if r["feasible"] else _infeasible_text(r["infeasibility"])
            typer.echo(f"ddp               {r['design']} / {r['mode2']}: {verdict}")
    typer.echo(f"results in {run}/ (summary.json, funnel.png, *.parquet, *.csv)")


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
    except MemoryError as exc:  # past the memory guard (a raised --memory-limit): still one line
        typer.echo(f"error: out of memory: {exc or 'allocation failed'}; use coarser grids or a lower --memory-limit", err=True)
        return 2
    except Exception as exc:
        # Usage errors (unknown option, bad value) come from typer's bundled click: duck-typed
        # so this works whichever click typer ships.
        if getattr(exc, "exit_code", None) == 2 and hasattr(exc, "format_message"):
            if not exc.format_message():  # no arguments at all: help was printed
                return 2
            ctx = getattr(exc, "ctx", None)
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            typer.echo(f"error: {exc.format_message().replace('Value error, ', '')}{hint}", err=True)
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
