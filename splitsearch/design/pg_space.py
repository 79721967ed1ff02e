"""The n-PG design space of permanent connections (issue 16; thesis ch. 3, Rules 1-5; section 4.1).

The rules, which make the counts well defined:

* every node (carrier, ring, sun) of every simple PG sits on exactly one shaft: engine, output,
  MG1, MG2, ground, or a free-rolling shaft (Rule 5);
* every power shaft (engine, output, MG1, MG2) holds at least one node;
* no shaft, ground included, holds two nodes of the same PG (a PG keeps at least two nodes
  connected, Rules 3-4);
* a free-rolling shaft holds at least two nodes (with one, its PG would idle);
* Rule 2 generalised: n PGs on n + 2 shafts, i.e. exactly ``n - 2`` free-rolling shafts, so that
  the gear system can have two DOF (n + 2 shaft speeds, n kinematic constraints). Two PGs: no
  free-rolling shaft; three PGs: exactly one;
* designs that differ only by the order of the PGs are one design; MG1/MG2 swaps are not.

A design is a multiset of n *PG columns*: a column puts a PG's C, R, S on three distinct shafts
(an injective map into the 5 or 6 shafts above: 60 columns for two PGs, 120 for three). The
multisets are enumerated directly (``combinations_with_replacement`` of the sorted columns), so
PG order is canonical by construction: a design's code lists its PGs in column order, power-split
PGs (no node grounded) first, then by the column's text (``0 < C < R < S``, top row first). For
two PGs this is the order of :mod:`splitsearch.design.space` (split PG first; the
lexicographically smaller of two mirror codes), so the codes are identical.

Codes are those of :mod:`splitsearch.design.codes`: groups engine, output, MG1, MG2, then the
free-rolling shaft; ground is implicit (a node on no shaft).
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field

import numpy as np

from splitsearch.design.codes import Design
from splitsearch.errors import ConfigError, DesignCodeError

SUPPORTED_PGS = (2, 3)
MAIN_SHAFTS = ("engine", "output", "MG1", "MG2")
GROUND = "ground"
FREE = "free"


def check_pgs(n_pgs) -> int:
    """``n_pgs`` if it is a supported number of PGs; else :class:`ConfigError`."""
    if isinstance(n_pgs, bool) or not isinstance(n_pgs, int) or n_pgs not in SUPPORTED_PGS:
        raise ConfigError(f"--pgs {n_pgs!r}: allowed: 2 or 3 (planetary gears)")
    return n_pgs


def shafts(n_pgs: int) -> tuple[str, ...]:
    """The code's rows for n PGs: the four power shafts, then n - 2 free-rolling shafts."""
    return MAIN_SHAFTS + (FREE,) * (check_pgs(n_pgs) - 2)


def _column_key(column: str) -> tuple[int, str]:
    """Canonical PG order: power-split columns (all three nodes on shafts) first, then by text."""
    return (0 if sum(c != "0" for c in column) == 3 else 1, column)


@functools.lru_cache(maxsize=None)
def pg_columns(n_pgs: int) -> tuple[str, ...]:
    """Every PG column for n PGs, in canonical order: one character per row of :func:`shafts`,
    C/R/S where that node sits, ``0`` elsewhere (a node on no row is grounded)."""
    rows = len(shafts(n_pgs))
    targets = list(range(rows)) + [rows]  # index ``rows`` = ground
    out = []
    for placement in itertools.permutations(targets, 3):
        column = ["0"] * rows
        for node, row in zip("CRS", placement):
            if row < rows:
                column[row] = node
        out.append("".join(column))
    return tuple(sorted(out, key=_column_key))


@dataclass(frozen=True)
class PGSpace:
    """The enumerated design space: ``columns[d]`` are the n column indices (into
    :func:`pg_columns`, ascending = canonical PG order) of design d; ``steps`` the counts of the
    enumeration, rule by rule, in the order the rules are applied."""

    n_pgs: int
    columns: np.ndarray
    steps: dict = field(default_factory=dict)

    @property
    def codes(self) -> list[str]:
        return codes_for(self.n_pgs, self.columns)

    def __len__(self) -> int:
        return int(self.columns.shape[0])


