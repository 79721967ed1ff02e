"""Screening stages of chapter 4: drivability, mechanical point, mode shift."""

from pathlib import Path

import pandas as pd
import pytest
import sympy as sp

from splitsearch.design.codes import Design
from splitsearch.design.model import analyze_mode
from splitsearch.parallel import JoblibRunner, SequentialRunner
from splitsearch.screen import drivability, mechanical_point, mode_shift
from splitsearch.screen.criteria import Range, load_criteria
from splitsearch.screen.mode_shift import second_modes

ROOT = Path(__file__).resolve().parents[2]  # the repository root: tests do not depend on the working folder

CRITERIA = load_criteria(ROOT / "configs/screening_thesis.toml")  # the thesis's case: no sizing (tests/unit/test_sizing.py has it)


def table(codes):
    return pd.DataFrame({"design_id": [Design.parse(c).design_id for c in codes], "design": codes, "kind": [Design.parse(c).kind for c in codes]})


# ---------------------------------------------------------------- worked example, Eqs. (4.13)-(4.16)
def test_worked_example_input_split_mp_is_1_5_and_passes_launch_range():
    result = mechanical_point.check_design("R0 CC S0 0R", CRITERIA)
    assert result["passed"] and result["mp_mg1"] == "3/2" and result["split_type"] == "input-split"
    assert result["launch_mp"] == "3/2"  # exactly the inclusive lower bound


def test_worked_example_shift_candidates_and_rejection():
    design = Design.parse("R0 CC S0 0R")
    candidates = [d.code for d, _ in second_modes(design)]
    # Eq. (4.14) lists D_mode21 (S2 on the engine row) and D_mode22 (S2 on the MG1 row); the
    # (a)-type shift of Fig. 4.7 joins the engine and is never generated
    assert candidates == ["R0 CC SS 0R"]
    assert "RS CC S0 0R" not in candidates
    mode22 = analyze_mode(Design.parse("R0 CC SS 0R"), [2, 2])
    assert sorted(mode22.mechanical_points) == [0, sp.Rational(3, 2)]  # "1.5 and 0"
    result = mode_shift.check_design("R0 CC S0 0R", CRITERIA)
    assert not result["passed"]  # Eq. (4.15) is eliminated
    worked = CRITERIA.model_copy(update={"mechanical_point": CRITERIA.mechanical_point.model_copy(update={"cruise": Range(low=0.75, high=1.0)})})
    assert not mode_shift.check_design("R0 CC S0 0R", worked)["passed"]


@pytest.mark.parametrize("mode1, mode2", [("C0 0C S0 RS", "C0 0C SR RS"), ("R0 CC S0 0S", "R0 CC SR 0S")])
def test_table_3_1_second_modes_are_regenerated(mode1, mode2):
    assert mode2 in [d.code for d, _ in second_modes(Design.parse(mode1))]
    result = mode_shift.check_design(mode1, CRITERIA)
    assert result["passed"] and result["mode2"] == mode2
    assert result["split_type_mode1"] == "input-split" and result["split_type_mode2"] == "compound-split"
    assert "modes 1 and 2" in result["published"]


def test_gm_two_mode_mps_and_lever_lengths():
    a1 = analyze_mode(Design.parse("C0 0C S0 RS"), [2, 2])
    a2 = analyze_mode(Design.parse("C0 0C SR RS"), [2, 2])
    assert (a1.mp_mg1, a1.beta) == (2, 0)
    assert sorted(a2.mechanical_points) == [sp.Rational(1, 2), 2]


def test_ths_lever_length_eq_b_5():
    assert analyze_mode(Design.parse("C R S out"), [78 / 30]).alpha == sp.Rational(18, 5)  # (30 + 78) / 30 = 3.6


def test_split_ratio_designs_only_have_second_modes():
    assert second_modes(Design.parse("R0 CC SS 0R")) == []  # two power-split PGs: nothing grounded


# ---------------------------------------------------------------- drivability
def test_launch_profile_reaches_50_mph_in_15_s():
    info = drivability.launch_info(CRITERIA)
    assert info["reached_final_speed"] and info["time_to_final_speed_s"] <= 15.0
    # the speed where the launch ends is the target's (the last 0.5 s sample lies before it: 49.55 mph used to be reported)
    assert CRITERIA.drivability.final_speed_mph <= info["final_speed_mph"] < CRITERIA.drivability.final_speed_mph + 0.1
    assert info["last_sample_speed_mph"] <= info["final_speed_mph"]


def test_mg_tied_to_the_engine_must_fail_drivability():
    """'CC R0 S0 0S': MG2 sits on the engine shaft (through PG2), so only PG1's ring drives the
    output and MG1 alone must react the whole input torque: the output torque is at most
    (R1/S1)·|T_MG1| = 2 × 168 N·m, far below the launch's need — whatever the MG size."""
    for size in (30, 300):
        criteria = CRITERIA.model_copy(update={"mg1_power_kw": size, "mg2_power_kw": size})
        result = drivability.check_design("CC R0 S0 0S", criteria)
        assert not result["passed"] and result["first_fail_time_s"] == 0.5


def test_oversized_mgs_pass_drivability():
    big = CRITERIA.model_copy(update={"mg1_power_kw": 300, "mg2_power_kw": 300})
    for code in ("C0 0C S0 RS", "C0 RR S0 0S"):
        result = drivability.check_design(code, big)
        assert result["passed"], result
        assert result["smallest_margin"] >= 0


def test_30_kw_gm_two_mode_fails_at_launch_on_mg_torque():
    result = drivability.check_design("C0 0C S0 RS", CRITERIA)
    assert not result["passed"]
    assert result["binding_constraint"] in {"mg1_torque", "mg2_torque"}
    assert result["smallest_margin"] < 0


def test_singular_at_k_equals_2_is_reported():
    result = drivability.check_design("0C C0 RR SS", CRITERIA)  # a determinant has the factor K1 − K2
    assert not result["passed"] and "singular" in result["reason"]


# ---------------------------------------------------------------- parity of runners
@pytest.mark.parametrize(
    "stage",
    [drivability.drivability_stage, mechanical_point.mechanical_point_stage, mode_shift.mode_shift_stage],
    ids=["drivability", "mechanical-point", "mode-shift"],
)
def test_stage_tables_identical_for_any_jobs(stage, passing_codes):
    designs = table(passing_codes[::12])
    a = stage(designs, CRITERIA, SequentialRunner())
    b = stage(designs, CRITERIA, JoblibRunner(2))
    pd.testing.assert_frame_equal(a, b)
    assert len(a) == len(designs)
