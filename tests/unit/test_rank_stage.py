import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from splitsearch.design.codes import Design, gear_substitutions
from splitsearch.design.model import split_D
from splitsearch.parallel import JoblibRunner, SequentialRunner
from splitsearch.screen.rank import check_design, rank_stage
from splitsearch.design.space import enumerate_designs


def test_counts_of_the_rank_stage(rank_table):
    by_kind = rank_table.groupby("kind")["passed"].sum().to_dict()
    assert by_kind == {"split+ratio": 288, "split+split": 216}
    assert rank_table["passed"].sum() == 504
    assert len(rank_table) == 1164  # no row dropped


def test_published_two_pg_designs_pass():
    for code in ["C0 0C S0 RS", "C0 0C SR RS", "R0 CC S0 0S", "R0 CC SR 0S", "C0 RR S0 0S", "C0 RC S0 0R"]:
        result = check_design(Design.parse(code))
        assert result["passed"], code
        assert result["reason"] == ""


def test_engine_tied_to_output_fails_fig_4_2():
    """Engine and output on the two nodes of a power-ratio PG (Fig. 4.2): the MGs are left with one
    constraint for two speeds, so D_MG is singular."""
    result = check_design(Design.parse("CR 0C S0 R0"))
    assert not result["passed"]
    assert result["reason"].startswith("D_MG rank-deficient")


def test_both_mgs_on_a_ratio_pg_fail_on_D_EV():
    result = check_design(Design.parse("C0 R0 SC 0S"))
    assert not result["passed"] and result["reason"].startswith("D_EV rank-deficient")


def test_unconnected_shaft_fails_with_its_name():
    result = check_design(Design.parse("CC RR SS 00"))
    assert not result["passed"] and "MG2 not connected to any gear" in result["reason"]


def test_every_self_mirror_design_fails(rank_table):
    self_mirror = rank_table[rank_table["design"] == rank_table["mirror"]]
    assert len(self_mirror) == 24
    assert not self_mirror["passed"].any()
    assert self_mirror["reason"].str.contains("not connected").all()


def test_generic_rank_differs_from_a_check_at_one_ratio(rank_table):
    """Designs singular only at K1 = K2 pass symbolically; a numeric check at K = 2 would reject them."""
    flagged = rank_table[rank_table["passed"] & rank_table["singular_when"].str.contains("K1 - K2")]
    assert len(flagged) > 0
    for code in flagged["design"].head(5):
        d = Design.parse(code)
        at_k2 = d.D_kinematic().subs(gear_substitutions(d, [2, 2]))
        dets = [sp.simplify(block.det()) for block in split_D(at_k2)]
        assert 0 in dets
        at_other = d.D_kinematic().subs(gear_substitutions(d, [2, 3]))
        assert all(sp.simplify(block.det()) != 0 for block in split_D(at_other))


ALL_CODES = enumerate_designs()["design"].tolist()


@settings(max_examples=80, deadline=None)
@given(code=st.sampled_from(ALL_CODES))
def test_rank_is_unchanged_by_relabelling_the_pgs(code):
    d = Design.parse(code)
    assert check_design(d)["passed"] == check_design(d.swapped())["passed"]


def test_rank_stage_is_identical_for_any_runner():
    table = enumerate_designs().iloc[::7].reset_index(drop=True)  # 167 designs of both kinds
    sequential = rank_stage(table, runner=SequentialRunner())
    parallel = rank_stage(table, runner=JoblibRunner(2))
    assert sequential.equals(parallel)
    assert sequential["passed"].any() and not sequential["passed"].all()
