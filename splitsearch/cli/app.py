"""The command line's Typer app, shared options and the small helpers every command uses (progress, overrides)."""


from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional, get_args

import typer
from typer.core import TyperCommand, TyperGroup

from splitsearch import __version__, memory
from splitsearch.dp import CHARGE_METHODS
from splitsearch.dp.infeasibility import describe as describe_infeasibility
from splitsearch.design.codes import Design
from splitsearch.errors import ConfigError
from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import DPGridSection
from splitsearch.screen.registry import PREVIOUS, STAGE_NAMES, STEPS
from splitsearch.powertrain.vehicle import load_vehicle_config
from splitsearch.study.report import LOCK_FILE, sole_writer
from splitsearch.study.sweep import apply_overrides

DEFAULT_RUN = Path("results/default")
DEFAULT_SIMULATE_RUN = Path("results/simulate")  # simulate and ddp never overwrite the main job's folder by default
DEFAULT_DDP_RUN = Path("results/ddp")
EXIT_NOTHING_BENCHMARKED = 3  # ddp --from-screen: no survivor, or none feasible; estimate --from-screen: no survivor
DEFAULT_CONFIG = Path("configs/default.toml")

class _QuietHelp:
    """The automatic --help flag without a "<bool>" metavar in the help text (as our own flags)."""

    def get_help_option(self, ctx):
        option = super().get_help_option(ctx)
        if option is not None:
            option.metavar = ""
        return option


class Group(_QuietHelp, TyperGroup):
    pass


class Command(_QuietHelp, TyperCommand):
    pass


