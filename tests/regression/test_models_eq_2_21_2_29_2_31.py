"""The automated model (Eq. 3.4) equals the hand-derived models of chapter 2, gear inertias zero."""

import numpy as np
import pytest

from splitsearch.design.model import UniversalModel, model_for
from splitsearch.design.codes import Design

rng = np.random.default_rng(20070101)


def random_case():
    inertias = rng.uniform(0.02, 2.0, size=4)  # I_e, J_out, I_MG1, I_MG2  [kg m^2]
    inertias[1] = rng.uniform(5, 80)  # the vehicle at the output node is heavy
    k1, k2 = rng.uniform(1.3, 4.0, size=2)
    torques = rng.uniform(-300, 300, size=4)  # T_e, -load, T_MG1, T_MG2 [N m]
    return inertias, (k1, k2), torques


def solve(block, rhs):
    return np.linalg.solve(block, rhs)


def ths_block(Ie, Jout, Img1, Img2, R, S, bottom_row):
    return np.array(
        [
            [Ie, 0, 0, R + S],
            [0, Jout + Img2, 0, -R],
            [0, 0, Img1, -S],
            bottom_row,
        ]
    )


@pytest.mark.parametrize("trial", range(20))
def test_ths_equals_eq_2_21(trial):
    (Ie, Jout, Img1, Img2), (K, _), (Te, Tload, Tmg1, Tmg2) = random_case()
    R, S = K, 1.0
    # Eq. (2.21) with its last row as the speed constraint (2.1): (R+S) w_e - R w_r - S w_s = 0.
    block = ths_block(Ie, Jout, Img1, Img2, R, S, [R + S, -R, -S, 0])
    w_e, w_r, w_mg1, F = solve(block, [Te, Tmg2 + Tload, Tmg1, 0])
    model = model_for("C R S out")
    acc = model.acceleration([Te, Tload, Tmg1, Tmg2], [Ie, Jout, Img1, Img2], [K])
    np.testing.assert_allclose(acc, [w_e, w_r, w_mg1, w_r], rtol=1e-10, atol=1e-10)


def test_eq_2_21_as_printed_breaks_the_speed_constraint_2_1():
    """The printed last row [R+S, R, S, 0] is not Dᵀ (signs of R and S); its solution violates (2.1)."""
    (Ie, Jout, Img1, Img2), (K, _), (Te, Tload, Tmg1, Tmg2) = random_case()
    R, S = K, 1.0
    printed = ths_block(Ie, Jout, Img1, Img2, R, S, [R + S, R, S, 0])
    w_e, w_r, w_mg1, _ = solve(printed, [Te, Tmg2 + Tload, Tmg1, 0])
    assert abs((R + S) * w_e - R * w_r - S * w_mg1) > 1e-6
    acc = model_for("C R S out").acceleration([Te, Tload, Tmg1, Tmg2], [Ie, Jout, Img1, Img2], [K])
    assert abs((R + S) * acc[0] - R * acc[1] - S * acc[2]) < 1e-9


def ahs_block(Ie, Jout, I1, I2, R1, S1, R2, S2, compound):
    mg1_r2 = -R2 if compound else 0.0
    return np.array(
        [
            [Ie, 0, 0, 0, R1 + S1, 0],
            [0, Jout, 0, 0, 0, R2 + S2],
            [0, 0, I1, 0, -S1, mg1_r2],
            [0, 0, 0, I2, -R1, -S2],
            [R1 + S1, 0, -S1, -R1, 0, 0],
            [0, R2 + S2, mg1_r2, -S2, 0, 0],
        ]
    )


@pytest.mark.parametrize("compound, code", [(False, "C0 0C S0 RS"), (True, "C0 0C SR RS")], ids=["eq_2_29", "eq_2_31"])
@pytest.mark.parametrize("trial", range(10))
def test_ahs_equals_eq_2_29_and_2_31(compound, code, trial):
    inertias, (k1, k2), torques = random_case()
    block = ahs_block(*inertias, k1, 1.0, k2, 1.0, compound)
    expected = solve(block, [*torques, 0, 0])
    model = model_for(code)
    acc = model.acceleration(torques, inertias, [k1, k2])
    np.testing.assert_allclose(acc, expected[:4], rtol=1e-10, atol=1e-10)
    forces = model.internal_forces(torques, inertias, [k1, k2])
    np.testing.assert_allclose(forces, expected[4:], rtol=1e-9, atol=1e-9)


def test_three_node_and_four_node_ths_forms_agree():
    """MG2 on the output shaft: the 3×1 D with lumped inertia (Table 3.1) = the 4-node coupled form."""
    design = Design.parse("C R S out")
    inertias, (K, _), torques = random_case()
    D3 = np.array([[K + 1.0], [-K], [-1.0]])
    J3 = np.diag([inertias[0], inertias[1] + inertias[3], inertias[2]])
    T3 = np.array([torques[0], torques[1] + torques[3], torques[2]])
    Jis = np.diag(1 / np.sqrt(np.diag(J3)))
    E = Jis @ D3
    acc3 = Jis @ (np.eye(3) - E @ np.linalg.inv(E.T @ E) @ E.T) @ Jis @ T3  # Eq. (3.4), 3 nodes
    acc4 = UniversalModel(design).acceleration(torques, inertias, [K])
    np.testing.assert_allclose(acc4[[0, 1, 2]], acc3, rtol=1e-12)
    assert acc4[3] == pytest.approx(acc4[1])
