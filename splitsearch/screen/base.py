"""The one way a stage applies its per-design check: in chunks, through an injected runner,
keeping every input row in order (so the table does not depend on the runner or ``--jobs``)."""

from __future__ import annotations

from typing import Callable, Optional

import pandas as pd

from splitsearch.parallel import Runner, SequentialRunner, chunked, flatten
from splitsearch.screen.criteria import ScreeningCriteria


def _run_chunk(item) -> list[dict]:
    check, codes, criteria_json = item
    criteria = ScreeningCriteria.model_validate_json(criteria_json) if criteria_json is not None else None
    return [check(code, criteria) for code in codes]


def apply_checks(
    designs: pd.DataFrame,
    check: Callable[[str, Optional[ScreeningCriteria]], dict],
    columns: tuple[str, ...],
    criteria: ScreeningCriteria | None = None,
    runner: Runner | None = None,
    chunks: int = 8,
) -> pd.DataFrame:
    """``designs`` plus ``columns`` from ``check(code, criteria)`` for each row's ``design``.

    ``check`` must be a module-level function (it is sent to worker processes).
    """
    runner = runner or SequentialRunner()
    codes = designs["design"].tolist()
    payload = criteria.model_dump_json() if criteria is not None else None
    results = flatten(runner.map(_run_chunk, [(check, c, payload) for c in chunked(codes, chunks)])) if codes else []
    out = designs.reset_index(drop=True).copy()
    for column in columns:
        out[column] = [r[column] for r in results]
    out["passed"] = out["passed"].astype(bool)
    return out
