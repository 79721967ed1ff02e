"""The clutches stage: a search over clutch placements on the rank survivors (beyond section 4.3).

Section 4.3 finds a second mode by moving one grounded node of a power-ratio PG onto an MG
shaft; real products do it with clutches. Here every grounded node of a rank-feasible design
becomes a node with a **brake** (node-G) and, optionally, a **clutch** to one shaft (engine,
output, MG1 or MG2; a clutch to a node that sits on a shaft is the same topology as one to that
shaft), so a design with one grounded node has 5 placements of up to two clutches. Every clutch
state of each clutched design is a mode (:mod:`splitsearch.design.clutch`), classified exactly at
the screening gear ratios. A clutched design passes when it has what a dual-mode vehicle needs:

1. ``launch``: a mode that is input-split (both MGs coupled) with an MP in the launch range, or EV;
2. ``cruise``: a split mode (both MGs coupled) with an MP in the cruise range, or a fixed gear
   whose ratio ω_e/ω_out is in the cruise range (a top gear; Grewe et al.'s 0.5-1);
3. ``shift``: a synchronous change of clutch state from a launch mode to a cruise mode
   (:func:`splitsearch.design.clutch.shift`; both hybrid: with the engine turning).

Designs without a grounded node (every split+split design) get no placement. The base design's
single mode is the brake-engaged state of each placement.
"""

from __future__ import annotations

from fractions import Fraction

import pandas as pd

from splitsearch.design.catalog import TABLE_3_1, identify
from splitsearch.design.clutch import SHAFTS, Topology, shift
from splitsearch.design.codes import NODES, Design
from splitsearch.parallel import Runner, SequentialRunner, chunked, flatten
from splitsearch.screen.criteria import ScreeningCriteria

MAX_CLUTCHES = 2
SPLITS = ("input_split", "compound_split", "output_split")
STEPS = ("in", "launch", "cruise", "shift")
COLUMNS = (
    "placement", "clutches", "topology", "n_clutches", "mode_classes", "launch", "cruise", "passed", "reason",
    "launch_state", "launch_class", "launch_mp", "cruise_state", "cruise_class", "cruise_value", "shift_ratio",
    "clutch_changes", "sync_shifts", "published", "in_table_3_1", "twin",
)
MODE_COLUMNS = ("design_id", "design", "placement", "engaged", "class", "dof", "mode_design", "ratio", "mp_mg1", "mp_mg2", "mgs",
                "class_generic")
# Gear ratios off the usual degeneracies (K1 = K2, K1·K2 = 1, small integers): a mode whose class here
# differs from its class at the screening ratios is degenerate there (like rank.py's singular_when).
GENERIC_RATIOS = (Fraction(37, 13), Fraction(59, 23))


def placements(design: Design, max_clutches: int = MAX_CLUTCHES) -> list[tuple[str, tuple[str, ...]]]:
    """(name, clutch terms) for every placement on a design's grounded nodes: a brake on each,
    and optionally one clutch from it to a shaft, at most ``max_clutches`` clutches in all."""
    grounded = [f"{n}{j + 1}" for j in range(design.n_pgs) for n in NODES if not any(row[j] == n for row in design.rows)]
    if not grounded:
        return []
    options = []
    for node in grounded:
        options.append([(f"brake {node}", (f"{node}-G",))] + [(f"brake {node} + {node}-{s}", (f"{node}-G", f"{node}-{s}")) for s in SHAFTS])
    out = []
    for combo in _product(options):
        terms = tuple(t for _, ts in combo for t in ts)
        if len(terms) <= max_clutches:
            out.append((" ; ".join(name for name, _ in combo), terms))
    return out


def _product(options):
    if not options:
        return [[]]
    return [[first, *rest] for first in options[0] for rest in _product(options[1:])]


def placement_kind(terms: tuple[str, ...]) -> str:
    """A class of placement for the counts: ``brake`` or ``brake+<shaft>``."""
    extra = [t.split("-")[1] for t in terms if not t.endswith("-G")]
    return "brake" + "".join(f"+{s}" for s in extra)


