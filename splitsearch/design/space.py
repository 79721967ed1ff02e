"""The symbolic enumerator of the two-PG design space (thesis section 4.1, Eqs. 4.3-4.5).

A column of the 4×2 matrix D is a PG. A power-split PG puts its three nodes (C, R, S) on three
of the four shafts: 4! = 24 columns (Eq. 4.3). A power-ratio PG grounds one node and puts the
other two on two shafts: C(3,2)·P(4,2) = 36 columns (Eq. 4.4). A design has at least one
power-split PG (Eq. 4.5).

Relabelling the two PGs (swapping the columns) gives the same design. For split+ratio designs
the split PG is PG1 by convention, so no two codes are mirrors. For split+split designs there are
24·24 = 576 ordered pairs: 24 of them use the same column pattern twice and are their own mirror,
the other 552 form 276 mirror pairs. The distinct split+split designs are therefore
276 + 24 = 300, not the 24·24/2 = 288 of Eq. (4.5), which halves the 24 self-mirror designs too.
The enumerator keeps one code per mirror pair (the lexicographically smaller) and reports the
reconciliation in :func:`space_summary`.
"""

from __future__ import annotations

import itertools

import pandas as pd

from splitsearch.design.codes import Design, D_to_text
from splitsearch.design.pg_space import check_pgs
from splitsearch.design.space_table import design_tables

N_SHAFTS = 4


def split_columns() -> list[str]:
    """The 24 power-split columns (Eq. 4.3): a string per column, one character per shaft."""
    out = []
    for rows in itertools.permutations(range(N_SHAFTS), 3):
        col = ["0"] * N_SHAFTS
        for node, row in zip("CRS", rows):
            col[row] = node
        out.append("".join(col))
    return sorted(out)


def ratio_columns() -> list[str]:
    """The 36 power-ratio columns (Eq. 4.4): two of C, R, S on two shafts, the third node grounded."""
    out = []
    for nodes in itertools.combinations("CRS", 2):
        for rows in itertools.permutations(range(N_SHAFTS), 2):
            col = ["0"] * N_SHAFTS
            for node, row in zip(nodes, rows):
                col[row] = node
            out.append("".join(col))
    return sorted(out)


def _design_from_columns(columns: tuple[str, ...]) -> Design:
    rows = tuple("".join(col[i] for col in columns) for i in range(N_SHAFTS))
    return Design(rows)


def enumerate_two_pg() -> list[tuple[Design, str]]:
    """Every distinct two-PG design with its class, in a fixed order (split+ratio first)."""
    split, ratio = split_columns(), ratio_columns()
    designs: list[tuple[Design, str]] = []
    for a in split:
        for b in ratio:
            designs.append((_design_from_columns((a, b)), "split+ratio"))
    for a, b in itertools.combinations_with_replacement(split, 2):
        designs.append((_design_from_columns((a, b)), "split+split"))
    return designs


def enumerate_designs(pgs: int = 2) -> pd.DataFrame:
    """The design table of the enumerate command: one row per design, sorted by class then code.

    Three PGs: the table of :func:`splitsearch.design.space_table.design_tables` (the space of
    permanent connections of issue 16, PG order canonical, no ``mirror``).

    Columns: ``design_id`` (stable hash of the code), ``design`` (canonical code), ``kind``
    (``split+ratio`` / ``split+split``), ``mirror`` (the code of the same design with PG1 and PG2
    swapped; equal to ``design`` for self-mirror designs), ``D`` (Rules 1-4, as text).
    """
    if check_pgs(pgs) != 2:
        return design_tables(pgs)[0]
    records = []
    for design, kind in enumerate_two_pg():
        mirror = design.swapped()
        canonical, other = sorted([design, mirror], key=lambda d: d.code)
        if kind == "split+ratio":
            canonical, other = design, mirror
        records.append(
            {
                "design_id": canonical.design_id,
                "design": canonical.code,
                "kind": kind,
                "mirror": other.code,
                "D": D_to_text(canonical.D()),
            }
        )
    frame = pd.DataFrame.from_records(records)
    return frame.sort_values(["kind", "design"], kind="stable", ignore_index=True)


def space_summary(table: pd.DataFrame) -> dict:
    """Counts per class beside the thesis's formula (Eq. 4.5), with the reconciliation."""
    counts = table["kind"].value_counts().to_dict()
    n_split, n_ratio = len(split_columns()), len(ratio_columns())
    self_mirror = int((table["design"] == table["mirror"]).sum())
    return {
        "columns": {"split": n_split, "ratio": n_ratio},
        "found": {k: int(v) for k, v in sorted(counts.items())},
        "total_found": int(len(table)),
        "thesis_formula": "24*24/2 + 24*36 = 1152 (Eq. 4.5)",
        "thesis_total": n_split * n_split // 2 + n_split * n_ratio,
        "split_split_ordered_pairs": n_split * n_split,
        "split_split_self_mirror": self_mirror,
        "reconciliation": (
            f"split+ratio: {n_split}*{n_ratio} = {n_split * n_ratio} (the split PG is PG1, no mirrors). "
            f"split+split: {n_split * n_split} ordered pairs = {self_mirror} self-mirror (same column twice) "
            f"+ {n_split * n_split - self_mirror} in {(n_split * n_split - self_mirror) // 2} mirror pairs, "
            f"so {(n_split * n_split - self_mirror) // 2 + self_mirror} distinct designs; Eq. (4.5)'s 24*24/2 = "
            f"{n_split * n_split // 2} also halves the {self_mirror} self-mirror designs, hence "
            f"{len(table)} found vs {n_split * n_split // 2 + n_split * n_ratio} in the thesis. "
            "Every self-mirror design leaves one shaft unconnected, so the rank stage removes them all."
        ),
    }