def enumerate_space(n_pgs: int) -> PGSpace:
    """Every design with n PGs under the rules of the module docstring (vectorised over multisets)."""
    n_pgs = check_pgs(n_pgs)
    cols = pg_columns(n_pgs)
    n_free = n_pgs - 2
    covers = np.array([sum(1 << r for r in range(4) if c[r] != "0") for c in cols], dtype=np.int64)
    free_nodes = np.array([sum(ch != "0" for ch in c[4:]) for c in cols], dtype=np.int64)
    combos = np.fromiter(
        itertools.chain.from_iterable(itertools.combinations_with_replacement(range(len(cols)), n_pgs)),
        dtype=np.int64,
    ).reshape(-1, n_pgs)
    steps = {"pg_columns": len(cols), "pg_multisets": int(len(combos))}
    covered = np.bitwise_or.reduce(covers[combos], axis=1) == 0b1111
    steps["excluded_power_shaft_without_node"] = int((~covered).sum())
    combos = combos[covered]
    if n_free:
        on_free = free_nodes[combos].sum(axis=1)
        steps["excluded_free_shaft_without_node"] = int((on_free == 0).sum())
        steps["excluded_free_shaft_with_one_node"] = int((on_free == 1).sum())
        combos = combos[on_free >= 2]
    steps["designs"] = int(len(combos))
    return PGSpace(n_pgs, combos, steps)


def codes_for(n_pgs: int, columns: np.ndarray) -> list[str]:
    """Design codes of rows of column indices (each row in canonical order)."""
    cols = pg_columns(n_pgs)
    n_rows = len(shafts(n_pgs))
    return [" ".join("".join(cols[c][r] for c in row) for r in range(n_rows)) for row in columns.tolist()]


def kind_of(n_pgs: int, columns: np.ndarray) -> list[str]:
    """``split+split+ratio`` etc. per design (a ratio PG has one node grounded)."""
    cols = pg_columns(n_pgs)
    names = ["split" if sum(ch != "0" for ch in c) == 3 else "ratio" for c in cols]
    return ["+".join(names[c] for c in row) for row in columns.tolist()]


def column_indices(design: Design) -> tuple[int, ...]:
    """The canonical column indices of a plain-PG design in this space (any PG order);
    :class:`DesignCodeError` if the design is outside it."""
    n = design.n_pgs
    if n not in SUPPORTED_PGS or design.mg2_on_output or set(design.pg_kinds) != {"p"} or design.n_free_rows != n - 2:
        raise DesignCodeError(
            f"design code {design.code!r} is not in the space of permanent connections "
            "(2 or 3 plain PGs, MG2 on its own shaft, n - 2 free-rolling shafts)"
        )
    index = column_index(n)
    return tuple(sorted(index["".join(row[j] for row in design.rows)] for j in range(n)))


@functools.lru_cache(maxsize=None)
def column_index(n_pgs: int) -> dict[str, int]:
    return {c: i for i, c in enumerate(pg_columns(n_pgs))}


def canonical_code(code: str) -> str:
    """The code of the same design with its PGs in canonical order (e.g. the GM three-PG's
    ``R00 00C SR0 0SS CC0`` becomes ``0R0 00C RS0 S0S CC0``)."""
    design = Design.parse(code)
    return codes_for(design.n_pgs, np.array([column_indices(design)]))[0]


def mg_swapped(code: str) -> str:
    """The canonical code of the design with MG1 and MG2 exchanged (a different design)."""
    design = Design.parse(code)
    rows = list(design.rows)
    rows[2], rows[3] = rows[3], rows[2]
    return canonical_code(" ".join(rows))


def canonical_order(design: Design) -> tuple[int, ...] | None:
    """The PG order that makes ``design``'s code canonical (its columns sorted as :func:`column_indices`),
    or None for a design outside this space (its code is already its only form)."""
    try:
        column_indices(design)
    except DesignCodeError:
        return None
    index = column_index(design.n_pgs)
    keys = ["".join(row[j] for row in design.rows) for j in range(design.n_pgs)]
    return tuple(sorted(range(design.n_pgs), key=lambda j: index[keys[j]]))


def reordered(design: Design, order: tuple[int, ...]) -> Design:
    """The same design with its PGs (code columns, and kinds) taken in ``order``."""
    kinds = tuple(design.kinds[j] for j in order) if design.kinds else ()
    out = Design(tuple("".join(row[j] for j in order) for row in design.rows), design.mg2_on_output, kinds)
    out.validate()
    return out


def canonical_pair(code: str, mode2: str | None = None) -> tuple[Design, Design | None]:
    """A design and its second mode with the PGs in the canonical order of the first (the enumerate
    table's code and ``design_id``, e.g. the GM three-PG's ``R00 00C SR0 0SS CC0`` becomes
    ``0R0 00C RS0 S0S CC0``); the second mode's PGs follow the same relabelling, so the pair stays one
    machine. A design outside this space keeps its code. :class:`DesignCodeError` for a bad code."""
    first = Design.parse(code)
    second = Design.parse(mode2) if mode2 else None
    order = canonical_order(first)
    if order is None or order == tuple(range(first.n_pgs)):
        return first, second
    if second is not None and second.n_pgs != first.n_pgs:
        return first, second
    return reordered(first, order), (reordered(second, order) if second is not None else None)
