"""Commands of the design space and the screening stages: enumerate, screen, modes, show."""


from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from splitsearch.cli.app import Command, DEFAULT_RUN, FromStep, JobsOption, RunOption, Stage, _counted, _not_during_a_main_job, _previous, _status, app
from splitsearch.design.codes import Design
from splitsearch.study.main_job import sized_carried_on, sized_text
from splitsearch.design.clutch import Topology
from splitsearch.config import GEAR_RATIO_RULE, gear_ratio_ok, ratios_for
from splitsearch.errors import ConfigError
from splitsearch.screen.registry import STAGE_NAMES
from splitsearch.study.pipeline import describe_design, enumerate_run, screen_run
from splitsearch.study.plots import plot_design
from splitsearch.study.clutches import clutches_run, describe_modes, load_topology
from splitsearch.study.report import check_plot_path, prepare_run_dir, read_summary




@app.command("enumerate", cls=Command)
def enumerate_cli(
    pgs: Annotated[int, typer.Option("--pgs", help="Number of planetary gears: 2 (the thesis's space) or 3.")] = 2,
    run: RunOption = DEFAULT_RUN,
):
    """Enumerate every design with PGS planetary gears (thesis section 4.1).

    Writes RUN/enumerate.parquet and RUN/enumerate.csv (design_id, design code, kind, mirror code,
    D matrix) and the count per class, reconciled with the thesis's 1152, in RUN/summary.json.

    --pgs 3: every three-PG design of permanent connections (one free-rolling shaft, Rule 5; PG
    orders are one design), with the rank stage run at once: two DOF for generic gear ratios and
    the power split (no series design), decided exactly. Writes RUN/enumerate.* and RUN/rank.*
    and the counts per step in RUN/summary.json; continue with `screen --stage mechanical-point
    --from rank` or `screen --stage drivability`.
    """

    with _not_during_a_main_job(run):
        table, summary = enumerate_run(run, pgs)
    if pgs == 3:
        for step, count in summary["steps"].items():
            typer.echo(f"{step:<36} {count:>7}")
        typer.echo(f"{'two-DOF (generic K)':<36} {summary['two_dof']:>7}")
        typer.echo(f"{'power split (not series)':<36} {summary['power_split']:>7}")
        typer.echo(f"wrote {run / 'enumerate.parquet'}, {run / 'rank.parquet'} and .csv ({summary['seconds']['total_with_writing']:.2f} s)")
        return
    for kind, count in summary["found"].items():
        typer.echo(f"{kind:<12} {count:>5}")
    typer.echo(f"{'total':<12} {summary['total_found']:>5}   (thesis Eq. 4.5: {summary['thesis_total']})")
    typer.echo(f"wrote {run / 'enumerate.parquet'} and .csv ({summary['seconds']:.2f} s)")


@app.command("screen", cls=Command)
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
    if stage is Stage.clutches:
        with _not_during_a_main_job(run):
            return _screen_clutches(run, jobs, config, from_step)

    with _counted(f"screening: {stage.value}") as update:
        def progress(name, done, total, source):
            if not done:  # a stage starts: how many designs, from which table
                typer.echo(f"{name}: {total} designs from {source}")
            update(done, total, name)

        start = time.perf_counter()
        with _not_during_a_main_job(run):
            table, info = screen_run(run, stage.value, jobs, config, from_step.value if from_step else None, progress)
        seconds = time.perf_counter() - start  # every stage run (info: the last one's)

    summary = read_summary(run)
    rows = summary.get("funnel", [])
    typer.echo(f"{'step':<18}{'in':>6}{'passed':>8}")
    for row in rows:
        typer.echo(f"{row['stage']:<18}{row['in']:>6}{row['passed']:>8}" + (f"   (from {row['from']})" if row.get("from") and row["stage"] != "rank" and row["from"] != _previous(row["stage"]) else "")
                   + (sized_text(summary.get(row["stage"], {})) if row["stage"] == "drivability" else ""))
    if stage.value in ("all", "drivability") and drivability_hint(summary):
        typer.echo(drivability_hint(summary))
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
    tables = f"{run / (last + '.parquet')} and .csv" if stage.value != "all" else \
        f"{run}/: " + ", ".join(f"{name}.parquet" for name in STAGE_NAMES) + " and their .csv"
    typer.echo(f"wrote {tables}, summary.json, funnel.png ({seconds:.2f} s, jobs={jobs})")


