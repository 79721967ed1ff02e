"""Two-DOF feasibility and the power-split check over a whole design space, exactly (issue 16;
thesis section 4.1, Eqs. 4.6-4.9 generalised through Rule 5).

**Kinematics.** Write the kinematic constraints of a design as A Ω = 0 with A = D_fullᵀ (Rules
1-4: one row per PG, one column per non-ground shaft: engine E, output O, MG1, MG2, then the
n - 2 free-rolling shafts F). Let m(p, q) = det[A_p, A_q, A_F] (the square matrix of columns p,
q and the free columns). Given the MG speeds, ω_e, ω_out (and ω_F) follow iff the columns
{E, O, F} are independent: ``det_D_EV`` := m(E, O) ≠ 0 (Eq. 4.9); given ω_e, ω_out, the MG (and
free) speeds follow iff ``det_D_MG`` := m(MG1, MG2) ≠ 0 (Eq. 4.8). Both together: two DOF. For
two PGs (no F) these are exactly det D_EV and det D_MG of Eq. (4.6); for three they vanish
exactly when the Rule-5-reduced D_EV, D_MG of :meth:`Design.D` do (eliminating the free row's
force is the dual of eliminating ω_F).
By Cramer's rule on the same system, Eq. (4.8) reads

    ω_MG1 = -(m(E, MG2) ω_e + m(O, MG2) ω_out) / m(MG1, MG2),
    ω_MG2 = -(m(MG1, E) ω_e + m(MG1, O) ω_out) / m(MG1, MG2),

so MG1 can stand still with engine and output both turning iff m(E, MG2) ≠ 0 and m(O, MG2) ≠ 0
(its mechanical point is ω_e/ω_out = -m(O, MG2)/m(E, MG2)); likewise MG2 with m(MG1, E),
m(MG1, O). A two-DOF design with no such MG is **series** (no mechanical point): removed.

**Generic ratios, decided exactly.** With S_j = 1, R_j = K_j (a PG column may be scaled, Rule
3), row j of A is a_j + K_j b_j with small integer vectors a_j, b_j (carrier K+1, ring -K, sun
-1). A determinant is linear in each row, so every minor m is a *multilinear* polynomial in
K_1..K_n: m(K) = Σ_T c_T Π_{j∈T} K_j, with c_T the determinant whose row j is b_j for j ∈ T and
a_j otherwise. These 2^n integer coefficients are computed exactly (int64, entries ≤ 6 in
magnitude), so "m ≢ 0 for generic gear ratios" is decided with no sampling and no probability:
m is identically zero iff every c_T is. (Homogenised, c_T multiplies Π_{j∈T} R_j Π_{j∉T} S_j;
that is the text of ``det_D_EV``/``det_D_MG``.) A nonzero m whose coefficients have mixed signs
vanishes for some positive ratios (make the monomial of one sign dominant: K_j = t on its set,
1/t off it, t → ∞), so it is listed in ``singular_when``; one with a single sign never vanishes.
Values at given ratios K_j = p_j/q_j are exact integers Σ c_T Π_{j∈T} p_j Π_{j∉T} q_j (the
minor times Π q_j > 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import numpy as np
import pandas as pd

from splitsearch.design.pg_space import PGSpace, check_pgs, pg_columns, shafts

E, O, MG1, MG2 = range(4)
PAIRS = ((E, O), (E, MG1), (E, MG2), (O, MG1), (O, MG2), (MG1, MG2))
PAIR_INDEX = {p: i for i, p in enumerate(PAIRS)}
NODE_AB = {"C": (1, 1), "R": (0, -1), "S": (-1, 0), "0": (0, 0)}  # node coefficient a + b K (Rule 3, S = 1)


@lru_cache(maxsize=None)
def _column_ab(n_pgs: int) -> tuple[np.ndarray, np.ndarray]:
    """a, b of every column of :func:`pg_columns`: arrays (columns, rows)."""
    cols = pg_columns(n_pgs)
    a = np.array([[NODE_AB[ch][0] for ch in c] for c in cols], dtype=np.int64)
    b = np.array([[NODE_AB[ch][1] for ch in c] for c in cols], dtype=np.int64)
    return a, b


def _det(m: np.ndarray) -> np.ndarray:
    """Exact integer determinants of (..., n, n) int64 arrays, n = 2 or 3 (cofactor expansion)."""
    if m.shape[-1] == 2:
        return m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    return (m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
            - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
            + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0]))


def minor_coefficients(n_pgs: int, columns: np.ndarray) -> np.ndarray:
    """c_T of every minor m(p, q) of :data:`PAIRS` for every design: int64 (designs, 6, 2^n);
    bit j of T set means row j contributes b_j (the K_j term). See the module docstring."""
    n_pgs = check_pgs(n_pgs)
    a_col, b_col = _column_ab(n_pgs)
    a, b = a_col[columns], b_col[columns]  # (designs, n, rows)
    free = list(range(4, len(shafts(n_pgs))))
    out = np.zeros((columns.shape[0], len(PAIRS), 1 << n_pgs), dtype=np.int64)
    for t in range(1 << n_pgs):
        rows = np.where(np.array([(t >> j) & 1 for j in range(n_pgs)], dtype=bool)[None, :, None], b, a)
        for i, (p, q) in enumerate(PAIRS):
            out[:, i, t] = _det(rows[:, :, [p, q, *free]])
    return out


def minors_at(coefficients: np.ndarray, ratios) -> np.ndarray:
    """Every minor at gear ratios K_j (exact): Python-int object array (designs, 6), each minor
    times Π q_j > 0 for K_j = p_j/q_j, so signs, zeros and ratios of minors are exact (no overflow)."""
    n = int(np.log2(coefficients.shape[-1]))
    ks = [k if isinstance(k, Fraction) else Fraction(k).limit_denominator(10**6) for k in list(ratios)[:n]]
    if len(ks) < n or any(k <= 0 for k in ks):
        raise ValueError(f"need {n} gear ratios > 0, got {list(ratios)}")
    weights = [math.prod(k.numerator if (t >> j) & 1 else k.denominator for j, k in enumerate(ks)) for t in range(1 << n)]
    return coefficients.astype(object) @ np.array(weights, dtype=object)


def _nonzero(coefficients: np.ndarray, pair) -> np.ndarray:
    return (coefficients[:, PAIR_INDEX[pair], :] != 0).any(axis=1)


@dataclass(frozen=True)
class Feasibility:
    """Verdicts for a design space: two-DOF and power split (generic ratios), per design."""

    two_dof: np.ndarray
    power_split: np.ndarray
    reason: list[str]
    coefficients: np.ndarray

    @property
    def passed(self) -> np.ndarray:
        return self.two_dof & self.power_split


def check_space(space: PGSpace) -> Feasibility:
    """Two-DOF and power-split verdicts with a reason for every failing design (module docstring)."""
    coef = minor_coefficients(space.n_pgs, space.columns)
    ev_ok, mg_ok = _nonzero(coef, (E, O)), _nonzero(coef, (MG1, MG2))
    two_dof = ev_ok & mg_ok
    mg1 = (_nonzero(coef, (E, MG2)), _nonzero(coef, (O, MG2)))  # ω_MG1 depends on ω_e, on ω_out
    mg2 = (_nonzero(coef, (E, MG1)), _nonzero(coef, (O, MG1)))
    power_split = two_dof & ((mg1[0] & mg1[1]) | (mg2[0] & mg2[1]))
    via = " with the free-rolling shaft (Rule 5)" if space.n_pgs > 2 else ""
    reasons = []
    for d in range(len(two_dof)):
        parts = []
        if not ev_ok[d]:
            parts.append(f"D_EV rank-deficient for every K (det ≡ 0{via}): ω_e and ω_out do not follow from the MG speeds (Eq. 4.9)")
        if not mg_ok[d]:
            parts.append(f"D_MG rank-deficient for every K (det ≡ 0{via}): the MG speeds do not follow from ω_e and ω_out (Eq. 4.8)")
        if not parts and not power_split[d]:
            parts.append("series, no mechanical point for any K: " + "; ".join(
                f"{name} speed {_follows(e[d], o[d])}" for name, (e, o) in (("MG1", mg1), ("MG2", mg2))))
        reasons.append("; ".join(parts))
    return Feasibility(two_dof, power_split, reasons, coef)


def _follows(on_engine: bool, on_output: bool) -> str:
    if on_engine and on_output:
        return "depends on both (cannot happen in a series design)"
    return "∝ ω_e alone" if on_engine else "∝ ω_out alone"


def polynomial_text(coefficients, n_pgs: int) -> str:
    """Σ c_T Π_{j∈T} R_j Π_{j∉T} S_j as text (the homogenised minor), ``0`` if all c_T are 0."""
    terms = []
    for t, c in enumerate(coefficients):
        if c == 0:
            continue
        monomial = "*".join(f"R{j + 1}" if (t >> j) & 1 else f"S{j + 1}" for j in range(n_pgs))
        terms.append((int(c), monomial))
    return _join(terms)


def k_polynomial_text(coefficients, n_pgs: int) -> str:
    """Σ c_T Π_{j∈T} K_j as text (the minor at S_j = 1), sign chosen so the leading term is positive
    (for ``... = 0`` conditions)."""
    terms = []
    for t, c in sorted(enumerate(coefficients), key=lambda tc: -bin(tc[0]).count("1")):
        if c != 0:
            terms.append((int(c), "*".join(f"K{j + 1}" for j in range(n_pgs) if (t >> j) & 1) or "1"))
    if terms and terms[0][0] < 0:
        terms = [(-c, m) for c, m in terms]
    return _join(terms)


def _join(terms: list[tuple[int, str]]) -> str:
    if not terms:
        return "0"
    out = ""
    for i, (c, m) in enumerate(terms):
        body = m if abs(c) == 1 and m != "1" else (str(abs(c)) if m == "1" else f"{abs(c)}*{m}")
        out += ("-" if c < 0 else "") + body if i == 0 else (" - " if c < 0 else " + ") + body
    return out


def rank_columns(space: PGSpace, verdict: Feasibility) -> pd.DataFrame:
    """The rank stage's columns (:data:`splitsearch.screen.rank.COLUMNS`) for every design."""
    coef, n = verdict.coefficients, space.n_pgs
    ev, mg = coef[:, PAIR_INDEX[(E, O)], :], coef[:, PAIR_INDEX[(MG1, MG2)], :]
    singular = []
    for d in range(len(coef)):
        parts = [f"{k_polynomial_text(c, n)} = 0" for c in (ev[d], mg[d]) if (c > 0).any() and (c < 0).any()]
        singular.append("; ".join(dict.fromkeys(parts)) if verdict.passed[d] else "")
    return pd.DataFrame({
        "passed": verdict.passed,
        "reason": verdict.reason,
        "det_D_EV": [polynomial_text(c, n) for c in ev],
        "det_D_MG": [polynomial_text(c, n) for c in mg],
        "singular_when": singular,
    })


def mechanical_points_at(coefficients: np.ndarray, ratios) -> list[tuple[Fraction | None, Fraction | None]]:
    """Exact mechanical points ω_e/ω_out with MG1 / MG2 at rest, at gear ratios K (module
    docstring), as :func:`splitsearch.design.model.analyze_mode` defines them: None where the MG's
    speed does not depend on ω_e (then it rests only with the output), or the design is singular at K."""
    m = minors_at(coefficients, ratios)
    out = []
    for row in m.tolist():
        if row[PAIR_INDEX[(MG1, MG2)]] == 0 or row[PAIR_INDEX[(E, O)]] == 0:
            out.append((None, None))
            continue
        e1, o1 = row[PAIR_INDEX[(E, MG2)]], row[PAIR_INDEX[(O, MG2)]]
        e2, o2 = row[PAIR_INDEX[(E, MG1)]], row[PAIR_INDEX[(O, MG1)]]
        out.append((Fraction(-o1, e1) if e1 else None, Fraction(-o2, e2) if e2 else None))
    return out
