"""The n-PG space of permanent connections (issue 16): enumeration, exact rank and power split.

Each fast path has a slow, obvious twin here: a brute-force enumeration over ordered PG tuples,
sympy determinants of D (Rules 1-4) and the symbolic Rule-5 reduction of :meth:`Design.D`."""

import itertools
import random

import numpy as np
import pytest
import sympy as sp

from splitsearch.design.codes import Design, gear_substitutions
from splitsearch.design.feasibility import PAIR_INDEX, E, O, MG1, MG2, check_space, mechanical_points_at, polynomial_text
from splitsearch.design.kinematics import kinematic_D_exact
from splitsearch.design.model import analyze_mode, mg_speed_matrix
from splitsearch.design.pg_space import canonical_code, check_pgs, column_indices, enumerate_space, mg_swapped
from splitsearch.design.rank import check_design as symbolic_rank
from splitsearch.errors import ConfigError, DesignCodeError, SingularDesignError
from splitsearch.screen.criteria import ScreeningCriteria
from splitsearch.screen.rank import rank_stage

import pandas as pd

GM_MODE_1 = "R00 00C SR0 0SS CC0"


@pytest.fixture(scope="module")
def three():
    """(space, verdict, codes) of the three-PG space, once per module."""
    space = enumerate_space(3)
    return space, check_space(space), space.codes


def _brute_force_count(n_pgs: int) -> int:
    """Every ordered tuple of node placements, the rules checked one by one, PG orders merged by a set."""
    shafts = ["E", "O", "MG1", "MG2", "G"] + (["F"] if n_pgs == 3 else [])
    placements = [p for p in itertools.product(shafts, repeat=3) if len(set(p)) == 3]  # no shaft holds two nodes of one PG
    seen = set()
    for pgs in itertools.product(placements, repeat=n_pgs):
        nodes = [s for p in pgs for s in p]
        if not all(s in nodes for s in ("E", "O", "MG1", "MG2")):
            continue
        if n_pgs == 3 and nodes.count("F") < 2:  # exactly one free shaft, holding at least two nodes
            continue
        seen.add(tuple(sorted(pgs)))
    return len(seen)


def test_two_pg_counts_756_576_504_and_the_504_are_todays_rank_survivors(passing_codes):
    space = enumerate_space(2)
    verdict = check_space(space)
    assert (len(space), int(verdict.two_dof.sum()), int(verdict.passed.sum())) == (756, 576, 504)
    assert set(np.array(space.codes)[verdict.passed]) == set(passing_codes)  # same canonical codes as design/space.py
    assert len(space) == _brute_force_count(2)


def test_three_pg_count_equals_brute_force(three):
    assert len(three[0]) == _brute_force_count(3) == 62712


def test_canonical_order_merges_pg_orders_and_keeps_mg_swaps_apart(three):
    design = Design.parse(GM_MODE_1)
    codes = {canonical_code(" ".join("".join(row[j] for j in order) for row in design.rows))
             for order in itertools.permutations(range(3))}
    assert codes == {canonical_code(GM_MODE_1)} == {"0R0 00C RS0 S0S CC0"}
    space_codes = set(three[2])
    assert canonical_code(GM_MODE_1) in space_codes and mg_swapped(GM_MODE_1) in space_codes
    assert mg_swapped(GM_MODE_1) != canonical_code(GM_MODE_1)


def _sample(verdict, rng, k=12):
    passed = np.flatnonzero(verdict.passed)
    series = np.flatnonzero(verdict.two_dof & ~verdict.power_split)
    rank_fail = np.flatnonzero(~verdict.two_dof)
    return [int(i) for group in (passed, series, rank_fail) for i in rng.sample(list(group), k)]


def test_verdicts_match_sympy_on_the_rule_5_reduced_D(three):
    """Two-DOF: :func:`splitsearch.design.rank.check_design` (symbolic Rule-5 reduction). Power
    split: some row of the symbolic Eq. (4.8) matrix N has both entries nonzero."""
    space, verdict, codes = three
    for i in _sample(verdict, random.Random(16)):
        design = Design.parse(codes[i])
        assert symbolic_rank(design)["passed"] == bool(verdict.two_dof[i]), codes[i]
        if verdict.two_dof[i]:
            N = mg_speed_matrix(design.D_kinematic())
            split = any(sp.cancel(N[r, 0]) != 0 and sp.cancel(N[r, 1]) != 0 for r in range(2))
            assert split == bool(verdict.power_split[i]), codes[i]
        else:
            assert "rank-deficient for every K" in verdict.reason[i]


