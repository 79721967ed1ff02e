"""The fuel estimator command: ``splitsearch estimate`` (issue 16, item 4)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from splitsearch.cli.app import (EXIT_NOTHING_BENCHMARKED, run_folder, BatteryRuleOption, Command, DesignOption, EndOption, JobsOption, K1Option,
                                 K2Option, K3Option, Mg1KwOption, Mg2KwOption, NoPlotsOption, VehicleOption, _counted, _overridden, app)
from splitsearch.screen.registry import STAGE_NAMES
from splitsearch.study.estimate_options import DEFAULT_ENGINE_SPEED_STEP_RPM, DEFAULT_MG1_TORQUE_STEP_NM, DEFAULT_THROTTLE_STEP
from splitsearch.study.estimate_run import EstimateJob, estimate_run, last_stage


@app.command("estimate", cls=Command)
def estimate_cli(
    vehicle: VehicleOption,
    cycles: Annotated[str, typer.Option("--cycles", help="Comma-separated shipped cycles or CSV files, e.g. FTP75,HWFET.")] = "FTP75",
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design (both modes' options at every step).")] = None,
    from_screen: Annotated[Optional[Path], typer.Option("--from-screen", help="Estimate every survivor of this screening run folder's --from-stage table.")] = None,
    from_stage: Annotated[Optional[str], typer.Option("--from-stage", help=(
        f"With --from-screen: the stage table whose survivors to estimate ({', '.join(STAGE_NAMES)}); default: the last of them in the folder."))] = None,
    engine_speed_step: Annotated[float, typer.Option("--engine-speed-step-rpm", metavar="RPM", help="Engine-speed grid step over the \\[ddp] range (rpm).")] = DEFAULT_ENGINE_SPEED_STEP_RPM,
    throttle_step: Annotated[float, typer.Option("--throttle-step", help="Throttle grid step over \\[ddp] throttle (0-1).")] = DEFAULT_THROTTLE_STEP,
    mg1_torque_step: Annotated[float, typer.Option("--mg1-torque-step-nm", help="Engine off: the torque grid step over the \\[ddp] MG1 range (N·m), for MG1 given (MG2 solved) and MG2 given (MG1 solved).")] = DEFAULT_MG1_TORQUE_STEP_NM,
    no_engine_off: Annotated[bool, typer.Option("--no-engine-off", metavar="", help="No engine-off options (default: as the \\[ddp] section).")] = False,
    soc_start: Annotated[Optional[float], typer.Option("--soc-start", help="Start (and target) SOC; default as the DDP: \\[ddp] soc_final or the battery's initial SOC.")] = None,
    end: EndOption = None,
    k1: K1Option = None,
    k2: K2Option = None,
    k3: K3Option = None,
    mg1_kw: Mg1KwOption = None,
    mg2_kw: Mg2KwOption = None,
    battery_rule: BatteryRuleOption = "carry-mg-power",
    jobs: JobsOption = 1,
    run: Annotated[Path, typer.Option("--run", help=(
        "Run folder: estimate.parquet/.csv/.json, the trajectories and plots go here (an earlier estimate's files in it are replaced)."),
        show_default=True, parser=run_folder)] = Path("results/estimate"),
    no_plots: NoPlotsOption = False,
):
    """Near-optimal fuel estimate without dynamic programming, for ranking designs (in the spirit of PEARS).

    Per step of the cycle, every feasible operating point of the design (engine speed x throttle,
    or engine off with either MG's torque given, or the brake alone) through the same step model and
    limits as the DDP, quasi-static (no engine dynamics; an engine-speed jump between steps pays its
    kinetic energy from the battery; a dual-mode design holds one mode between the step boundaries
    where a synchronous shift is possible); one
    equivalence factor for the whole cycle, found by bisection so that the battery ends where it
    started; fuel, mpg and SOC-corrected mpg as the DDP reports them. Milliseconds per design and
    cycle (the DDP takes minutes); not a bound: against the DDP it is typically within 1-2 % of the
    SOC-corrected mpg, on either side (README: Fuel estimate), so use it to rank and `splitsearch ddp` for the answer.

    Writes RUN/estimate.parquet and .csv (one row per design and cycle; the design under its canonical code
    and id, as the enumerate table's, with design_as_given where the code given differs), RUN/estimate.json
    (the summaries) and, for one design, RUN/estimate_trajectory_CYCLE.parquet (one row per step),
    RUN/estimate_CYCLE_trace.png and RUN/estimate_CYCLE_engine_map.png; the estimate files of an earlier
    run in RUN are replaced. Gear ratios: the vehicle file's \\[design] gear_ratios with --k1/--k2/--k3,
    in the order of the code as given; a design with more PGs than ratios uses the last one for the
    rest (as screen and show). Exit 0 with the table written even when no design is feasible (a
    result: the reasons are in it); exit 3 when --from-screen has no survivors.
    """
    names = tuple(c.strip() for c in cycles.split(",") if c.strip())
    if from_screen is not None:
        if design or mode2:
            raise typer.BadParameter("give either --from-screen or --design/--mode2", param_hint="--from-screen")
        if any(v is not None for v in (k1, k2, k3)):  # ratings apply to every survivor alike; a survivor's ratios are its own
            raise typer.BadParameter("--k1/--k2/--k3 apply to one design: not with --from-screen (--mg1-kw/--mg2-kw rate every survivor)",
                                     param_hint="--from-screen")
        if from_stage is None:
            from_stage = last_stage(from_screen)
            typer.echo(f"estimating the survivors of {from_stage} (the last stage in {from_screen})")
    elif from_stage is not None:
        raise typer.BadParameter("applies to --from-screen only", param_hint="--from-stage")
    job = EstimateJob(_overridden(vehicle, k1, k2, mg1_kw, mg2_kw, battery_rule, k3, design=design), names, run, design, mode2, soc_start, end,
                      engine_speed_step, throttle_step, mg1_torque_step, False if no_engine_off else None, plots=not no_plots)
    with _counted("estimating") as update:
        table = estimate_run(job, from_screen, jobs, update if from_screen is not None else None, from_stage)
    for _, r in table.iterrows():
        typer.echo(_line(r))
    written = table.attrs.get("written", [])
    typer.echo("wrote " + ", ".join(str(p) for p in written))
    if not len(table):
        typer.echo(f"nothing estimated: no survivors in {from_screen / from_stage}.parquet", err=True)
        raise typer.Exit(EXIT_NOTHING_BENCHMARKED)
    if not table["feasible"].any():
        common = table["reason"].fillna("").str.split(":").str[0].value_counts()
        typer.echo(f"no design is feasible on any cycle: {len(table)} row(s), most often '{common.index[0]}' ({int(common.iloc[0])}); "
                   f"the reasons are above and in {run / 'estimate.csv'}")


def _line(r) -> str:
    """One printed line per design and cycle: the canonical code (and the code as given), the verdict, the time."""
    name = f"{r['design']}" + (f" / {r['mode2']}" if r["mode2"] else "") + (f" (given as {r['design_as_given']})" if r.get("design_as_given") else "")
    if r["feasible"] and not (r.get("distance_m") or 0) > 0:
        verdict = f"no distance driven: no fuel economy (fuel {r['fuel_g']:.1f} g, SOC {r['soc_start']:.3f} -> {r['soc_end']:.3f})"
    elif r["feasible"]:
        verdict = (f"{r['soc_corrected_mpg']:.2f} mpg SOC-corrected ({r['fuel_economy_mpg']:.2f} raw, SOC {r['soc_start']:.3f} -> {r['soc_end']:.3f}), "
                   f"equivalence factor {r['equivalence_factor']:.3f}")
    else:
        verdict = f"infeasible: {r['reason']}"
    seconds = r["seconds"] if isinstance(r["seconds"], (int, float)) and r["seconds"] == r["seconds"] else 0.0
    return f"{name} | {r['cycle']} | {verdict} | {1000 * seconds:.0f} ms"
