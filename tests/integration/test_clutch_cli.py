"""`splitsearch modes` and `splitsearch screen --stage clutches` end to end (in-process)."""

import json

import pandas as pd
import pytest

from splitsearch.cli import main
from splitsearch.design.codes import Design
from splitsearch.screen.rank import rank_stage
from splitsearch.study import report


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_modes_json_gm_two_mode(capsys):
    code, out, _ = run_cli(capsys, "modes", "C0 0C S0 RS", "--clutch", "R2-G", "--clutch", "R2-MG1", "--json")
    assert code == 0
    records = json.loads(out)
    assert [(r["engaged"], r["class"], r["design"], r["ratio"], r["mps"]) for r in records] == [
        ([], "neutral", None, None, []),
        (["R2-G"], "input_split", "C0 0C S0 RS", None, ["2"]),
        (["R2-MG1"], "compound_split", "C0 0C SR RS", None, ["2", "1/2"]),
        (["R2-G", "R2-MG1"], "fixed_gear", None, "2", []),
    ]
    assert all(r["dof"] in (1, 2, 3) for r in records)


def test_modes_table_and_ratios(capsys):
    code, out, _ = run_cli(capsys, "modes", "0 C 0 S", "--clutch", "engine-MG1", "--clutch", "R1-MG1", "--clutch", "R1-G", "--k", "2")
    assert code == 0
    assert '"0 C 0 S" --clutch R1-G --clutch R1-MG1 --clutch engine-MG1' in out  # canonical order
    assert "series" in out and "output_split" in out and "ev (2 MG)" in out
    code, out, _ = run_cli(capsys, "modes", "C0 0C S0 RS", "--clutch", "R2-G", "--k1", "3", "--k2", "2", "--json")
    # MG1 at rest: (K1 + 1) w_e = K1 w_MG2 and (K2 + 1) w_out = w_MG2, so w_e/w_out = 3 * 3/4 at K1 = 3, K2 = 2
    assert json.loads(out)[1]["mps"] == ["9/4"]


@pytest.mark.parametrize(
    "argv, words",
    [
        (["C0 0C S0 RS", "--clutch", "R2-Q7"], "unknown member 'Q7'"),
        (["C0 0C S0 RS", "--clutch", "MG1-MG1"], "joins MG1 to itself"),
        (["C0 0C S0 RS", "--clutch", "S1-MG1"], "already permanently connected"),
        (["C0 0C S0 RS", *sum((["--clutch", t] for t in ("R2-G", "R2-MG1", "R2-engine", "R2-output", "engine-G", "MG1-G", "MG2-G")), [])], "at most 6"),
        (["C0 0C S0 RS", "--k", "2", "--k1", "3"], "give the gear ratios one way"),
        (["C0 0C S0 RS", "--k", "-1", "--k", "2"], "must be > 1"),
        (["C0 0C S0 RS", "--clutch", "R2-G", "--k", "2", "--k", "3", "--k", "9"], "2 gear ratio(s) needed, one per PG, got 3"),  # K3 was dropped
    ],
)
def test_modes_bad_input_one_line_exit_2(capsys, argv, words):
    code, out, err = run_cli(capsys, "modes", *argv)
    assert code == 2 and out == ""
    assert err.startswith("error: ") and words in err and err.count("\n") == 1


def test_modes_from_a_topology_file(tmp_path, capsys):
    good = tmp_path / "volt.toml"
    good.write_text('name = "Volt gen 1"\ncode = "0 C 0 S"\nclutches = ["R1-G", "R1-MG1", "engine-MG1"]\ngear_ratios = [2.0]\n')
    code, out, _ = run_cli(capsys, "modes", "--file", str(good), "--json")
    assert code == 0 and len(json.loads(out)) == 8
    bad = tmp_path / "bad.toml"
    bad.write_text('code = "0 C 0 S"\nclutches = ["R1-X"]\n')
    code, _, err = run_cli(capsys, "modes", "--file", str(bad))
    assert code == 2 and "bad.toml" in err and "unknown member 'X'" in err
    typo = tmp_path / "typo.toml"
    typo.write_text('code = "0 C 0 S"\nclutch = ["R1-G"]\n')
    code, _, err = run_cli(capsys, "modes", "--file", str(typo))
    assert code == 2 and "clutch" in err


def test_screen_clutches_small_run(tmp_path, capsys):
    codes = ["C0 0C S0 RS", "R0 CC S0 0S", "C0 0C RS S0", "CR RC S0 0S", "C0 R0 SS 0R"]
    designs = pd.DataFrame({"design_id": [Design.parse(c).design_id for c in codes], "design": codes, "kind": [Design.parse(c).kind for c in codes]})
    report.write_table(rank_stage(designs), tmp_path, "rank")
    code, out, err = run_cli(capsys, "screen", "--stage", "clutches", "--run", str(tmp_path), "--jobs", "2")
    assert code == 0, err
    clutched = pd.read_parquet(tmp_path / "clutched.parquet")
    modes = pd.read_csv(tmp_path / "modes.csv", keep_default_na=False)
    summary = report.read_summary(tmp_path)["clutches"]
    survivors = int(rank_stage(designs)["passed"].sum())
    assert summary["steps"]["in"] == len(clutched) == 5 * sum(Design.parse(c).kind == "split+ratio" for c in codes if c in set(clutched["design"]))
    assert len(modes) == 4 * len(clutched) - 2 * clutched["design"].nunique()
    assert summary["designs_in"] == survivors
    assert {e["design"]: e["clutched"] for e in summary["thesis_mode_shift"]}["C0 0C S0 RS"] == ['"C0 0C S0 RS" --clutch R2-G --clutch R2-MG1']
    assert "thesis mode shift C0 0C S0 RS -> C0 0C SR RS" in out
    code, _, err = run_cli(capsys, "screen", "--stage", "clutches", "--run", str(tmp_path), "--from", "drivability")
    assert code == 2 and "allowed: rank" in err
    code, _, err = run_cli(capsys, "screen", "--stage", "clutches", "--run", str(tmp_path / "empty"))
    assert code == 2 and err.startswith("error: missing input table")
