"""Every D matrix of Table 3.1 and Eqs. (3.18)-(3.35), built from the connections in the text."""

import pytest
import sympy as sp

from splitsearch.design.codes import Design

R1, S1, R2, S2, R3, S3, Sf, Sr = sp.symbols("R1 S1 R2 S2 R3 S3 Sf Sr", positive=True)


def same(a: sp.Matrix, b: sp.Matrix) -> bool:
    return a.shape == b.shape and all(sp.simplify(x - y) == 0 for x, y in zip(a, b))


def same_column_space(a: sp.Matrix, b: sp.Matrix) -> bool:
    """a = b·M for an invertible M: the same kinematics and dynamics (Eq. 3.4 depends only on span D)."""
    return a.shape == b.shape and a.rank(simplify=True) == b.rank(simplify=True) == sp.Matrix.hstack(a, b).rank(simplify=True)


CASES = {
    # Table 3.1
    "Table 3.1 Prius THS": ("C R S out", sp.Matrix([[R1 + S1], [-R1], [-S1]])),
    "Table 3.1 Highlander": ("C0 RR S0 0S", sp.Matrix([[R1 + S1, 0], [-R1, -R2], [-S1, 0], [0, -S2]])),
    "Table 3.1 GM 2-PG mode 1 (Eq. 2.29)": ("C0 0C S0 RS", sp.Matrix([[R1 + S1, 0], [0, R2 + S2], [-S1, 0], [-R1, -S2]])),
    "Table 3.1 GM 2-PG mode 2 (Eq. 2.31)": ("C0 0C SR RS", sp.Matrix([[R1 + S1, 0], [0, R2 + S2], [-S1, -R2], [-R1, -S2]])),
    "Eq. 3.18 Timken mode 1": ("R0 CC S0 0S", sp.Matrix([[-R1, 0], [R1 + S1, R2 + S2], [-S1, 0], [0, -S2]])),
    "Eq. 3.19 Timken mode 2": ("R0 CC SR 0S", sp.Matrix([[-R1, 0], [R1 + S1, R2 + S2], [-S1, -R2], [0, -S2]])),
    "Eq. 4.1": ("C0 RC S0 0R", sp.Matrix([[R1 + S1, 0], [-R1, R2 + S2], [-S1, 0], [0, -R2]])),
    "Eq. 4.13": ("R0 CC S0 0R", sp.Matrix([[-R1, 0], [R1 + S1, R2 + S2], [-S1, 0], [0, -R2]])),
}

FULL = {
    "Eq. 3.21 GM 3-PG mode 1": (
        "R00 00C SR0 0SS CC0",
        sp.Matrix([[-R1, 0, 0], [0, 0, R3 + S3], [-S1, -R2, 0], [0, -S2, -S3], [R1 + S1, R2 + S2, 0]]),
    ),
    "Eq. 3.25 GM 3-PG mode 2": (
        "R00 CCC SR0 0SS 00R",
        sp.Matrix([[-R1, 0, 0], [R1 + S1, R2 + S2, R3 + S3], [-S1, -R2, 0], [0, -S2, -S3], [0, 0, -R3]]),
    ),
    "Eq. 3.30 Lexus GS450 mode 1": (
        "C00 RCC S00 00S 0S0 /pfr",
        sp.Matrix([[R1 + S1, 0, 0], [-R1, R2 - Sf, R2 + Sr], [-S1, 0, 0], [0, 0, -Sr], [0, Sf, 0]]),
    ),
    "Eq. 3.33 Lexus GS450 mode 2": (
        "C00 RCC S00 00S 0RR /pfr",
        sp.Matrix([[R1 + S1, 0, 0], [-R1, R2 - Sf, R2 + Sr], [-S1, 0, 0], [0, 0, -Sr], [0, -R2, -R2]]),
    ),
}

# Rule 5 reductions as printed, with the column whose force the thesis solves from the free row.
REDUCED = {
    "Eq. 3.24 (Table 3.1 GM 3-PG mode 1)": (
        "R00 00C SR0 0SS CC0",
        (1,),
        sp.Matrix([[-R1, 0], [0, R3 + S3], [-S1 + (R1 + S1) / (R2 + S2) * R2, 0], [(R1 + S1) / (R2 + S2) * S2, -S3]]),
    ),
    "Eq. 3.27 (Table 3.1 GM 3-PG mode 2)": (
        "R00 CCC SR0 0SS 00R",
        (2,),
        sp.Matrix([[-R1, 0], [R1 + S1, R2 + S2], [-S1, -R2], [0, -S2]]),
    ),
    "Eq. 3.32 (Table 3.1 Lexus mode 1)": (
        "C00 RCC S00 00S 0S0 /pfr",
        (1,),
        sp.Matrix([[R1 + S1, 0], [-R1, R2 + Sr], [-S1, 0], [0, -Sr]]),
    ),
    "Eq. 3.35 (Table 3.1 Lexus mode 2)": (
        "C00 RCC S00 00S 0RR /pfr",
        (1,),
        sp.Matrix([[R1 + S1, 0], [-R1, Sf + Sr], [-S1, 0], [0, -Sr]]),
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_two_pg_and_single_pg_D(name):
    code, expected = CASES[name]
    assert same(Design.parse(code).D(), expected)


@pytest.mark.parametrize("name", list(FULL))
def test_rules_1_to_4_D_of_three_pg_designs(name):
    code, expected = FULL[name]
    assert same(Design.parse(code).D_full(), expected)


@pytest.mark.parametrize("name", list(REDUCED))
def test_rule_5_reduction_as_printed(name):
    code, eliminate, expected = REDUCED[name]
    design = Design.parse(code)
    assert same(design.D(eliminate=eliminate), expected)
    # the default elimination choice gives an equivalent model
    assert same_column_space(design.D(), expected)


def test_rule_5_elimination_choice_does_not_change_the_model():
    design = Design.parse("C00 RCC S00 00S 0RR /pfr")
    a, b = design.D(eliminate=(1,)), design.D(eliminate=(2,))
    assert not same(a, b)  # the printed matrix is one of several equivalent forms
    assert same_column_space(a, b)


def test_a_wrong_matrix_is_not_equivalent():
    design = Design.parse("C00 RCC S00 00S 0RR /pfr")
    wrong = sp.Matrix([[R1 + S1, 0], [-R1, Sf - Sr], [-S1, 0], [0, -Sr]])
    assert not same_column_space(design.D(), wrong)
