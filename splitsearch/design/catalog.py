"""Published designs of Table 3.1 (and sections 2.3, 3.3), by design code.

Each entry cites its source as the thesis does. Codes follow :mod:`splitsearch.design`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

from splitsearch.design.codes import Design


@dataclass(frozen=True)
class PublishedDesign:
    name: str
    source: str
    modes: tuple[str, ...]  # design codes, mode 1 first
    thesis_eqs: tuple[str, ...] = ()


TABLE_3_1: tuple[PublishedDesign, ...] = (
    PublishedDesign("Toyota Hybrid System (Prius)", "Hermance, 1999", ("C R S out",), ("2.21",)),
    PublishedDesign("Toyota Hybrid System (Highlander)", "Hermance and Abe, 2006", ("C0 RR S0 0S",)),
    PublishedDesign(
        "Toyota Hybrid System (Lexus GS450)",
        "Hermance and Abe, 2006",
        ("C00 RCC S00 00S 0S0 /pfr", "C00 RCC S00 00S 0RR /pfr"),
        ("3.30", "3.33"),
    ),
    PublishedDesign(
        "GM 2-PG two-mode (Allison AHS)", "Holmes et al., 2003", ("C0 0C S0 RS", "C0 0C SR RS"), ("2.29", "2.31")
    ),
    PublishedDesign(
        "Timken two-mode", "Ai and Mohr, 2004", ("R0 CC S0 0S", "R0 CC SR 0S"), ("3.18", "3.19")
    ),
    PublishedDesign(
        "GM 3-PG two-mode", "Schmidt, 1999", ("R00 00C SR0 0SS CC0", "R00 CCC SR0 0SS 00R"), ("3.21", "3.25")
    ),
)


def relabellings(code: str) -> set[str]:
    """The codes of the same design with its plain PGs in every order (PG relabellings)."""
    design = Design.parse(code)
    out = {design.code}
    if design.n_pgs in (2, 3) and set(design.pg_kinds) == {"p"}:
        for order in itertools.permutations(range(design.n_pgs)):
            out.add(Design(tuple("".join(row[j] for j in order) for row in design.rows), design.mg2_on_output).code)
    return out


def identify(code: str) -> list[tuple[PublishedDesign, int]]:
    """Published designs one of whose modes is ``code`` up to relabelling the PGs: (design, mode number)."""
    wanted = relabellings(code)
    hits = []
    for published in TABLE_3_1:
        for mode, mode_code in enumerate(published.modes, start=1):
            if wanted & relabellings(mode_code):
                hits.append((published, mode))
    return hits


def published(name: str) -> PublishedDesign:
    """The Table 3.1 entry whose name starts with ``name`` (e.g. "GM 2-PG two-mode", "Timken")."""
    hits = [p for p in TABLE_3_1 if p.name.startswith(name)]
    if len(hits) != 1:
        raise KeyError(f"{name!r}: {'no' if not hits else 'more than one'} Table 3.1 design; names: {', '.join(p.name for p in TABLE_3_1)}")
    return hits[0]


def mg_twin(code: str) -> str:
    """The MG-relabelled twin of a design: MG1 and MG2 exchanged, the PG order kept (so that the two
    codes of a dual-mode design stay paired). With identical machines it is physically the same
    vehicle, a check on any method that should not depend on which machine is called MG1."""
    design = Design.parse(code)
    rows = list(design.rows)
    rows[2], rows[3] = rows[3], rows[2]
    return Design(tuple(rows), design.mg2_on_output, design.kinds).code


def relation(code: str) -> str:
    """How a design relates to Table 3.1, in words ('' for none): the same design (up to relabelling
    its PGs), one mode of a multi-mode design, or the MG-relabelled twin (:func:`mg_twin`) of either."""
    def described(hits) -> list[str]:
        return [p.name if len(p.modes) == 1 else f"mode {m} of {p.name}" for p, m in hits]

    same = described(identify(code))
    if same:
        return "; ".join(("same design as " if not s.startswith("mode ") else "") + s for s in same)
    twin = described(identify(mg_twin(code)))
    return "; ".join(f"MG-relabelled twin of {s}" for s in twin)


# The thesis's two chosen two-PG designs (section 5.2: PT1, PT2) and their MG-relabelled twins:
# (mode 1, mode 2) codes, used by the DDP's twin tests and benchmarks.
TWO_MODE = {"GM two-mode": published("GM 2-PG two-mode").modes, "Timken two-mode": published("Timken two-mode").modes}
TWO_MODE_TWINS = {name: (modes, tuple(mg_twin(m) for m in modes)) for name, modes in TWO_MODE.items()}

