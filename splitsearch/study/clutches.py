"""Library twins of the clutch commands: ``splitsearch modes`` and ``splitsearch screen --stage clutches``.

Files go through :mod:`splitsearch.study.report` (atomic writes): ``modes.{parquet,csv}`` (one row
per clutch state of every clutched design), ``clutched.{parquet,csv}`` (one row per clutched
design) and the counts under ``summary.json["clutches"]``.
"""

from __future__ import annotations

import time
from pathlib import Path

from pydantic import Field

from splitsearch.config import GEAR_RATIO_RULE, Strict, gear_ratio_ok, load_model
from splitsearch.design.clutch import Topology
from splitsearch.errors import ConfigError, DesignCodeError
from splitsearch.parallel import make_runner
from splitsearch.screen.clutches import MAX_CLUTCHES, clutches_stage, stage_counts
from splitsearch.screen.criteria import load_criteria
from splitsearch.screen.mechanical_point import mechanical_point_stage
from splitsearch.screen.mode_shift import mode_shift_stage
from splitsearch.study import report


class TopologyFile(Strict):
    """A clutched topology in a TOML file (``splitsearch modes --file``): the same as the command line."""

    code: str = Field(description="design code of the permanent connections, e.g. 'C0 0C S0 RS'")
    clutches: list[str] = Field(default_factory=list, description="clutch terms A-B, e.g. ['R2-G', 'R2-MG1']")
    gear_ratios: list[float] = Field(default_factory=lambda: [2.0, 2.0], min_length=1, description="K = R/S per PG")
    name: str = ""
    source: str = ""


def load_topology(path: Path) -> tuple[Topology, list[float], TopologyFile]:
    """A topology file, validated (unknown keys rejected; a bad clutch term names the file)."""
    spec = load_model(Path(path), TopologyFile)
    try:
        return Topology.parse(spec.code, spec.clutches), list(spec.gear_ratios), spec
    except DesignCodeError as exc:
        raise DesignCodeError(f"{path}: {exc}") from None


def describe_modes(topo: Topology, ratios: list[float]) -> list[dict]:
    """What ``splitsearch modes`` prints: one record per clutch state (Mode.to_dict)."""
    if len(ratios) < topo.n_pgs:
        raise ConfigError(f"--k: {topo.n_pgs} gear ratio(s) needed, got {len(ratios)}")
    if not all(gear_ratio_ok(k) for k in ratios):
        raise ConfigError(f"--k {ratios}: every gear ratio K must be {GEAR_RATIO_RULE}")
    return [m.to_dict() for m in topo.modes(ratios)]


def thesis_shift_survivors(rank_table, criteria, runner) -> list[dict]:
    """The thesis's mode-shift result (section 4.3) on the same designs: the rank survivors that
    pass the mode-shift stage (its mechanical-point stage first), with their second modes."""
    base = rank_table[["design_id", "design", "kind"]].reset_index(drop=True)
    mp = mechanical_point_stage(base, criteria, runner)
    shifted = mode_shift_stage(mp[mp["passed"]][["design_id", "design", "kind"]].reset_index(drop=True), criteria, runner)
    return [{"design": r["design"], "mode2": r["mode2"], "published": r["published"]} for _, r in shifted[shifted["passed"]].iterrows()]


def clutches_run(run_dir: Path, jobs: int = 1, config: Path | None = None, max_clutches: int | None = None) -> dict:
    """The clutch-placement search on the rank survivors of ``run_dir`` (needs rank.parquet)."""
    runner = make_runner(jobs)
    max_clutches = MAX_CLUTCHES if max_clutches is None else max_clutches
    if max_clutches not in (1, 2):
        raise ConfigError(f"max_clutches = {max_clutches}: allowed 1 (brakes only) or 2 (a brake and one clutch)")
    criteria = load_criteria(config)
    rank = report.read_table(run_dir, "rank", hint=f"run `splitsearch screen --stage rank --run {run_dir}` first")
    survivors = rank[rank["passed"]].reset_index(drop=True)
    start = time.perf_counter()
    clutched, modes = clutches_stage(survivors, criteria, runner, max_clutches=max_clutches)
    search_s = time.perf_counter() - start
    info = stage_counts(clutched, len(survivors), modes)
    thesis = thesis_shift_survivors(survivors, criteria, runner)
    passed = clutched[clutched["passed"]]
    for entry in thesis:
        rows = passed[passed["design"] == entry["design"]]
        match = [r for _, r in rows.iterrows() if _has_mode(modes, r, entry["mode2"])]
        entry["clutched"] = [r["topology"] for r in match]
    info.update(
        max_clutches=max_clutches, gear_ratios_K=criteria.gear_ratios, criteria_hash=criteria.digest(),
        thesis_mode_shift=thesis, seconds=round(search_s, 3), seconds_total=round(time.perf_counter() - start, 3), jobs=jobs,
    )
    info["from"] = "rank"
    report.write_table(modes, run_dir, "modes")
    report.write_table(clutched, run_dir, "clutched")
    report.update_summary(run_dir, "clutches", info)
    return info


def _has_mode(modes, row, mode_code: str) -> bool:
    mine = modes[(modes["design"] == row["design"]) & (modes["placement"] == row["clutches"])]
    return mode_code in set(mine["mode_design"])