def test_minor_coefficients_are_the_sympy_determinants(three):
    space, verdict, codes = three
    for i in _sample(verdict, random.Random(3), k=5):
        design = Design.parse(codes[i])
        D = design.D_full()
        names = {s.name: s for pair in design.gear_symbols() for s in pair}
        for (p, q) in ((E, O), (MG1, MG2), (E, MG2), (O, MG1)):
            expected = sp.expand(D.extract([p, q, 4], [0, 1, 2]).det())
            got = sp.sympify(polynomial_text(verdict.coefficients[i, PAIR_INDEX[(p, q)]], 3), locals=names)
            assert sp.expand(got - expected) == 0, (codes[i], p, q)


def test_mechanical_points_from_minors_equal_analyze_mode_at_distinct_ratios(three):
    space, verdict, codes = three
    ratios = [2, 3, 5]
    picks = [i for i in _sample(verdict, random.Random(7)) if verdict.two_dof[i]]
    mps = mechanical_points_at(verdict.coefficients[picks], ratios)
    for i, (mp1, mp2) in zip(picks, mps):
        try:
            a = analyze_mode(Design.parse(codes[i]), ratios)
            expected = (a.mp_mg1, a.mp_mg2)
        except SingularDesignError:
            expected = (None, None)
        assert [None if m is None else sp.Rational(m.numerator, m.denominator) for m in (mp1, mp2)] == list(expected), codes[i]


def test_exact_rule_5_D_equals_the_symbolic_reduction(three):
    codes = three[2]
    for code in random.Random(5).sample(codes, 20) + [canonical_code(GM_MODE_1)]:
        design = Design.parse(code)
        symbolic = design.D_kinematic().subs(gear_substitutions(design, [2, 3, 5]))
        assert (symbolic - sp.Matrix(kinematic_D_exact(design, [2, 3, 5]))).applyfunc(sp.simplify) == sp.zeros(4, 2), code


def test_rank_stage_keeps_order_and_mixes_two_and_three_pg_rows(rank_table, three):
    space, verdict, codes = three
    picks = random.Random(11).sample(range(len(codes)), 30)
    two = rank_table.sample(10, random_state=1)[["design_id", "design", "kind"]]
    three = pd.DataFrame({"design_id": [f"x{i}" for i in picks], "design": [codes[i] for i in picks], "kind": "three"})
    table = pd.concat([three.iloc[:15], two, three.iloc[15:]], ignore_index=True)
    out = rank_stage(table)
    assert out["design"].tolist() == table["design"].tolist()
    got3 = out[out["kind"] == "three"]
    assert got3["passed"].tolist() == [bool(verdict.passed[i]) for i in picks]
    assert got3["reason"].tolist() == [verdict.reason[i] for i in picks]
    got2 = out[out["kind"] != "three"].set_index("design")
    assert (got2["passed"] == rank_table.set_index("design").loc[got2.index, "passed"]).all()


def test_column_indices_reject_designs_outside_the_space():
    with pytest.raises(DesignCodeError, match="not in the space of permanent connections"):
        column_indices(Design.parse("C R S out"))
    assert len(column_indices(Design.parse(GM_MODE_1))) == 3


@pytest.mark.parametrize("bad", [1, 4, True, "3", 2.0])
def test_pgs_other_than_2_or_3_is_a_config_error(bad):
    with pytest.raises(ConfigError, match="--pgs .*allowed: 2 or 3"):
        check_pgs(bad)


def test_screening_ratios_extend_to_a_third_pg():
    assert ScreeningCriteria().ratios_for(3) == [2.0, 2.0, 2.0]
    assert ScreeningCriteria(gear_ratios=[2.0, 2.5]).ratios_for(3) == [2.0, 2.5, 2.5]
    assert ScreeningCriteria(gear_ratios=[2.0, 2.5, 3.0]).ratios_for(2) == [2.0, 2.5]
