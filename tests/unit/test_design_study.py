"""The design study (issue: size the machines, launch dual-mode designs with their shift, finalists)."""

import numpy as np
import pandas as pd
import pytest

from splitsearch.screen.criteria import ScreeningCriteria
from splitsearch.screen.drivability import check_design, shift_schedule
from splitsearch.screen.sizing import at_rating
from splitsearch.study.finalists import rating_used_kw, select_finalists

GM, GM2 = "C0 0C S0 RS", "C0 0C SR RS"


@pytest.fixture(scope="module")
def criteria(repo_root):
    return ScreeningCriteria(vehicle=str(repo_root / "configs" / "hmmwv.toml"))


def test_dual_mode_launch_passes_where_the_input_split_alone_fails(criteria):
    """GM two-mode at 60 kW: in input split alone MG2 overspeeds near 50 mph; shifting
    synchronously to the compound split (ω_e = 2 ω_out, MG1 at rest) carries the launch."""
    c = at_rating(criteria, 60, 60)
    single = check_design(GM, c)
    dual = check_design(GM, c, GM2)
    assert not single["passed"] and single["binding_constraint"] == "mg2_speed"
    assert dual["passed"], dual["reason"]
    shift_s = dual["launch_shift_s"]
    assert 0 < shift_s < single["first_fail_time_s"]
    # the shift is synchronous: at the shift speed the engine speed that stops MG1 lies in the grid
    assert np.isnan(single["launch_shift_s"])


def test_shift_schedule_hand_cases():
    T, F = True, False
    # mode 1 carries everything: no shift
    assert shift_schedule([T, T, T], [F, F, F], [T, T, T]) is None
    # mode 1 fails at 2, mode 2 fails at 0: the shift must come at 1 (synchronous there)
    assert shift_schedule([T, T, F], [F, T, T], [F, T, F]) == 1
    # no synchronous sample between mode 2's last failure and mode 1's first: the latest reachable one
    assert shift_schedule([T, T, F, T], [F, F, T, T], [T, F, F, F]) == 0
    # never synchronous: no shift
    assert shift_schedule([T, F], [T, T], [F, F]) is None


def test_rating_used_rounds_up_to_the_step():
    assert rating_used_kw(49.0, 5) == 50
    assert rating_used_kw(45.0, 5) == 45
    assert rating_used_kw(45.0000001, 5) == 45  # rounding noise does not buy a bigger machine
    assert rating_used_kw(66, 5) == 70


def test_finalists_are_the_sized_designs_or_else_the_survivors():
    sized = pd.DataFrame({"design_id": ["a", "b", "c"], "design": ["x", "y", "z"], "mode2": ["m", None, ""],
                          "passed": [False, False, True], "required_mg_kw": [50.0, np.inf, 70.0],
                          "required_binding": ["mg1_torque", "mg2_speed", ""]})
    f = select_finalists(sized)
    assert f["design"].tolist() == ["x", "z"]
    assert f["mode2"].iloc[0] == "m" and not isinstance(f["mode2"].iloc[1], str)  # empty: no second mode
    unsized = sized.drop(columns=["required_mg_kw", "required_binding"])
    assert select_finalists(unsized)["design"].tolist() == ["z"]


def test_the_drivability_line_counts_the_designs_that_pass_once_sized():
    from splitsearch.study.main_job import sized_text
    from splitsearch.study.pipeline import sizing_info

    sized = pd.DataFrame({"passed": [False, False, False], "required_mg_kw": [49.0, np.inf, 68.0]})
    info = sizing_info(sized)
    assert info == {"sized": 2, "sized_kw": [49.0, 68.0]}
    assert sized_text({"passed": 0, **info}) == "; sized: 2 pass the launch with larger machines at 49-68 kW (required_mg_kw)"
    assert "at 50 kW" in sized_text(sizing_info(pd.DataFrame({"required_mg_kw": [50.0]})))
    assert sizing_info(pd.DataFrame({"required_mg_kw": [np.inf]})) == {"sized": 0}
    assert sizing_info(sized.drop(columns="required_mg_kw")) == {} and sized_text({}) == ""


def test_screen_says_where_the_sized_designs_go_when_drivability_passes_none():
    from splitsearch.cli.screening import drivability_hint

    assert drivability_hint({"drivability": {"passed": 0, "sized": 186}}).startswith(
        "none passes drivability at the vehicle file's machines; 186 do with sized ones: `splitsearch run` carries those on")
    assert drivability_hint({"drivability": {"passed": 3, "sized": 186}}) == ""  # the funnel goes on
    assert drivability_hint({"drivability": {"passed": 0, "sized": 0}}) == drivability_hint({}) == ""  # nothing to carry on
