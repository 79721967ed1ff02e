"""The clutches stage (splitsearch.screen.clutches) and its brute-force twin (tests/unit/clutch_twin.py)."""

import random
from fractions import Fraction

import pandas as pd
import pytest

from conftest import _rank_table  # the session's rank table (a module fixture cannot take the per-test copy)

import clutch_twin
from splitsearch.design.clutch import Topology
from splitsearch.design.codes import Design
from splitsearch.parallel import JoblibRunner, SequentialRunner
from splitsearch.screen.clutches import check_clutched, clutches_stage, placements, stage_counts
from splitsearch.screen.criteria import ScreeningCriteria


@pytest.fixture(scope="module")
def survivors():
    rank_table = _rank_table()
    return rank_table[rank_table["passed"]][["design_id", "design", "kind"]].reset_index(drop=True)


def test_placements_five_per_grounded_node_none_without(survivors):
    counts = {kind: {len(placements(Design.parse(c))) for c in group["design"]} for kind, group in survivors.groupby("kind")}
    assert counts == {"split+ratio": {5}, "split+split": {0}}
    names = [terms for _, terms in placements(Design.parse("C0 0C S0 RS"))]
    assert names == [("R2-G",), ("R2-G", "R2-engine"), ("R2-G", "R2-output"), ("R2-G", "R2-MG1"), ("R2-G", "R2-MG2")]
    assert [t for _, t in placements(Design.parse("C0 0C S0 RS"), max_clutches=1)] == [("R2-G",)]


def test_thesis_mode_shift_survivors_are_single_clutched_designs():
    """Section 4.3's survivors (GM two-mode, Timken two-mode) pass as one topology each:
    launch in input split at the MP, shift at MG1 standstill to the compound split."""
    for code, launch_mp, cruise_mp, name, idle in (
        ("C0 0C S0 RS", "2", "1/2", "GM 2-PG two-mode", "neutral"),
        ("R0 CC S0 0S", "3/2", "3/4", "Timken two-mode", "one_mg_split"),
    ):
        row, modes = check_clutched(code, ("R2-G", "R2-MG1"), ScreeningCriteria())
        assert row["passed"] and row["in_table_3_1"] and name in row["published"]
        assert (row["launch_class"], row["launch_mp"], row["cruise_class"], row["cruise_value"]) == ("input_split", launch_mp, "compound_split", cruise_mp)
        assert row["shift_ratio"] == launch_mp and row["clutch_changes"] == 2
        assert [m["class"] for m in modes] == [idle, "input_split", "compound_split", "fixed_gear"]


def test_best_list_puts_hybrid_launch_first_and_merges_mg_twins():
    from splitsearch.screen.clutches import best

    rows = [check_clutched(code, terms, ScreeningCriteria())[0] for code, terms in (
        ("C0 0C RS S0", ("R2-G", "R2-MG2")), ("C0 0C S0 RS", ("R2-G", "R2-MG1")), ("0C C0 R0 SS", ("R2-G", "R2-MG1")),
        ("R0 CC 0S S0", ("R2-G", "R2-MG2")),
    )]
    ranked = best(pd.DataFrame(rows), 5)
    assert [r["topology"] for r in ranked] == [
        '"C0 0C RS S0" --clutch R2-G --clutch R2-MG2',  # launch MP 2, twin of the GM two-mode (listed once)
        '"R0 CC 0S S0" --clutch R2-G --clutch R2-MG2',  # launch MP 3/2
        '"0C C0 R0 SS" --clutch R2-G --clutch R2-MG1',  # EV launch
    ]


def test_stage_is_independent_of_the_runner(survivors):
    sample = survivors[survivors["kind"] == "split+ratio"].iloc[::24]
    a, ma = clutches_stage(sample, ScreeningCriteria(), SequentialRunner(), chunks=1)
    b, mb = clutches_stage(sample, ScreeningCriteria(), JoblibRunner(2), chunks=5)
    pd.testing.assert_frame_equal(a, b)
    pd.testing.assert_frame_equal(ma, mb)
    assert len(ma) == 4 * len(a) - 2 * len(sample)  # 2 states for a brake alone, 4 with a clutch too


@pytest.mark.parametrize("seed", [None, 15])
def test_brute_force_twin_agrees_exactly(survivors, seed):
    """The twin (floats, SVD ranks, BFS, torque matroid for Rule 5) gives the same classes for
    every mode and the same counts at every step, at K = (2, 2) and at random rational ratios."""
    if seed is None:
        ks = (Fraction(2), Fraction(2))
    else:
        rng = random.Random(seed)
        ks = tuple(Fraction(rng.randint(11, 90), rng.choice([4, 8, 16])) for _ in range(2))  # exact as floats
    codes = survivors.loc[survivors["kind"] == "split+ratio", "design"].iloc[::3].tolist() + ["C0 0C S0 RS", "R0 CC S0 0S"]
    table = survivors[survivors["design"].isin(codes)]
    criteria = ScreeningCriteria(gear_ratios=[float(k) for k in ks])
    clutched, modes = clutches_stage(table, criteria)
    mine = stage_counts(clutched, len(table))
    assert {k: mine[k] for k in ("steps", "by_placement")} == clutch_twin.counts(table["design"].tolist(), ks)
    for _, row in clutched.iterrows():
        topo = Topology.parse(row["design"], row["clutches"].split())
        twin = clutch_twin.screen(row["design"], [(c.a, c.b) for c in topo.clutches], ks)[0]
        assert sorted(twin) == sorted(m.cls for m in topo.modes(ks)), row["topology"]
    assert mine["steps"]["in"] == 5 * (len(set(codes)))
