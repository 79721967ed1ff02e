"""The rank stage (thesis section 4.1, Eqs. 4.6-4.9): :func:`splitsearch.design.rank.check_design`
over a design table. The check itself is a property of the design's D and lives in :mod:`splitsearch.design.rank`."""

from __future__ import annotations

import pandas as pd

from splitsearch.design.codes import Design
from splitsearch.design.rank import check_design
from splitsearch.parallel import Runner
from splitsearch.screen.base import apply_checks

COLUMNS = ("passed", "reason", "det_D_EV", "det_D_MG", "singular_when")
__all__ = ["COLUMNS", "check_code", "check_design", "rank_stage"]


def check_code(code: str, _criteria=None) -> dict:
    """:func:`check_design` for a design code (the rank stage needs no criteria)."""
    return check_design(Design.parse(code))


def rank_stage(designs: pd.DataFrame, runner: Runner | None = None, chunks: int = 8) -> pd.DataFrame:
    """The rank stage over a design table (needs a ``design`` column); adds :data:`COLUMNS`.

    Every input row is kept, in input order; the result does not depend on the runner.
    """
    return apply_checks(designs, check_code, COLUMNS, None, runner, chunks)
