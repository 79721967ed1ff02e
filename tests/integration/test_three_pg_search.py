"""`splitsearch run --config` on a three-PG config (issue 16, item 5): a small search end to end,
its resumption, its independence of --jobs, the Table 3.1 column, and bad configs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from splitsearch.cli import main
from splitsearch.design.catalog import mg_twin, relation
from splitsearch.design.pg_space import canonical_code, mg_swapped

REPO = Path(__file__).resolve().parents[2]
GM = canonical_code("R00 00C SR0 0SS CC0")
TWINS = ("0R0 00C C00 SCR RS0", "0R0 00C SCR C00 RS0")  # MG-relabelled twins: the same vehicle, the same estimate
DESIGNS = [GM, *TWINS, "0R0 C0C R0S 0C0 SS0", "0R0 C0C S00 0CS RS0"]  # the last fails the launch at every rating (MG1 speed)
TIMING = ("solve_s", "ftp75_solve_s", "hwfet_solve_s")


def _config(run: Path, jobs: int = 1, compare: bool = True, **extra: str) -> str:
    search = extra.get("search", f"designs = {json.dumps(DESIGNS)}")
    return f"""
[run]
dir = "{run}"
jobs = {jobs}
{extra.get("run_extra", "")}
[search]
pgs = {extra.get("pgs", 3)}
criteria = "{REPO / 'configs/screening.toml'}"
{search}
{extra.get("stages", "")}
[estimate]
best = {extra.get("best", 2)}
end_s = {extra.get("estimate_end", 40)}
{extra.get("estimate", "")}
[ddp]
vehicle = "{REPO / 'configs/hmmwv.toml'}"
end_s = 40
charge = "penalty"
grid_steps = {{ engine_speed_rpm = 100, soc = 0.01, throttle = 0.1, mg1_torque_nm = 30 }}
[compare]
enabled = {extra.get("compare_enabled", str(compare).lower())}
designs = [{{ name = "GM 2-PG two-mode", design = "C0 0C S0 RS", mode2 = "C0 0C SR RS" }}]
"""


@pytest.fixture(scope="module")
def small_search(tmp_path_factory):
    root = tmp_path_factory.mktemp("three_pg_search")
    config = root / "small.toml"
    config.write_text(_config(root / "run"))
    assert main(["run", "--config", str(config)]) == 0
    return root, config


def test_small_search_end_to_end(small_search):
    root, _ = small_search
    run = root / "run"
    finalists = pd.read_csv(run / "finalists.csv", keep_default_na=False)
    summary = json.loads((run / "summary.json").read_text())
    funnel = {r["stage"]: (r["in"], r["passed"]) for r in summary["funnel"]}
    assert funnel["enumerate"] == (62712, 62712) and funnel["power split (rank)"] == (49536, 46440)
    assert funnel["mechanical-point"] == (len(DESIGNS), len(DESIGNS))  # each one has a launch MP at K = 2
    drive = pd.read_parquet(run / "drivability.parquet")
    sized = drive[drive["required_mg_kw"] < float("inf")]
    assert funnel["drivability: sized"] == (len(DESIGNS), len(sized)) and DESIGNS[-1] not in set(sized["design"])
    est = pd.read_parquet(run / "estimate.parquet")
    assert len(est) == 2 * len(sized) and set(est["cycle_name"]) == {"FTP75", "HWFET"}
    twin_est = est[est["design"].isin(TWINS)].sort_values(["cycle_name", "design"])["soc_corrected_mpg"].to_numpy()
    assert twin_est[0] == pytest.approx(twin_est[1], rel=1e-9) and twin_est[2] == pytest.approx(twin_est[3], rel=1e-9)
    # the best two by the estimator's combined mpg, ranked, each at its rating rounded up to 5 kW
    assert list(finalists["estimate_rank"]) == [1, 2] and finalists["combined_est_mpg"].is_monotonic_decreasing
    for _, r in finalists.iterrows():
        assert r["mg_kw_used"] % 5 == 0 and r["required_mg_kw"] <= r["mg_kw_used"] < r["required_mg_kw"] + 5
        assert 0 < r["ftp75_mpg"] < r["ftp75_est_mpg"] * 1.5 and r["ftp75_feasible"] and r["hwfet_feasible"]
    chosen = set(finalists["design"])
    assert not (set(TWINS) <= chosen)  # a design and its MG twin are one vehicle: at most one of them, naming the other
    for a, b in (TWINS, TWINS[::-1]):
        if a in chosen:
            assert b in finalists.set_index("design").loc[a, "same_vehicle"].split(";")
    assert finalists.set_index("design").loc[GM, "published"] == "mode 1 of GM 3-PG two-mode"
    points = sorted((run / "points").glob("*.json"))
    assert len(points) == 2 * 2 + 2  # finalists x cycles, and the two-PG design on both cycles
    compare = pd.read_csv(run / "compare.csv", keep_default_na=False)
    assert list(compare["name"]) == ["best three-PG", "GM 2-PG two-mode"] and compare["mg_kw"].nunique() == 1
    text = (run / "report.md").read_text()
    for needle in ("## Funnel", "## Finalists", "mode 1 of GM 3-PG two-mode", "estimate_vs_ddp.png", "## Against the best two-PG"):
        assert needle in text
    assert (run / "estimate_vs_ddp.png").stat().st_size > 0 and (run / "funnel.png").stat().st_size > 0


def test_rerun_reuses_every_stage_and_point(small_search, capsys):
    root, config = small_search
    run = root / "run"
    before = pd.read_csv(run / "finalists.csv", keep_default_na=False)
    stamps = {p.name: p.stat().st_mtime_ns for p in (run / "points").glob("*.json")}
    capsys.readouterr()
    assert main(["run", "--config", str(config)]) == 0
    out = capsys.readouterr().out
    for stage in ("enumerate", "mechanical-point", "drivability", "estimate"):
        assert f"{stage:<17} reused" in out
    assert "0 computed, 4 reused" in out
    assert {p.name: p.stat().st_mtime_ns for p in (run / "points").glob("*.json")} == stamps
    pd.testing.assert_frame_equal(pd.read_csv(run / "finalists.csv", keep_default_na=False), before)


def test_jobs_two_gives_the_same_finalists(small_search, tmp_path):
    root, _ = small_search
    run = tmp_path / "run2"
    run.mkdir()
    for name in ("enumerate.parquet", "enumerate.csv", "rank.parquet", "rank.csv"):  # enumerate reused; every later stage and point recomputed
        shutil.copy(root / "run" / name, run / name)
    summary = json.loads((root / "run" / "summary.json").read_text())
    keep = {k: summary[k] for k in ("enumerate", "rank")}
    keep["three_pg"] = {"enumerate": summary["three_pg"]["enumerate"]}
    (run / "summary.json").write_text(json.dumps(keep))
    config = tmp_path / "jobs2.toml"
    config.write_text(_config(run, jobs=2, compare=False))
    assert main(["run", "--config", str(config)]) == 0
    assert json.loads((run / "summary.json").read_text())["ddp"]["computed"] == 4
    a = pd.read_csv(root / "run" / "finalists.csv", keep_default_na=False).drop(columns=list(TIMING), errors="ignore")
    b = pd.read_csv(run / "finalists.csv", keep_default_na=False).drop(columns=list(TIMING), errors="ignore")
    pd.testing.assert_frame_equal(a, b)


def test_published_relation_of_known_codes():
    assert relation("R00 00C SR0 0SS CC0") == relation(GM) == "mode 1 of GM 3-PG two-mode"
    assert relation(mg_twin("R00 00C SR0 0SS CC0")) == relation(mg_swapped(GM)) == "MG-relabelled twin of mode 1 of GM 3-PG two-mode"
    assert relation("C0 0C SR RS") == "mode 2 of GM 2-PG two-mode (Allison AHS)"
    assert relation("C R S out") == "same design as Toyota Hybrid System (Prius)"
    assert relation("R0 CC S0 0S") == "mode 1 of Timken two-mode" and relation("S0 CC R0 0S") == ""
    assert relation(TWINS[0]) == relation(TWINS[1]) == ""


@pytest.mark.parametrize("extra, needle", [
    ({"pgs": "4"}, "[search.pgs] 4"),
    ({"stages": 'stages = ["rank", "mechanical-point", "mode-shift", "drivability"]'}, "'mode-shift' cannot run on three PGs"),
    ({"stages": 'stages = ["drivability", "mechanical-point"]'}, "in the order rank, mechanical-point, drivability"),
    ({"stages": 'stages = ["rank", "mechanical-point"]'}, "the search needs 'drivability'"),
    ({"search": 'designs = ["C0 0C S0 RS"]'}, "'C0 0C S0 RS' is not a three-PG design"),
    ({"run_extra": 'scheduler = "nowhere"'}, "--scheduler 'nowhere'"),
    ({"run_extra": 'scheduler = "tcp://:99999"'}, "--scheduler 'tcp://:99999'"),  # no host, port out of range: before any stage
    ({"search": 'designs = ["C00 RCC S00 00S 0S0"]'}, "not a power-split three-PG design"),  # a series design: before enumerate writes
    ({"estimate_end": "30"}, "[estimate.end_s] 30"),  # the scatter compares the same window
    ({"estimate": 'cycles = ["FTP75"]'}, "[estimate.cycles]"),
    ({"best": "0"}, "best"),
    ({"best": '"2"'}, "best"),  # text, a float and a number for a flag are refused, not converted (as in the two-PG config)
    ({"best": "2.0"}, "best"),
    ({"estimate": 'one_per_vehicle = "no"'}, "one_per_vehicle"),
    ({"estimate": 'throttle_step = "0.1"'}, "throttle_step"),
    ({"estimate_end": '"40"'}, "end_s"),  # the DDP's window, but as text
    ({"compare_enabled": "0"}, "enabled"),
    ({"estimate": "colour = 1"}, "colour"),
])
def test_bad_three_pg_config_is_one_error_line_and_writes_nothing(tmp_path, capsys, extra, needle):
    run = tmp_path / "nothing"
    config = tmp_path / "bad.toml"
    config.write_text(_config(run, **extra))
    assert main(["run", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and needle in err, err
    assert not run.exists()


def test_same_vehicle_key_joins_mg_relabellings_and_reversals_only():
    """Designs whose mode matrices agree after relabelling or reversing the MGs are one vehicle: the
    estimator (which knows nothing of the key) gives them the same fuel; other designs differ."""
    from splitsearch.powertrain.vehicle import load_vehicle_config
    from splitsearch.study.estimate_run import EstimateJob, estimate_one
    from splitsearch.study.three_pg_ddp import same_vehicle_key

    config = load_vehicle_config(REPO / "configs/hmmwv.toml")
    config = config.model_copy(update={"design": config.design.model_copy(update={"gear_ratios": [2.0, 2.0, 2.0]})})
    reversed_mg2 = ("00C 0C0 CR0 R00 S0S", "C00 00C 0CR R00 SS0")  # N's MG2 row and M's MG2 row/column change sign
    key = {c: same_vehicle_key(config, c, 120.0) for c in (*reversed_mg2, mg_swapped(reversed_mg2[0]), GM, mg_swapped(GM))}
    assert key[reversed_mg2[0]] == key[reversed_mg2[1]] == key[mg_swapped(reversed_mg2[0])]
    assert key[GM] == key[mg_swapped(GM)] != key[reversed_mg2[0]]
    assert same_vehicle_key(config, GM, 120.0) != same_vehicle_key(config, GM, 125.0)  # another rating, another vehicle
    mpg = []
    for code in reversed_mg2:
        job = EstimateJob(config, ("FTP75",), Path("unused"), code, end_s=120, mg1_kw=120.0, mg2_kw=120.0, plots=False)
        mpg.append(estimate_one(job)[1][0].summary["soc_corrected_mpg"])
    assert mpg[0] == pytest.approx(mpg[1], rel=1e-9)


def test_progress_ticks_on_a_terminal_only(monkeypatch):
    import time

    from splitsearch.study import three_pg

    monkeypatch.setattr(three_pg, "TICK_S", 0.02)
    for live in (True, False):
        lines = []
        with three_pg.Ticker("drivability", lines.append, live) as ticker:
            ticker(3, 10)
            time.sleep(0.15)
        assert (len(lines) >= 2 and all("3/10" in line and line.startswith("drivability") for line in lines)) if live else lines == []