def check_clutched(code: str, terms: tuple[str, ...], criteria: ScreeningCriteria) -> tuple[dict, list[dict]]:
    """The stage's columns for one clutched design, and one record per mode (clutch state)."""
    topo = Topology.parse(code, terms)
    ratios = criteria.gear_ratios
    launch_range, cruise_range = (_exact(r) for r in (criteria.mechanical_point.launch, criteria.mechanical_point.cruise))
    modes = topo.modes(ratios)
    states = topo.states()
    mode_rows = [
        {
            "engaged": " ".join(m.engaged) or "(none)", "class": m.cls, "dof": m.dof, "mode_design": m.design or "",
            "ratio": "" if m.ratio is None else str(m.ratio), "mp_mg1": "" if m.mp_mg1 is None else str(m.mp_mg1),
            "mp_mg2": "" if m.mp_mg2 is None else str(m.mp_mg2), "mgs": m.mgs, "class_generic": g.cls,
        }
        for m, g in zip(modes, topo.modes(GENERIC_RATIOS))
    ]
    launch = {}
    cruise = {}
    for i, m in enumerate(modes):
        if m.cls == "input_split":
            hits = [v for v in m.mps if _within(v, launch_range)]
            if hits:
                launch[i] = max(hits)
        elif m.cls == "ev" and m.mgs >= 1:
            launch[i] = None
        if m.cls in SPLITS:
            hits = [v for v in m.mps if _within(v, cruise_range)]
            if hits:
                cruise[i] = max(hits)
        elif m.cls == "fixed_gear" and _within(m.ratio, cruise_range):
            cruise[i] = m.ratio
    published, in_table = _published(modes)
    shifts = []
    for i in launch:
        for j in cruise:
            if i == j:
                continue
            engine_runs = modes[i].cls != "ev" and modes[j].cls != "ev"
            s = shift(topo, states[i], states[j], ratios, engine_runs)
            if s.synchronous:
                shifts.append((s.changes, -(launch[i] or 0), i, j, s))
    row = {
        "placement": placement_kind(terms), "clutches": " ".join(terms), "topology": topo.text, "n_clutches": len(terms),
        "mode_classes": "|".join(sorted({m.cls for m in modes})), "launch": bool(launch), "cruise": bool(cruise),
        "launch_state": "", "launch_class": "", "launch_mp": "", "cruise_state": "", "cruise_class": "", "cruise_value": "",
        "shift_ratio": "", "clutch_changes": 0, "sync_shifts": len(shifts), "published": published, "in_table_3_1": in_table,
        "twin": _twin_key(topo),
    }
    if not launch:
        return {**row, "passed": False, "reason": "no launch mode (input split with an MP in the launch range, or EV)"}, mode_rows
    if not cruise:
        return {**row, "passed": False, "reason": "no cruise mode (split with an MP in the cruise range, or such a fixed gear)"}, mode_rows
    if not shifts:
        return {**row, "passed": False, "reason": "no synchronous shift from a launch mode to a cruise mode"}, mode_rows
    changes, _, i, j, s = min(shifts, key=lambda t: t[:4])
    row.update(
        passed=True, reason="",
        launch_state=" ".join(modes[i].engaged) or "(none)", launch_class=modes[i].cls, launch_mp="" if launch[i] is None else str(launch[i]),
        cruise_state=" ".join(modes[j].engaged) or "(none)", cruise_class=modes[j].cls, cruise_value=str(cruise[j]),
        shift_ratio="any" if s.ratio is None else str(s.ratio), clutch_changes=changes,
    )
    return row, mode_rows


def _exact(r) -> tuple[Fraction, Fraction]:
    """Range bounds as exact rationals (1.5 stays 3/2), as screen.mechanical_point.in_range does."""
    return Fraction(str(r.low)), Fraction(str(r.high))


def _within(value, bounds) -> bool:
    """Inclusive and exact, like :func:`splitsearch.screen.mechanical_point.in_range`."""
    return value is not None and bounds[0] <= value <= bounds[1]


def _published(modes) -> tuple[str, bool]:
    """Table 3.1 products with modes here (up to relabelling the PGs), as 'name (modes 1 and 2)',
    and whether this clutched design *is* a multi-mode product of Table 3.1 (all its modes here)."""
    found: dict[str, set[int]] = {}
    for m in modes:
        if m.design:
            for published, number in identify(m.design):
                found.setdefault(published.name, set()).add(number)
    names, is_product = [], False
    for p in TABLE_3_1:
        if p.name in found:
            numbers = sorted(found[p.name])
            names.append(f"{p.name} (mode{'s' if len(numbers) > 1 else ''} {' and '.join(map(str, numbers))})")
            is_product |= len(p.modes) > 1 and len(numbers) == len(p.modes)
    return "; ".join(names), is_product


def _twin_key(topo: Topology) -> str:
    """The same key for a clutched design and its MG-relabelled twin (MG1 <-> MG2)."""
    if topo.mg2_on_output:
        return topo.text
    return min(topo.text, topo.mg_swapped().text)


def _run_chunk(item) -> list[tuple[dict, list[dict]]]:
    pairs, criteria_json = item
    criteria = ScreeningCriteria.model_validate_json(criteria_json)
    return [check_clutched(code, terms, criteria) for code, terms in pairs]


