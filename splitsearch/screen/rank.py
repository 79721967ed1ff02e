"""The rank stage (thesis section 4.1, Eqs. 4.6-4.9): :func:`splitsearch.design.rank.check_design`
over a design table. The check itself is a property of the design's D and lives in :mod:`splitsearch.design.rank`.

Three-PG designs of the space of permanent connections (:mod:`splitsearch.design.pg_space`) are
decided together, exactly, by :func:`splitsearch.design.feasibility.check_space` (the symbolic
Rule-5 reduction costs tens of milliseconds a design; the space has 62,712); for them the stage
also removes series designs (no mechanical point for any K; none of the two-PG rank survivors is
series, so the two routes agree on two PGs: tests/unit/test_three_pg.py)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from splitsearch.design.codes import Design
from splitsearch.design.feasibility import check_space, rank_columns
from splitsearch.design.pg_space import PGSpace, column_indices
from splitsearch.design.rank import check_design
from splitsearch.errors import DesignCodeError
from splitsearch.parallel import Runner
from splitsearch.screen.base import apply_checks

COLUMNS = ("passed", "reason", "det_D_EV", "det_D_MG", "singular_when")
__all__ = ["COLUMNS", "check_code", "check_design", "rank_stage"]


def check_code(code: str, _criteria=None) -> dict:
    """:func:`check_design` for a design code (the rank stage needs no criteria)."""
    return check_design(Design.parse(code))


def _three_pg_columns(code: str) -> tuple[int, ...] | None:
    design = Design.parse(code)
    if design.n_pgs != 3:
        return None
    try:
        return column_indices(design)
    except DesignCodeError:
        return None


def rank_stage(designs: pd.DataFrame, runner: Runner | None = None, chunks: int = 8) -> pd.DataFrame:
    """The rank stage over a design table (needs a ``design`` column); adds :data:`COLUMNS`.

    Every input row is kept, in input order; the result does not depend on the runner.
    """
    found = [_three_pg_columns(c) for c in designs["design"].tolist()]
    fast = [i for i, f in enumerate(found) if f is not None]
    if not fast:
        return apply_checks(designs, check_code, COLUMNS, None, runner, chunks)
    base = designs.reset_index(drop=True)
    space = PGSpace(3, np.array([found[i] for i in fast], dtype=np.int64).reshape(-1, 3))
    parts = [rank_columns(space, check_space(space)).set_axis(fast)]
    slow = [i for i, f in enumerate(found) if f is None]
    if slow:
        checked = apply_checks(base.iloc[slow].reset_index(drop=True), check_code, COLUMNS, None, runner, chunks)
        parts.append(checked[list(COLUMNS)].set_axis(slow))
    columns = pd.concat(parts).sort_index()
    out = base.copy()
    for column in COLUMNS:
        out[column] = columns[column].to_numpy()
    out["passed"] = out["passed"].astype(bool)
    return out
