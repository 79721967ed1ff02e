from splitsearch.design.codes import Design
from splitsearch.design.space import enumerate_designs, ratio_columns, space_summary, split_columns


def test_column_counts_eqs_4_3_and_4_4():
    assert len(split_columns()) == 24 == len(set(split_columns()))
    assert len(ratio_columns()) == 36 == len(set(ratio_columns()))
    assert all(sorted(c.replace("0", "")) == ["C", "R", "S"] for c in split_columns())
    assert all(len(c.replace("0", "")) == 2 for c in ratio_columns())


def test_enumeration_counts_and_reconciliation_with_eq_4_5():
    table = enumerate_designs()
    summary = space_summary(table)
    assert summary["found"] == {"split+ratio": 864, "split+split": 300}
    assert summary["thesis_total"] == 1152
    assert summary["split_split_self_mirror"] == 24
    assert summary["total_found"] == 1164 == summary["thesis_total"] + 24 // 2


def test_no_design_appears_twice_even_after_swapping_pgs():
    table = enumerate_designs()
    assert table["design"].is_unique and table["design_id"].is_unique
    seen = set()
    for code in table["design"]:
        d = Design.parse(code)
        key = frozenset({d.code, d.swapped().code})
        assert key not in seen
        seen.add(key)


def test_mirror_column_is_the_swapped_design():
    table = enumerate_designs()
    for code, mirror in zip(table["design"], table["mirror"]):
        assert Design.parse(code).swapped().code == mirror


def test_split_ratio_designs_put_the_split_pg_first():
    table = enumerate_designs()
    for code in table.loc[table["kind"] == "split+ratio", "design"]:
        d = Design.parse(code)
        assert d.pg_class(0) == "split" and d.pg_class(1) == "ratio"


def test_enumeration_is_deterministic():
    assert enumerate_designs().equals(enumerate_designs())
