"""D at given gear ratios in exact rationals, without the symbolic derivation (Rules 1-5).

:meth:`Design.D` reduces a design with free-rolling shafts symbolically (Rule 5), which costs
tens of milliseconds a design; a screening stage needs D only at the screening ratios. Here the
same reduction is done on exact numbers: D_full at K (:func:`gear_substitutions`), then the free
row's force eliminated with the same pivot (the last PG column the row touches), so the result
equals ``design.D_kinematic().subs(gear_substitutions(design, K))`` entry by entry
(tests/unit/test_three_pg.py). For a design with exactly one free row of plain PGs the numeric
and symbolic pivots agree for every K > 0 (a plain node coefficient R+S, -R, -S never vanishes);
other designs take the symbolic route.
"""

from __future__ import annotations

from fractions import Fraction

import sympy as sp

from splitsearch.design.codes import Design, gear_substitutions

NODE_VALUE = {"C": lambda r, s: r + s, "R": lambda r, s: -r, "S": lambda r, s: -s}  # Rule 3, plain PG


def has_exact_route(design: Design) -> bool:
    """One free-rolling row, plain PGs, MG2 on its own shaft: :func:`kinematic_D_exact` applies."""
    return design.n_free_rows == 1 and not design.mg2_on_output and set(design.pg_kinds) == {"p"}


def D_full_exact(design: Design, ratios) -> list[list[Fraction]]:
    """D of Rules 1-4 at gear ratios K (R_j = K_j, S_j = 1), in Fractions."""
    subs = gear_substitutions(design, list(ratios))
    values = [(Fraction(int(sp.numer(subs[r])), int(sp.denom(subs[r]))), Fraction(int(sp.numer(subs[s])), int(sp.denom(subs[s]))))
              for r, s in design.gear_symbols()]
    return [[Fraction(0) if ch == "0" else NODE_VALUE[ch](*values[j]) for j, ch in enumerate(row)] for row in design.rows]


def kinematic_D_exact(design: Design, ratios) -> list[list[Fraction]]:
    """The 4-shaft D of :meth:`Design.D_kinematic` at K, reduced by Rule 5 in exact numbers."""
    if not has_exact_route(design):
        raise ValueError(f"{design.code!r}: the exact route needs one free-rolling row of plain PGs")
    full = D_full_exact(design, ratios)
    main, free = full[:4], full[4]
    pivot = max(c for c, v in enumerate(free) if v != 0)
    kept = [c for c in range(len(free)) if c != pivot]
    # F_pivot = -Σ_{c≠pivot} free[c]/free[pivot] F_c  (the free row's node carries no torque, Rule 5)
    return [[row[c] - row[pivot] * free[c] / free[pivot] for c in kept] for row in main]