def drivability_hint(summary: dict) -> str:
    """Where the designs go when none passes drivability at the vehicle file's machines but some do
    once sized (the thesis's order empties the funnel there; the main job carries them on); else ""."""
    drv = summary.get("drivability", {})
    if not sized_carried_on(drv):
        return ""
    return (f"none passes drivability at the vehicle file's machines; {drv['sized']} do with sized ones: `splitsearch run` "
            "carries those on at their ratings (README: the main job)")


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


@app.command("modes", cls=Command)
def modes_cli(
    code: Annotated[Optional[str], typer.Argument(help="Design code of the permanent connections, e.g. 'C0 0C S0 RS' (quote it).")] = None,
    clutch: Annotated[Optional[list[str]], typer.Option("--clutch", help="A clutch A-B (repeatable): nodes S1 C1 R1 S2 ..., engine, output, MG1, MG2, G (ground).")] = None,
    k1: Annotated[Optional[float], typer.Option("--k1", help="Gear ratio K = R/S of PG1 (default 2).")] = None,
    k2: Annotated[Optional[float], typer.Option("--k2", help="Gear ratio K of PG2 (default 2).")] = None,
    k: Annotated[Optional[list[float]], typer.Option("--k", help="Gear ratios K, one per PG, repeated in PG order (instead of --k1/--k2).")] = None,
    file: Annotated[Optional[Path], typer.Option("--file", help="A topology file (TOML: code, clutches, gear_ratios) instead of CODE/--clutch.")] = None,
    as_json: Annotated[bool, typer.Option("--json", metavar="", help="Print JSON: one object per clutch state.")] = False,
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
        if len(ratios) != max(topo.n_pgs, 1):  # more than the PGs used to be dropped silently
            raise ConfigError(f"--k: {topo.n_pgs} gear ratio(s) needed, one per PG, got {len(ratios)}")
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


@app.command("show", cls=Command)
def show_cli(
    code: Annotated[str, typer.Argument(help="Design code, e.g. 'C0 0C S0 RS' (quote it).")],
    k1: Annotated[float, typer.Option("--k1", help="Gear ratio K = R/S of PG1.")] = 2.0,
    k2: Annotated[float, typer.Option("--k2", help="Gear ratio K of PG2.")] = 2.0,
    k3: Annotated[Optional[float], typer.Option("--k3", help="Gear ratio K of PG3 (three-PG designs); default: --k2 (the last K repeated, as screen and estimate).")] = None,
    as_json: Annotated[bool, typer.Option("--json", metavar="", help="Print JSON for scripts.")] = False,
    plot: Annotated[bool, typer.Option("--plot", metavar="", help="Draw the lever diagram and MG speed/torque/power vs ratio (PNG).")] = False,
    mode2: Annotated[Optional[str], typer.Option("--mode2", help="A second mode to plot beside the first.")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="Where --plot writes its PNG (giving it implies --plot). [default: results/show.png]")] = None,
):
    """Print a design's D matrix, kinematic relations (Eqs. 4.8/4.9) and mechanical points.

    Mechanical points are the engine/output speed ratios with MG1 or MG2 at standstill, computed
    exactly at the given gear ratios.
    """

    for name, value in (("--k1", k1), ("--k2", k2), ("--k3", k3)):
        if value is not None and not gear_ratio_ok(value):
            raise ConfigError(f"{name} {value:g}: must be {GEAR_RATIO_RULE}")
    first, second = Design.parse(code), (Design.parse(mode2) if mode2 else None)
    if k3 is not None and max(first.n_pgs, second.n_pgs if second else 0) < 3:  # it used to be dropped silently
        raise ConfigError(f"--k3 {k3:g}: the design has {first.n_pgs} PGs (--k3 is PG3's ratio)")
    k3 = ratios_for([k1, k2], 3)[2] if k3 is None else k3
    plot = plot or out is not None  # a PNG path asked for is a plot asked for
    out = out if out is not None else Path("results/show.png")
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
