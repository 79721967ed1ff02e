"""The design table of the n-PG space of permanent connections, with its rank verdicts (issue 16).

:func:`design_tables` enumerates the space (:mod:`splitsearch.design.pg_space`), decides two-DOF
feasibility and the power split for all designs at once (:mod:`splitsearch.design.feasibility`)
and returns the ``enumerate`` table, the ``rank`` stage table (the columns of
:data:`splitsearch.screen.rank.COLUMNS`, every design kept) and the counts per step. It is how
``splitsearch enumerate --pgs 3`` builds its tables; on two PGs it reproduces today's rank
survivors (756 designs, 576 two-DOF, 504 power split).
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
import pandas as pd

from splitsearch.design.catalog import TABLE_3_1, relabellings
from splitsearch.design.codes import code_id
from splitsearch.design.feasibility import PAIR_INDEX, E, O, MG1, MG2, check_space, minors_at, rank_columns
from splitsearch.design.pg_space import column_index, codes_for, enumerate_space, kind_of, pg_columns, shafts

RULES = (
    "every node of every simple PG on exactly one shaft: engine, output, MG1, MG2, ground or a free-rolling shaft (Rule 5)",
    "every power shaft (engine, output, MG1, MG2) holds at least one node",
    "no shaft, ground included, holds two nodes of the same PG",
    "a free-rolling shaft holds at least two nodes (no idle PG)",
    "n PGs on n + 2 shafts (Rule 2): exactly n - 2 free-rolling shafts (three PGs: one)",
    "PG orders are one design (canonical order: power-split PGs first, then by column); MG1/MG2 swaps are two designs",
)


def _D_text(n_pgs: int, columns: np.ndarray) -> list[str]:
    """D of Rules 1-4 as text, rows engine, output, MG1, MG2, free (as :func:`D_to_text` writes it)."""
    cols = pg_columns(n_pgs)

    def entry(ch: str, j: int) -> str:
        return {"C": f"R{j} + S{j}", "R": f"-R{j}", "S": f"-S{j}", "0": "0"}[ch]

    rows = range(len(shafts(n_pgs)))
    return ["[" + ", ".join("[" + ", ".join(entry(cols[c][r], j + 1) for j, c in enumerate(row)) + "]" for r in rows) + "]"
            for row in columns.tolist()]


def _mg_swapped(n_pgs: int, columns: np.ndarray) -> list[str]:
    """Codes of the designs with MG1 and MG2 exchanged (each also in the table)."""
    cols, index = pg_columns(n_pgs), column_index(n_pgs)
    swap = np.array([index[c[:2] + c[3] + c[2] + c[4:]] for c in cols], dtype=np.int64)
    return codes_for(n_pgs, np.sort(swap[columns], axis=1))


def _published(codes: list[str]) -> list[str]:
    names: dict[str, list[str]] = {}
    for published in TABLE_3_1:
        for mode, code in enumerate(published.modes, start=1):
            for relabelled in relabellings(code):
                names.setdefault(relabelled, []).append(f"{published.name} mode {mode}")
    return ["; ".join(names.get(c, [])) for c in codes]


def design_tables(n_pgs: int, screening_ratios=(2, 2, 2)) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """(enumerate table, rank table, summary) of the n-PG space; see the module docstring.

    The summary's ``singular_at_screening_K`` counts the power-split designs whose D_EV or D_MG is
    singular at ``screening_ratios`` (the later stages judge them there and drop them)."""
    seconds = {}
    start = time.perf_counter()
    space = enumerate_space(n_pgs)
    codes = space.codes
    seconds["enumerate"] = time.perf_counter() - start
    start = time.perf_counter()
    verdict = check_space(space)
    seconds["rank_and_power_split"] = time.perf_counter() - start
    start = time.perf_counter()
    table = pd.DataFrame({
        "design_id": [code_id(c) for c in codes],
        "design": codes,
        "kind": kind_of(n_pgs, space.columns),
        "mirror": "",
        "mg_swapped": _mg_swapped(n_pgs, space.columns),
        "D": _D_text(n_pgs, space.columns),
        "published": _published(codes),
    })
    rank = pd.concat([table[["design_id", "design", "kind", "mirror", "published"]], rank_columns(space, verdict)], axis=1)
    seconds["tables"] = time.perf_counter() - start
    at_k = minors_at(verdict.coefficients, list(screening_ratios)[:n_pgs])
    singular = (at_k[:, PAIR_INDEX[(E, O)]] == 0) | (at_k[:, PAIR_INDEX[(MG1, MG2)]] == 0)
    reasons = Counter(_reason_class(r) for r in verdict.reason if r)
    summary = {
        "n_pgs": n_pgs,
        "rules": list(RULES),
        "steps": space.steps,
        "designs": len(space),
        "two_dof": int(verdict.two_dof.sum()),
        "power_split": int(verdict.passed.sum()),
        "reasons": dict(sorted(reasons.items())),
        "found": {k: int(v) for k, v in sorted(Counter(table["kind"]).items())},
        "power_split_by_kind": {k: int(v) for k, v in sorted(Counter(table.loc[verdict.passed, "kind"]).items())},
        "total_found": len(space),
        "screening_K": [float(k) for k in list(screening_ratios)[:n_pgs]],
        "singular_at_screening_K": int((singular & verdict.passed).sum()),
        "published_found": sorted({p for p in table["published"] if p}),
        "published_power_split": sorted({p for p in table.loc[verdict.passed, "published"] if p}),
        "seconds": {k: round(v, 3) for k, v in seconds.items()},
    }
    return table, rank, summary


def _reason_class(reason: str) -> str:
    ev, mg = "D_EV rank-deficient" in reason, "D_MG rank-deficient" in reason
    if ev and mg:
        return "D_EV and D_MG rank-deficient"
    if ev or mg:
        return "D_EV rank-deficient" if ev else "D_MG rank-deficient"
    return "series (no mechanical point)"
