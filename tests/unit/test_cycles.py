import json
from importlib import resources

import numpy as np
import pytest

from splitsearch.powertrain import cycles
from splitsearch.errors import ConfigError

SANITY = json.loads(resources.files("splitsearch.data").joinpath("sanity_summary.json").read_text())["cycles"]


@pytest.mark.parametrize("name", ["FTP75", "UDDS", "HWFET", "US06", "UDDSHDV", "WVUCITY", "WVUSUB", "WVUINTER"])
def test_shipped_cycles_match_their_provenance_figures(name):
    cycle = cycles.load(name)
    ref = SANITY[name.lower()]
    assert len(cycle.time_s) == ref["n_points"]
    assert cycle.duration_s == ref["duration_s"]
    assert cycle.distance_m / 1000 == pytest.approx(ref["distance_km"], abs=1e-3)


def test_names_are_case_insensitive():
    assert cycles.load("ftp75").name == "FTP75"


def test_unknown_cycle_lists_valid_names_and_closest():
    with pytest.raises(ConfigError) as info:
        cycles.load("FTP57")
    message = str(info.value)
    assert "HWFET" in message and "closest: FTP75" in message


def test_user_csv(tmp_path):
    path = tmp_path / "mine.csv"
    path.write_text("time_s,speed_mps\n0,0\n1,1.5\n2,3.0\n3,0\n")
    cycle = cycles.load(str(path))
    assert cycle.distance_m == pytest.approx(0.75 + 2.25 + 1.5)
    assert cycle.acceleration_at(1.5) == pytest.approx(1.5)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("time_s,speed_mps\n0,0\n1,1\n1,2\n", "strictly increasing"),
        ("time_s,speed_mps\n0,0\n1,nan\n", "finite"),
        ("time_s,speed_mps\n0,0\n1,-1\n", ">= 0"),
        ("time,speed\n0,0\n1,1\n", "header must name"),
        ("time_s,speed_mps\n0,0\n", "at least 2 points"),
        ("time_s,speed_mps\n0,0\n1,x\n", "not two numbers"),
    ],
)
def test_bad_user_cycles_are_rejected(tmp_path, text, fragment):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        cycles.load(str(path))
    assert fragment in str(info.value)


def test_missing_cycle_file():
    with pytest.raises(ConfigError, match="not found"):
        cycles.load("/nonexistent/cycle.csv")


def test_ftp75_is_udds_plus_bag_1():
    ftp, udds = cycles.load("FTP75"), cycles.load("UDDS")
    np.testing.assert_array_equal(ftp.speed_mps[:1370], udds.speed_mps)
    np.testing.assert_array_equal(ftp.speed_mps[1370:], udds.speed_mps[1:506])