app = typer.Typer(
    name="splitsearch",
    cls=Group,
    help=(
        "Search the design space of planetary-gear power-split hybrid powertrains (after J. Liu, 2007): "
        "enumerate every two-PG design, screen it in stages, inspect one design (show), simulate a vehicle "
        "with any design over a drive cycle (simulate, with rule-based, ECMS or SDP control), benchmark its "
        "best fuel economy by dynamic programming (ddp), estimate it in milliseconds to rank many designs (estimate), "
        "compare the controllers (compare), sweep MG sizes "
        "and gear ratios (sweep), and the clutched topologies (modes). 'run' does the main job from a "
        "config: the design study from enumeration to benchmarked finalists. Exit codes: 0 ok, 2 bad input "
        "(one error: line), 3 ddp/estimate --from-screen had no survivor (or ddp benchmarked nothing), 1 internal error."
    ),
    rich_markup_mode="markdown",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


# choices from the stage registry (splitsearch.screen.registry); "clutches" (the clutch-placement
# search, issue 15) runs on its own, it is not part of "all"
Stage = Enum("Stage", {name.replace("-", "_"): name for name in (*STAGE_NAMES, "all", "clutches")}, type=str)
FromStep = Enum("FromStep", {name.replace("-", "_"): name for name in STEPS}, type=str)  # any stage's table (the main job runs drivability after mode-shift)
# choices of the [ddp] section's Literal fields and of the charge-sustaining methods
ModeRule = Enum("ModeRule", {v: v for v in get_args(DPGridSection.model_fields["mode_rule"].annotation)}, type=str)
MG1Control = Enum("MG1Control", {v: v for v in get_args(DPGridSection.model_fields["mg1_control"].annotation)}, type=str)
Charge = Enum("Charge", {v: v for v in CHARGE_METHODS}, type=str)


def run_folder(value) -> Path:
    """``--run``'s parser: a folder path, not empty (an empty one wrote into the current folder; ``--run .`` says so)."""
    if isinstance(value, Path):
        return value
    if not str(value).strip():
        raise typer.BadParameter("an empty path: give a folder (--run . for the current one)")
    return Path(value)


RunOption = Annotated[
    Path,
    typer.Option("--run", help="Run folder: tables, summary.json and plots go here.", show_default=True, parser=run_folder),
]
VehicleOption = Annotated[Path, typer.Option("--vehicle", help="Vehicle config (TOML), e.g. configs/prius_ths.toml; its \\[ddp] section holds the DP grids.")]
CycleOption = Annotated[str, typer.Option("--cycle", help=f"Shipped cycle name ({', '.join(cycles.names())}) or a CSV file with columns time_s,speed_mps.")]
DesignOption = Annotated[Optional[str], typer.Option("--design", help="Design code; default: the vehicle file's \\[design] code.")]
EndOption = Annotated[Optional[float], typer.Option("--end", help="Stop the cycle at this time in s (e.g. the first 125 s).")]
NoPlotsOption = Annotated[bool, typer.Option("--no-plots", metavar="", help="Skip the PNG plots.")]
K1Option = Annotated[Optional[float], typer.Option("--k1", help="Override PG1's ratio K = R/S (Eq. 5.13; > 1).")]
K2Option = Annotated[Optional[float], typer.Option("--k2", help="Override PG2's ratio K = R/S (> 1).")]
K3Option = Annotated[Optional[float], typer.Option("--k3", help=(
    "Override PG3's ratio K (three-PG designs). The ratios apply in the order of the code as given; "
    "a design with more PGs than the vehicle file's \\[design] gear_ratios uses the last one for the rest, as screen and show."))]
Mg1KwOption = Annotated[Optional[float], typer.Option("--mg1-kw", help="Override MG1's rated power in kW (the map is torque-scaled).")]
Mg2KwOption = Annotated[Optional[float], typer.Option("--mg2-kw", help="Override MG2's rated power in kW.")]
BatteryRuleOption = Annotated[str, typer.Option("--battery-rule", help=(
    "With --mg1-kw/--mg2-kw: carry-mg-power (fewest parallel strings whose charge and discharge limits carry MG1 + MG2 "
    "rated power over the SOC window; pack mass counted) or fixed (the vehicle file's pack)."))]
JobsOption = Annotated[
    int,
    typer.Option("--jobs", "-j", min=-1, metavar="N", help="Parallel workers (1: sequential, -1: all cores). Results do not depend on it."),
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
    memory.memory_limit_bytes()  # a malformed SPLITSEARCH_MEMORY_LIMIT_GB is refused by every command, not only by those that estimate memory


def _overridden(vehicle: Path, k1, k2, mg1_kw, mg2_kw, battery_rule, k3=None, design: str | None = None):
    """The vehicle file, or its config with the --k1/--k2/--k3/--mg1-kw/--mg2-kw overrides (the sweep's rule).
    A ratio given for a PG the design (``design``, else the vehicle file's) does not have is an error,
    not ignored."""
    if all(v is None for v in (k1, k2, k3, mg1_kw, mg2_kw)):
        return vehicle
    config = load_vehicle_config(vehicle)
    code = design or config.design.code
    if code:
        n_pgs = Design.parse(code).n_pgs
        for j, (name, value) in enumerate((("--k1", k1), ("--k2", k2), ("--k3", k3))):
            if value is not None and j >= n_pgs:
                raise ConfigError(f"{name} {value:g}: design {code!r} has {n_pgs} planetary gear{'s' if n_pgs > 1 else ''}, "
                                  f"so only {', '.join(f'--k{i + 1}' for i in range(n_pgs))} {'applies' if n_pgs == 1 else 'apply'}")
    return apply_overrides(config, k1, k2, mg1_kw, mg2_kw, battery_rule, k3)


def _previous(stage: str) -> str:

    return PREVIOUS.get(stage, "")


def _with_sweep_progress(work, interval_s: float = 10.0, first_s: float = 30.0):
    """A bar with points done, failed and the ETA on a terminal; else one line on stderr every
    ``interval_s`` (and when the last point is done), so a log or a CI job sees the sweep move, and
    while no point finishes a line every ``interval_s`` from ``first_s`` on (later than a scheduler
    that does not answer is refused, whose one error line stays the only one)."""
    if not sys.stderr.isatty():
        every, first, last, lock, stop = _Every(interval_s), [], [], threading.Lock(), threading.Event()

        def emit(done, failed, total):
            rate = (done - first[0]) / max(every.elapsed_s, 1e-9)
            eta = f", ETA {_duration((total - done) / rate)}" if 0 < done < total and rate > 0 else ""
            print(f"sweep: {done}/{total} points, {failed} failed, elapsed {_duration(every.elapsed_s)}{eta}", file=sys.stderr, flush=True)

        def line(done, failed, total):
            with lock:
                first[:] = first or [done]  # points found done on resume say nothing of the speed
                last[:] = [done, failed, total]
                if every.due(final=done >= total):
                    emit(done, failed, total)

        def heartbeat():  # a point can take minutes: a line while none finishes (the README's promise to a log)
            wait = first_s
            while not stop.wait(wait):
                wait = interval_s
                with lock:
                    if last and last[0] < last[2] and every.due():
                        emit(*last)

        threading.Thread(target=heartbeat, daemon=True, name="sweep-progress").start()
        try:
            return work(line)
        finally:
            stop.set()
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
    return f"cannot follow the cycle: {describe_infeasibility(json.loads(diagnosis_json))}"


def _status(label: str):
    """A spinner on a terminal (quiet when stderr is not a terminal, e.g. in CI)."""

    if not sys.stderr.isatty():
        return contextlib.nullcontext()
    from rich.console import Console

    return Console(stderr=True).status(label)


def _with_progress(label: str, work, interval_s: float = 30.0):
    """Run ``work(progress)`` with a progress bar on a terminal; else one line on stderr every
    ``interval_s`` ("label: 40 %, elapsed 1:05"), so a long DDP or comparison in a log is not silent."""
    if not sys.stderr.isatty():
        every = _Every(interval_s)

        def line(fraction):
            if every.due():
                print(f"{label}: {100 * fraction:.0f} %, elapsed {_duration(every.elapsed_s)}", file=sys.stderr, flush=True)

        return work(line)
    from rich.progress import Progress

    with Progress(transient=True) as bar:
        task = bar.add_task(label, total=1.0)
        return work(lambda fraction: bar.update(task, completed=fraction))




@contextlib.contextmanager
def _not_during_a_main_job(run: Path):
    """A stage run by hand into a folder where a main job runs is refused (it would commit between
    the job's own stages; :func:`splitsearch.study.report.sole_writer`, the main job's lock)."""
    if not (Path(run) / LOCK_FILE).is_file():  # no main job has run there: none runs now, and a failed stage leaves no lock file
        yield
        return
    with sole_writer(Path(run), "main job or stage", instead="use another --run"):
        yield


class _Every:
    """Off a terminal, the progress printers' pace: a line at most every ``interval_s`` (and always the last)."""

    def __init__(self, interval_s: float):
        self.start = self.last = time.monotonic()
        self.interval_s = interval_s

    def due(self, final: bool = False) -> bool:
        now = time.monotonic()
        if final or now - self.last >= self.interval_s:
            self.last = now
            return True
        return False

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self.start


def _duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else f"{seconds // 60}:{seconds % 60:02d}"


@contextlib.contextmanager
def _counted(label: str, interval_s: float = 10.0):
    """A counted progress ``update(done, total, label=None)``: done/total, elapsed and ETA, as a bar on a
    terminal, else one line on stderr every ``interval_s`` (and at the end), so a pipe or a log sees it too."""
    state = {"tasks": {}}
    if sys.stderr.isatty():
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("ETA"),
                      TimeRemainingColumn(), transient=True) as bar:
            def update(done, total, name=None):
                key = name or label
                if key not in state["tasks"]:
                    state["tasks"][key] = bar.add_task(key, total=total)
                bar.update(state["tasks"][key], completed=done, total=total)

            yield update
        return

    every = _Every(interval_s)  # off a terminal: the first line after interval_s, the last one always

    def update(done, total, name=None):
        if done and every.due(final=done >= total):
            elapsed = every.elapsed_s
            eta = _duration(elapsed / done * (total - done))
            typer.echo(f"{name or label}: {done}/{total} ({100 * done / max(total, 1):.0f}%), elapsed {_duration(elapsed)}, ETA {eta}", err=True)

    yield update
