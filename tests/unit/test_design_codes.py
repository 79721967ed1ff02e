import pytest
import sympy as sp

from splitsearch.design.catalog import TABLE_3_1
from splitsearch.design.codes import Design, gear_substitutions
from splitsearch.errors import DesignCodeError
from splitsearch.design.space import enumerate_designs


def all_published_codes():
    return [code for p in TABLE_3_1 for code in p.modes]


@pytest.mark.parametrize("code", all_published_codes())
def test_published_codes_round_trip(code):
    assert Design.parse(code).code == code
    assert Design.parse(Design.parse(code).code) == Design.parse(code)


def test_every_enumerated_code_round_trips():
    table = enumerate_designs()
    for code in table["design"]:
        assert Design.parse(code).code == code


def test_code_normalisation_is_canonical():
    assert Design.parse("  c0  0c s0 rs ").code == "C0 0C S0 RS"
    assert Design.parse("C R S OUT").code == "C R S out"


@pytest.mark.parametrize(
    "code, fragment",
    [
        ("", "empty"),
        ("C0 0C S0", "expected at least 4"),
        ("C0 0C SO RS", "digit 0, not the letter O"),
        ("C0 0C SX RS", "allowed characters"),
        ("C0 CC S0 RS", "carrier of PG1 is on 2 shafts"),
        ("C0 0C S0 R", "different lengths"),
        ("C0 0C S0 RS CC", "need 4 shafts by Rule 2"),
        ("C0 0C 00 R0", "PG2 has 1 connected node"),
        ("C0 out S0 RS", "only as the 4th (MG2) group"),
        ("C R S R", "need 3 shafts"),
        ("C00 RCC S00 00S 0S0 /prf", "must follow its front set"),
        ("C00 RCC S00 00S 0S0 /pff", "must be followed by its rear set"),
        ("C00 RCC S00 00S 0S0 /pf", "one of p, f, r for each"),
        ("C00 RCC S00 00S 0S0 /pp", "one of p, f, r for each"),
        ("C00 RC0 S00 00S 0SC /pfr", "share one carrier"),
    ],
)
def test_malformed_codes_are_rejected_with_the_reason(code, fragment):
    with pytest.raises(DesignCodeError) as info:
        Design.parse(code)
    assert fragment in str(info.value)


def test_node_coefficients_rule_3():
    d = Design.parse("C0 0C S0 RS")
    R1, S1 = d.gear_symbols()[0]
    R2, S2 = d.gear_symbols()[1]
    assert d.D_full() == sp.Matrix([[R1 + S1, 0], [0, R2 + S2], [-S1, 0], [-R1, -S2]])


def test_ravigneaux_front_set_has_plus_sf():
    d = Design.parse("C00 RCC S00 00S 0S0 /pfr")
    (R1, S1), (R2, Sf), (R2b, Sr) = d.gear_symbols()
    assert R2 == R2b and Sf.name == "Sf" and Sr.name == "Sr"
    assert d.node_coefficient("S", 1) == Sf
    assert d.node_coefficient("C", 1) == R2 - Sf
    assert d.node_coefficient("C", 2) == R2 + Sr


def test_design_id_is_a_stable_function_of_the_code():
    d = Design.parse("C0 0C S0 RS")
    assert d.design_id == Design.parse(" C0 0C S0 RS").design_id
    assert d.design_id != Design.parse("C0 0C SR RS").design_id
    assert d.design_id == "d" + __import__("hashlib").sha1(b"C0 0C S0 RS").hexdigest()[:10]


def test_gear_substitutions_are_exact_rationals():
    d = Design.parse("C0 0C S0 RS")
    subs = gear_substitutions(d, [2.5, 2])
    assert subs[d.gear_symbols()[0][0]] == sp.Rational(5, 2)
    with pytest.raises(DesignCodeError):
        gear_substitutions(d, [2, -1])