def clutches_stage(
    designs: pd.DataFrame, criteria: ScreeningCriteria, runner: Runner | None = None, chunks: int = 16,
    max_clutches: int = MAX_CLUTCHES,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every clutch placement on every design of ``designs`` (needs ``design``, ``design_id``,
    ``kind``): the clutched-design table (one row per placement, :data:`COLUMNS` added) and the
    mode table (one row per clutch state). Row order is the input order; it does not depend on
    the runner."""
    runner = runner or SequentialRunner()
    base = designs.reset_index(drop=True)
    jobs = []
    for idx, code in enumerate(base["design"]):
        for _, terms in placements(Design.parse(code), max_clutches):
            jobs.append((idx, code, terms))
    payload = criteria.model_dump_json()
    results = flatten(runner.map(_run_chunk, [([(c, t) for _, c, t in chunk], payload) for chunk in chunked(jobs, chunks)])) if jobs else []
    rows, mode_rows = [], []
    for (idx, code, terms), (row, modes) in zip(jobs, results):
        keep = {k: base.at[idx, k] for k in ("design_id", "design", "kind") if k in base.columns}
        rows.append({**keep, **row})
        mode_rows.extend({**{k: keep.get(k, "") for k in ("design_id", "design")}, "placement": " ".join(terms), **m} for m in modes)
    clutched = pd.DataFrame(rows, columns=[*[c for c in ("design_id", "design", "kind") if c in base.columns], *COLUMNS])
    if len(clutched):
        clutched["passed"] = clutched["passed"].astype(bool)
    return clutched, pd.DataFrame(mode_rows, columns=MODE_COLUMNS)


def _mode_counts(modes: pd.DataFrame, clutched: pd.DataFrame) -> dict:
    odd = modes[modes["class"] != modes["class_generic"]]
    passed = set(zip(clutched.loc[clutched["passed"], "design"], clutched.loc[clutched["passed"], "clutches"]))
    return {
        "modes": int(len(modes)),
        "modes_by_class": {k: int(v) for k, v in modes["class"].value_counts().sort_index().items()},
        "modes_degenerate_at_K": {f"{a} (generic: {b})": int(len(g)) for (a, b), g in odd.groupby(["class", "class_generic"], sort=True)},
        "passed_with_a_degenerate_mode": int(len({(d, p) for d, p in zip(odd["design"], odd["placement"])} & passed)),
    }


def best(passed: pd.DataFrame, n: int) -> list[dict]:
    """The first ``n`` passing clutched designs, MG-relabelled twins once: hybrid (input-split)
    launch first, then by launch MP (higher first), fewer clutch changes for the shift, more
    synchronous launch/cruise pairs."""
    if not len(passed):
        return []
    frame = passed.assign(
        _hybrid=passed["launch_class"] != "input_split",
        _mp=[-Fraction(v) if v else Fraction(0) for v in passed["launch_mp"]],
        _pairs=-passed["sync_shifts"],
    ).sort_values(["_hybrid", "_mp", "clutch_changes", "_pairs", "topology"], kind="stable")
    frame = frame.drop_duplicates("twin")
    keep = ["topology", "launch_state", "launch_class", "launch_mp", "cruise_state", "cruise_class", "cruise_value",
            "shift_ratio", "clutch_changes", "sync_shifts"]
    return [{k: (int(v) if k in ("clutch_changes", "sync_shifts") else v) for k, v in r.items()} for r in frame[keep].head(n).to_dict(orient="records")]


def stage_counts(clutched: pd.DataFrame, n_designs: int, modes: pd.DataFrame | None = None) -> dict:
    """Counts before and after each step (in, launch, cruise, shift), in all and per placement
    kind, per design kind and per set of mode classes; MG-relabelled twins counted once too; with
    the mode table, the modes per class and those whose class differs at generic gear ratios."""

    def steps(frame):
        launch = frame["launch"]
        cruise = launch & frame["cruise"]
        return {"in": int(len(frame)), "launch": int(launch.sum()), "cruise": int(cruise.sum()), "shift": int(frame["passed"].sum())}

    passed = clutched[clutched["passed"]]
    return {
        "designs_in": n_designs,
        "designs_with_placements": int(clutched["design"].nunique()) if len(clutched) else 0,
        "steps": steps(clutched),
        "by_placement": {k: steps(g) for k, g in clutched.groupby("placement", sort=True)},
        "by_kind": {k: steps(g) for k, g in clutched.groupby("kind", sort=True)} if "kind" in clutched else {},
        "by_mode_classes": {k: steps(g) for k, g in clutched.groupby("mode_classes", sort=True)},
        "passed_by_shift": {f"{a} -> {b}": int(len(g)) for (a, b), g in passed.groupby(["launch_class", "cruise_class"], sort=True)},
        "passed_mg_twins_counted_once": int(passed["twin"].nunique()),
        "passed_base_designs": int(passed["design"].nunique()),
        "passed_table_3_1_products": sorted(set(passed.loc[passed["in_table_3_1"], "published"])),
        "passed_not_in_table_3_1": int((~passed["in_table_3_1"]).sum()),
        "best_not_in_table_3_1": best(passed[~passed["in_table_3_1"]], 10),
        **(_mode_counts(modes, clutched) if modes is not None else {}),
    }
