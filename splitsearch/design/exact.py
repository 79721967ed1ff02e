"""Exact linear algebra over the rationals (fractions.Fraction) for the clutched-topology modes
(:mod:`splitsearch.design.clutch`): reduced row echelon form, null space, rank, and a vector as a
combination of others. Exact, so that a mode's class and mechanical points never depend on rounding."""

from __future__ import annotations

from fractions import Fraction


def _rref(rows: list[list[Fraction]], n: int) -> tuple[list[list[Fraction]], list[int]]:
    """Reduced row echelon form of ``rows`` (each of length n), exact; returns (rows, pivot columns)."""
    m = [list(r) for r in rows if any(r)]
    pivots: list[int] = []
    r = 0
    for c in range(n):
        p = next((i for i in range(r, len(m)) if m[i][c] != 0), None)
        if p is None:
            continue
        m[r], m[p] = m[p], m[r]
        inv = 1 / m[r][c]
        m[r] = [v * inv for v in m[r]]
        for i in range(len(m)):
            if i != r and m[i][c] != 0:
                f = m[i][c]
                m[i] = [a - f * b for a, b in zip(m[i], m[r])]
        pivots.append(c)
        r += 1
        if r == len(m):
            break
    return m[:r], pivots


def nullspace(rows: list[list[Fraction]], n: int) -> list[list[Fraction]]:
    """A basis of {x : rows · x = 0} (exact), one vector per free column."""
    m, pivots = _rref(rows, n)
    free = [c for c in range(n) if c not in pivots]
    basis = []
    for f in free:
        x = [Fraction(0)] * n
        x[f] = Fraction(1)
        for row, p in zip(m, pivots):
            x[p] = -row[f]
        basis.append(x)
    return basis


def rank(vectors: list[list[Fraction]]) -> int:
    if not vectors:
        return 0
    return len(_rref(vectors, len(vectors[0]))[1])


def solve_combination(target: list[Fraction], vectors: list[list[Fraction]]) -> list[Fraction] | None:
    """Coefficients c with Σ c_i vectors_i = target (vectors independent), or None if none exist."""
    n = len(vectors)
    rows = [[v[k] for v in vectors] + [target[k]] for k in range(len(target))]
    m, pivots = _rref(rows, n + 1)
    if n in pivots:
        return None
    out = [Fraction(0)] * n
    for row, p in zip(m, pivots):
        out[p] = row[n]
    return out


