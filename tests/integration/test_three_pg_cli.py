"""`splitsearch enumerate --pgs 3` end to end, and the screening stages on its rank table (issue 16)."""

import json
from pathlib import Path

import pandas as pd
import pytest

from splitsearch.cli import main
from splitsearch.design.pg_space import canonical_code
from splitsearch.study import report

ROOT = Path(__file__).resolve().parents[2]
GM = canonical_code("R00 00C SR0 0SS CC0")


@pytest.fixture(scope="module")
def three_pg_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("three")
    assert main(["enumerate", "--pgs", "3", "--run", str(run)]) == 0
    return run


def test_enumerate_three_pg_writes_both_tables_and_the_counts_per_step(three_pg_run):
    run = three_pg_run
    enum = pd.read_parquet(run / "enumerate.parquet")
    rank = pd.read_parquet(run / "rank.parquet")
    csv = pd.read_csv(run / "rank.csv", keep_default_na=False)
    assert len(enum) == len(rank) == len(csv) == 62712 == enum["design"].nunique()
    assert list(rank["design"]) == list(enum["design"]) == list(csv["design"])
    assert {"passed", "reason", "det_D_EV", "det_D_MG", "singular_when"} <= set(rank.columns)
    assert (rank.loc[rank["passed"], "reason"] == "").all() and (rank.loc[~rank["passed"], "reason"] != "").all()
    assert set(enum["mg_swapped"]) == set(enum["design"])  # the MG-swapped twin of every design is in the table
    summary = json.loads((run / "summary.json").read_text())
    e = summary["enumerate"]
    assert (e["designs"], e["two_dof"], e["power_split"]) == (62712, int(rank["passed"].sum()) + e["reasons"]["series (no mechanical point)"], int(rank["passed"].sum()))
    assert sum(e["reasons"].values()) == e["designs"] - e["power_split"]
    assert e["steps"]["designs"] == e["designs"] and e["published_power_split"] == ["GM 3-PG two-mode mode 1"]
    assert summary["rank"]["in"] == 62712 and summary["rank"]["passed"] == e["power_split"]
    gm = rank.set_index("design").loc[GM]
    assert gm["passed"] and gm["published"] == "GM 3-PG two-mode mode 1"


def test_mechanical_point_and_drivability_read_the_three_pg_rank_table(three_pg_run, tmp_path, capsys):
    rank = pd.read_parquet(three_pg_run / "rank.parquet")
    subset = pd.concat([rank[rank["design"] == GM], rank[rank["passed"]].iloc[:30], rank[~rank["passed"]].iloc[:5]])
    run = report.prepare_run_dir(tmp_path / "run")
    report.write_table(subset.reset_index(drop=True), run, "rank")
    config = str(ROOT / "configs/screening_thesis.toml")
    assert main(["screen", "--stage", "mechanical-point", "--from", "rank", "--run", str(run), "--config", config]) == 0
    mp = pd.read_parquet(run / "mechanical-point.parquet")
    assert len(mp) == int(subset["passed"].sum())  # the rank survivors, every one kept
    assert mp.set_index("design").loc[GM, "launch_mp"] == "3/2"
    survivors = mp[mp["passed"]]
    assert GM in set(survivors["design"])
    assert main(["screen", "--stage", "drivability", "--from", "mechanical-point", "--run", str(run), "--config", config]) == 0
    drive = pd.read_parquet(run / "drivability.parquet")
    assert list(drive["design"]) == list(survivors["design"]) and drive["reason"].map(bool).eq(~drive["passed"]).all()
    capsys.readouterr()


@pytest.mark.parametrize("pgs", ["4", "1", "0"])
def test_other_pgs_is_one_error_line_and_writes_nothing(tmp_path, capsys, pgs):
    run = tmp_path / "nothing"
    assert main(["enumerate", "--pgs", pgs, "--run", str(run)]) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith("error: --pgs") and "2 or 3" in err
    assert not run.exists()
