"""Physical feasibility of a design, a property of its D (thesis section 4.1, Eqs. 4.6-4.9).

A design is a feasible power-split powertrain iff its gear system has two degrees of freedom,
i.e. iff D_EV (engine and output rows) and D_MG (the two MG rows) both have full rank: then
Eq. (4.8) gives the MG speeds from ω_e and ω_out and Eq. (4.9) the converse.

The rank is decided **symbolically**, for generic positive ring and sun radii: a 2×2 block has
full rank iff its determinant, a polynomial in R_i, S_i, is not identically zero. A check at one
numeric gear ratio can be wrong both ways. It rejects designs that are singular only at that
ratio: e.g. ``C0 CR S0 0S``-like designs whose det is R1·S2 − R2·S1 vanish exactly when K1 = K2,
so the thesis's screening ratio K1 = K2 = 2 would discard them although any other ratios make
them two-DOF. And floating-point round-off can make a singular block look regular (a det of
1e-16 instead of 0). The ``singular_when`` column lists the factors of the determinants that can
vanish for positive radii, in terms of K_i = R_i/S_i, so later stages know which ratios to avoid.
"""

from __future__ import annotations

import functools

import sympy as sp

from splitsearch.design.codes import Design
from splitsearch.design.model import split_D


def check_design(design: Design) -> dict:
    """Rank check of one design (Eqs. 4.6-4.9); returns the stage's columns for it (a fresh dict).
    Memoised per design: the symbolic determinants take ~0.4 s, and a powertrain is built for the
    same design many times (the drivability stage's sizing builds one per rating tried)."""
    return dict(_check_design(design))


@functools.lru_cache(maxsize=4096)
def _check_design(design: Design) -> dict:
    D_full = design.D_full()
    reasons = []
    for label, i in zip(design.row_labels, range(D_full.rows)):
        if all(e == 0 for e in D_full.row(i)):
            reasons.append(f"{label} not connected to any gear")
    D = design.D_kinematic()
    D_ev, D_mg = split_D(D)
    det_ev = _simplified_det(D_ev)
    det_mg = _simplified_det(D_mg)
    if det_ev == 0:
        reasons.append("D_EV rank-deficient (det ≡ 0): ω_e and ω_out do not follow from the MG speeds (Eq. 4.9)")
    if det_mg == 0:
        reasons.append("D_MG rank-deficient (det ≡ 0): the MG speeds do not follow from ω_e and ω_out (Eq. 4.8)")
    passed = not reasons
    return {
        "passed": passed,
        "reason": "; ".join(reasons),
        "det_D_EV": str(det_ev),
        "det_D_MG": str(det_mg),
        "singular_when": "; ".join(_vanishing_factors(design, [det_ev, det_mg])) if passed else "",
    }


def _simplified_det(block: sp.Matrix) -> sp.Expr:
    det = sp.cancel(block.det(method="berkowitz"))
    return sp.factor(det) if det != 0 else det


def _vanishing_factors(design: Design, dets) -> list[str]:
    """Factors of the determinants that can be zero for positive radii, as ``expr(K) = 0``."""
    subs, ks = {}, []
    for j, (ring, sun) in enumerate(design.gear_symbols()):
        if design.pg_kinds[j] == "p":
            k = sp.Symbol(f"K{j + 1}", positive=True)
            subs[ring] = k * sun
            ks.append(k)
    out = []
    for det in dets:
        expr = sp.factor(sp.cancel(det.subs(subs)))
        numerator, _ = sp.fraction(expr)
        for factor, _power in sp.factor_list(numerator)[1]:
            poly = sp.Poly(factor, *sorted(factor.free_symbols, key=lambda s: s.name))
            if any(c < 0 for c in poly.coeffs()) and any(c > 0 for c in poly.coeffs()):
                text = f"{factor} = 0"
                if text not in out:
                    out.append(text)
    return out
