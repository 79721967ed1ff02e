"""The GM three-PG hybrid (Schmidt 1999), mode 1 of Eq. (3.21), in the three-PG space (issue 16).

Its mechanical point at K = 2 is derived here from the thesis's printed D (Eq. 3.21) by sympy,
independently of the package, and compared with the package's three routes: the exact minors of
the enumerator, the exact Rule-5 reduction (``analyze_mode``) and the numeric model the screening
stages and the DP use (``ModeMatrices``, ``StepModel``), and the symbolic one the simulation uses."""

import numpy as np
import pandas as pd
import sympy as sp

from splitsearch.design.codes import Design
from splitsearch.design.feasibility import check_space, mechanical_points_at
from splitsearch.design.model import ModeMatrices, analyze_mode, model_for
from splitsearch.design.pg_space import canonical_code, column_indices, enumerate_space, PGSpace
from splitsearch.powertrain import StepModel, build_powertrain, load_vehicle_config
from splitsearch.screen.criteria import load_criteria
from splitsearch.screen.drivability import drivability_stage
from splitsearch.screen.mechanical_point import mechanical_point_stage

GM_MODE_1 = "R00 00C SR0 0SS CC0"
R1, S1, R2, S2, R3, S3 = sp.symbols("R1 S1 R2 S2 R3 S3", positive=True)
D_EQ_3_21 = sp.Matrix([[-R1, 0, 0], [0, 0, R3 + S3], [-S1, -R2, 0], [0, -S2, -S3], [R1 + S1, R2 + S2, 0]])
K2 = {R1: 2, S1: 1, R2: 2, S2: 1, R3: 2, S3: 1}


def _mp_from_the_thesis_matrix():
    """ω_e/ω_out with MG1 at rest: D_modelᵀ Ω = 0 (Rules 1-5) at K = 2, ω_out = 1, ω_MG1 = 0."""
    w_e, w_mg2, w_f = sp.symbols("w_e w_MG2 w_f")
    omega = sp.Matrix([w_e, 1, 0, w_mg2, w_f])
    solution = sp.solve(list(D_EQ_3_21.subs(K2).T * omega), [w_e, w_mg2, w_f], dict=True)
    assert len(solution) == 1
    return solution[0][w_e]


def test_code_gives_the_thesis_D_eq_3_21():
    design = Design.parse(GM_MODE_1)
    assert design.D_full() == D_EQ_3_21


def test_mode_1_is_power_split_with_mp_3_2_at_K_2_by_every_route():
    expected = _mp_from_the_thesis_matrix()
    assert expected == sp.Rational(3, 2)  # the lower launch bound: exactness matters (inclusive check)
    space = enumerate_space(3)
    verdict = check_space(space)
    i = space.codes.index(canonical_code(GM_MODE_1))
    assert verdict.two_dof[i] and verdict.power_split[i] and verdict.reason[i] == ""
    one = PGSpace(3, np.array([column_indices(Design.parse(GM_MODE_1))]))
    assert mechanical_points_at(check_space(one).coefficients, [2, 2, 2]) == [(expected, None)]  # MG2 ∝ ω_out alone
    for code in (GM_MODE_1, canonical_code(GM_MODE_1)):  # PG order does not matter
        a = analyze_mode(Design.parse(code), [2, 2, 2])
        assert (a.mp_mg1, a.mp_mg2, a.split_type) == (expected, None, "input-split")
    inertias = (0.2, 30.0, 0.03, 0.05)
    numeric = ModeMatrices.build(Design.parse(GM_MODE_1), inertias, [2, 2, 2])
    symbolic = ModeMatrices.from_model(model_for(GM_MODE_1), inertias, [2, 2, 2])
    for N in (numeric.N, symbolic.N):
        assert abs(-N[0, 1] / N[0, 0] - 1.5) < 1e-12 and N[1, 0] == 0


def test_step_model_on_mode_1_keeps_the_kinematics_and_conserves_power(repo_root):
    pt = build_powertrain(load_vehicle_config(repo_root / "configs/hmmwv.toml"), GM_MODE_1, None, [2, 2, 2])
    step = StepModel(pt, pt.modes[0])
    w_e, w_out = 150.0, 100.0
    w1, w2 = step.mg_speeds(w_e, w_out)
    omega = np.array([w_e, w_out, w1, w2])
    assert abs(w1 - (2 * w_e - 3 * w_out)) < 1e-9 and abs(w2 - 3 * w_out) < 1e-9  # hand-reduced D of Eq. (3.21) at K = 2
    assert np.allclose(step.mode.D.T @ omega, 0, atol=1e-9)
    rng = np.random.default_rng(16)
    for T in rng.normal(0, 100, size=(5, 4)):
        accel = step.M @ T
        assert np.allclose(step.mode.D.T @ accel, 0, atol=1e-9)  # Dᵀ Ω̇ = 0
        assert abs(T @ omega - (np.asarray(pt.inertias) * accel) @ omega) < 1e-7 * max(1, abs(T @ omega))  # ideal gears


def test_screening_stages_take_three_pg_designs_unchanged(repo_root):
    table = pd.DataFrame({"design_id": ["a", "b"], "design": [GM_MODE_1, canonical_code(GM_MODE_1)], "kind": "split+split+ratio"})
    criteria = load_criteria(repo_root / "configs/screening.toml")
    mp = mechanical_point_stage(table, criteria)
    assert mp["passed"].all() and mp["launch_mp"].tolist() == ["3/2", "3/2"]
    drive = drivability_stage(table.iloc[:1], criteria)
    row = drive.iloc[0]
    assert not row["passed"] and row["binding_constraint"]  # 30 kW machines, as for every two-PG design
    assert 30 < row["required_mg_kw"] < criteria.sizing.cap_kw  # sizing finds a rating that launches
