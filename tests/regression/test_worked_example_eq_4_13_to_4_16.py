"""Section 4.3's worked example and section 4.1's count, Eqs. (4.5), (4.13)-(4.16)."""

import sympy as sp

from splitsearch.design.codes import Design, gear_substitutions
from splitsearch.design.model import mechanical_points


def test_eq_4_15_D_at_k_equals_2():
    d = Design.parse("R0 CC S0 0R")  # Eq. (4.13)
    assert d.D().subs(gear_substitutions(d, [2, 2])) == sp.Matrix([[-2, 0], [3, 3], [-1, 0], [0, -2]])


def test_eq_4_16_D_at_k_equals_2():
    d = Design.parse("R0 CC SS 0R")  # D_mode22 of Eq. (4.14)
    assert d.D().subs(gear_substitutions(d, [2, 2])) == sp.Matrix([[-2, 0], [3, 3], [-1, -1], [0, -2]])


def test_input_split_mechanical_point_is_exactly_1_5():
    mp = mechanical_points(Design.parse("R0 CC S0 0R"), [2, 2])
    assert mp.mg1 == sp.Rational(3, 2)  # exactly the lower launch bound: no rounding
    assert mp.mg2 is None  # MG2 is geared to the output only


def test_compound_candidate_mechanical_points_are_1_5_and_0():
    mp = mechanical_points(Design.parse("R0 CC SS 0R"), [2, 2])
    assert (mp.mg1, mp.mg2) == (sp.Rational(3, 2), 0)


def test_mode_21_of_eq_4_14_locks_engine_node():
    """D_mode21: -S2 on the engine row; the engine must stop for the synchronous shift (Fig. 4.7a)."""
    d = Design.parse("RS CC S0 0R")
    R1, S1 = d.gear_symbols()[0]
    R2, S2 = d.gear_symbols()[1]
    assert d.D() == sp.Matrix([[-R1, -S2], [R1 + S1, R2 + S2], [-S1, 0], [0, -R2]])
