"""The fuel estimator command: ``splitsearch estimate`` (issue 16, item 4)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from splitsearch.cli.app import (EXIT_NOTHING_BENCHMARKED, BatteryRuleOption, Command, DesignOption, EndOption, JobsOption, K1Option,
                                 K2Option, Mg1KwOption, Mg2KwOption, NoPlotsOption, RunOption, VehicleOption, _overridden, _with_progress, app)
from splitsearch.screen.registry import STAGE_NAMES
from splitsearch.study.estimate_options import DEFAULT_ENGINE_SPEED_STEP_RPM, DEFAULT_MG1_TORQUE_STEP_NM, DEFAULT_THROTTLE_STEP
from splitsearch.study.estimate_run import EstimateJob, estimate_run


@app.command("estimate", cls=Command)
def estimate_cli(
    vehicle: VehicleOption,
    cycles: Annotated[str, typer.Option("--cycles", help="Comma-separated shipped cycles or CSV files, e.g. FTP75,HWFET.")] = "FTP75",
    design: DesignOption = None,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="Second-mode code of a dual-mode design (both modes' options at every step).")] = None,
    from_screen: Annotated[Optional[Path], typer.Option("--from-screen", help="Estimate every survivor of this screening run folder's --from-stage table.")] = None,
    from_stage: Annotated[str, typer.Option("--from-stage", help=f"With --from-screen: the stage table whose survivors to estimate ({', '.join(STAGE_NAMES)}).")] = "mode-shift",
    engine_speed_step: Annotated[float, typer.Option("--engine-speed-step-rpm", help="Engine-speed grid step over the \\[ddp] range (rpm).")] = DEFAULT_ENGINE_SPEED_STEP_RPM,
    throttle_step: Annotated[float, typer.Option("--throttle-step", help="Throttle grid step over \\[ddp] throttle (0-1).")] = DEFAULT_THROTTLE_STEP,
    mg1_torque_step: Annotated[float, typer.Option("--mg1-torque-step-nm", help="Engine off: the torque grid step over the \\[ddp] MG1 range (N·m), for MG1 given (MG2 solved) and MG2 given (MG1 solved).")] = DEFAULT_MG1_TORQUE_STEP_NM,
    no_engine_off: Annotated[bool, typer.Option("--no-engine-off", metavar="", help="No engine-off options (default: as the \\[ddp] section).")] = False,
    soc_start: Annotated[Optional[float], typer.Option("--soc-start", help="Start (and target) SOC; default as the DDP: \\[ddp] soc_final or the battery's initial SOC.")] = None,
    end: EndOption = None,
    k1: K1Option = None,
    k2: K2Option = None,
    mg1_kw: Mg1KwOption = None,
    mg2_kw: Mg2KwOption = None,
    battery_rule: BatteryRuleOption = "carry-mg-power",
    jobs: JobsOption = 1,
    run: RunOption = Path("results/estimate"),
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
    cycle (the DDP takes minutes); optimistic, so use it to rank and `splitsearch ddp` for the answer.

    Writes RUN/estimate.parquet and .csv (one row per design and cycle), RUN/estimate.json (the
    summaries) and, for one design, RUN/estimate_trajectory_CYCLE.parquet (one row per step) and
    RUN/estimate_CYCLE_trace.png, RUN/estimate_CYCLE_engine_map.png.
    """
    names = tuple(c.strip() for c in cycles.split(",") if c.strip())
    if from_screen is not None:
        if design or mode2:
            raise typer.BadParameter("give either --from-screen or --design/--mode2", param_hint="--from-screen")
        if any(v is not None for v in (k1, k2, mg1_kw, mg2_kw)):
            raise typer.BadParameter("--k1/--k2/--mg1-kw/--mg2-kw apply to one design: not with --from-screen", param_hint="--from-screen")
    job = EstimateJob(_overridden(vehicle, k1, k2, mg1_kw, mg2_kw, battery_rule), names, run, design, mode2, soc_start, end,
                      engine_speed_step, throttle_step, mg1_torque_step, False if no_engine_off else None, plots=not no_plots)
    table = _with_progress("estimating", lambda progress: estimate_run(job, from_screen, jobs, (lambda d, n: progress(d / n)) if progress else None, from_stage))
    for _, r in table.iterrows():
        name = f"{r['design']}" + (f" / {r['mode2']}" if r["mode2"] else "")
        verdict = (f"{r['soc_corrected_mpg']:.2f} mpg SOC-corrected ({r['fuel_economy_mpg']:.2f} raw, SOC {r['soc_start']:.3f} -> {r['soc_end']:.3f}), "
                   f"equivalence factor {r['equivalence_factor']:.3f}" if r["feasible"] else f"infeasible: {r['reason']}")
        typer.echo(f"{name} | {r['cycle']} | {verdict} | {1000 * r['seconds']:.0f} ms")
    typer.echo(f"wrote {run / 'estimate.parquet'}, .csv and estimate.json" + ("" if from_screen is not None else ", the per-step trajectories" + ("" if no_plots else " and plots")))
    if not len(table) or not table["feasible"].any():
        why = f"no survivors in {from_screen}" if not len(table) else "no design is feasible on any cycle"
        typer.echo(f"error: nothing estimated: {why}", err=True)
        raise typer.Exit(EXIT_NOTHING_BENCHMARKED if from_screen is not None else 2)
