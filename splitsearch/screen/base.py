"""The one way a stage applies its per-design check: in chunks, through an injected runner,
keeping every input row in order (so the table does not depend on the runner or ``--jobs``)."""

from __future__ import annotations

import itertools
from typing import Callable, Optional

import pandas as pd

from splitsearch.parallel import Runner, SequentialRunner, chunked, flatten
from splitsearch.screen.criteria import ScreeningCriteria


PROGRESS_CHUNK = 100  # designs per chunk when progress is reported


def _run_chunk(item) -> list[dict]:
    check, keys, criteria_json = item
    criteria = ScreeningCriteria.model_validate_json(criteria_json) if criteria_json is not None else None
    return [check(key, criteria) if not isinstance(key, tuple) else check(key[0], criteria, key[1]) for key in keys]


def apply_checks(
    designs: pd.DataFrame,
    check: Callable[[str, Optional[ScreeningCriteria]], dict],
    columns: tuple[str, ...],
    criteria: ScreeningCriteria | None = None,
    runner: Runner | None = None,
    chunks: int = 8,
    with_mode2: bool = False,
) -> pd.DataFrame:
    """``designs`` plus ``columns`` from ``check(code, criteria)`` for each row's ``design``
    (``with_mode2``: ``check(code, criteria, mode2)``, mode2 None where the row has none).

    ``check`` must be a module-level function (it is sent to worker processes).
    """
    runner = runner or SequentialRunner()
    codes = designs["design"].tolist()
    if with_mode2:
        codes = [(c, m if isinstance(m, str) and m else None) for c, m in zip(codes, designs["mode2"].tolist())]
    payload = criteria.model_dump_json() if criteria is not None else None
    report = getattr(runner, "progress", None)  # a WithProgress runner: designs done, in chunks of at most 100 (the table does not depend on it)
    parts = chunked(codes, max(chunks, -(-len(codes) // PROGRESS_CHUNK)) if report else chunks) if codes else []
    ends = list(itertools.accumulate(len(p) for p in parts))
    counted = (lambda done, _: report(ends[done - 1], len(codes))) if report else None
    results = flatten(runner.map(_run_chunk, [(check, c, payload) for c in parts], counted)) if codes else []
    out = designs.reset_index(drop=True).copy()
    for column in columns:
        out[column] = [r[column] for r in results]
    out["passed"] = out["passed"].astype(bool)
    return out
