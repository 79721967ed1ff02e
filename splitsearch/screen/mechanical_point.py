"""The mechanical-point stage (thesis section 4.3, Eq. 4.8, Appendix B).

For each design's own mode at the screening gear ratios: the mechanical points (ω_e/ω_out with
MG1 or MG2 at standstill, exact rationals), the lever lengths α, β and the split type
(input-split when a lever length is 0, output-split when one is 1, compound-split otherwise;
Appendix B). A design passes when its mode can launch: it is input-split with a mechanical
point inside the launch range (inclusive, exact comparison; default 1.5-4 after Grewe et al.).
"""

from __future__ import annotations

import pandas as pd

from splitsearch.design.codes import Design, exact_rational
from splitsearch.errors import SingularDesignError
from splitsearch.design.model import ModeAnalysis, analyze_mode
from splitsearch.parallel import Runner
from splitsearch.screen.base import apply_checks
from splitsearch.screen.criteria import Range, ScreeningCriteria

COLUMNS = ("passed", "reason", "mp_mg1", "mp_mg2", "alpha", "beta", "split_type", "launch_mp")


def in_range(value, r: Range) -> bool:
    """Inclusive and exact: the bounds are turned into rationals (1.5 stays 3/2)."""
    return value is not None and exact_rational(r.low) <= value <= exact_rational(r.high)


def fmt(value) -> str:
    """An exact value as text ('3/2'), '' for none."""
    return "" if value is None else str(value)


def analysis_columns(a: ModeAnalysis) -> dict:
    return {
        "mp_mg1": fmt(a.mp_mg1),
        "mp_mg2": fmt(a.mp_mg2),
        "alpha": "inf" if a.alpha is None else str(a.alpha),
        "beta": "inf" if a.beta is None else str(a.beta),
        "split_type": a.split_type,
    }


def check_design(code: str, criteria: ScreeningCriteria) -> dict:
    design = Design.parse(code)
    ratios = criteria.ratios_for(design.n_pgs)
    try:
        a = analyze_mode(design, ratios)
    except SingularDesignError as exc:
        return {"passed": False, "reason": f"singular at K = {ratios}: {exc}", "mp_mg1": "", "mp_mg2": "",
                "alpha": "", "beta": "", "split_type": "", "launch_mp": ""}
    launch = criteria.mechanical_point.launch
    hits = [mp for mp in a.mechanical_points if in_range(mp, launch)]
    out = analysis_columns(a)
    out["launch_mp"] = fmt(hits[0]) if hits else ""
    if a.split_type != "input-split":
        out.update(passed=False, reason=f"{a.split_type} mode cannot launch (needs input-split)")
    elif not hits:
        mps = ", ".join(fmt(m) for m in a.mechanical_points) or "none"
        out.update(passed=False, reason=f"no mechanical point in the launch range [{launch.low:g}, {launch.high:g}] (MPs: {mps})")
    else:
        out.update(passed=True, reason="")
    return out


def mechanical_point_stage(designs: pd.DataFrame, criteria: ScreeningCriteria, runner: Runner | None = None, chunks: int = 8) -> pd.DataFrame:
    """The mechanical-point stage over a design table; adds :data:`COLUMNS`, keeps every row in order."""
    return apply_checks(designs, check_design, COLUMNS, criteria, runner, chunks)
