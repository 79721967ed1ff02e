"""Invariants of the universal model (hypothesis): Dᵀ Ω = 0 and conservation of power."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from splitsearch.design.model import model_for

# A fixed sample of rank-passing designs of both classes plus the published ones; the
# symbolic derivation is cached per code, so examples stay fast.
CODES = [
    "C0 0C S0 RS", "C0 0C SR RS", "R0 CC S0 0S", "R0 CC SR 0S", "C0 RR S0 0S", "C R S out",
    "R0 CC S0 0R", "R0 CC SS 0R", "C0 RC S0 0R", "S0 CR 0C R0", "0C RS CR S0", "R00 00C SR0 0SS CC0",
    "C00 RCC S00 00S 0RR /pfr",
]

ratios = st.lists(st.floats(1.3, 4.0), min_size=3, max_size=3)
positive = st.floats(0.01, 50.0)
torque = st.floats(-500.0, 500.0)
speed = st.floats(-600.0, 600.0)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(code=st.sampled_from(CODES), k=ratios, w_e=speed, w_out=speed)
def test_speeds_from_eq_4_8_satisfy_DT_omega_0(code, k, w_e, w_out):
    model = model_for(code)
    omega = model.node_speeds(w_e, w_out, k)
    D = model.D_numeric(k)
    scale = max(1.0, np.abs(omega).max()) * np.abs(D).max()
    np.testing.assert_allclose(D.T @ omega, 0.0, atol=1e-12 * scale)


@SETTINGS
@given(
    code=st.sampled_from(CODES), k=ratios, w_e=speed, w_out=speed,
    inertias=st.lists(positive, min_size=4, max_size=4), torques=st.lists(torque, min_size=4, max_size=4),
)
def test_ideal_gears_conserve_power(code, k, w_e, w_out, inertias, torques):
    """Ωᵀ T = d/dt(½ ΩᵀJΩ) = Ωᵀ J Ω̇, and accelerations stay on the constraint: Dᵀ Ω̇ = 0."""
    model = model_for(code)
    omega = model.node_speeds(w_e, w_out, k)
    acc = model.acceleration(torques, inertias, k)
    power_in = omega @ np.asarray(torques)
    kinetic_rate = omega @ (np.asarray(inertias) * acc)
    assert kinetic_rate == pytest.approx(power_in, rel=1e-8, abs=1e-6 * (1 + np.abs(omega).max() * 500))
    D = model.D_numeric(k)
    # round-off in the projection grows with the inertias' spread (up to 5000 here): a hypothesis example
    # at 1.01 x the former fixed 1e-8 tolerance failed on a correct model
    spread = max(inertias) / min(inertias)
    np.testing.assert_allclose(D.T @ acc, 0.0, atol=max(1e-8, 1e-10 * spread) * (1 + np.abs(acc).max()) * np.abs(D).max())


@SETTINGS
@given(
    code=st.sampled_from(CODES), k=ratios,
    inertias=st.lists(positive, min_size=4, max_size=4), torques=st.lists(torque, min_size=4, max_size=4),
)
def test_eq_3_4_equals_the_block_system_3_2(code, k, inertias, torques):
    """Eq. (3.4) is the solution of [[J, D], [Dᵀ, 0]] [Ω̇; F] = [T; 0] (Eq. 3.2)."""
    model = model_for(code)
    D = model.D_numeric(k)
    n = D.shape[1]
    block = np.block([[np.diag(inertias), D], [D.T, np.zeros((n, n))]])
    expected = np.linalg.solve(block, np.concatenate([torques, np.zeros(n)]))
    np.testing.assert_allclose(model.acceleration(torques, inertias, k), expected[:4], rtol=1e-7, atol=1e-7)


@SETTINGS
@given(code=st.sampled_from(CODES), k=ratios, t_e=torque, t_out=torque, w_e=speed, w_out=speed)
def test_static_torque_relation_balances_power(code, k, t_e, t_out, w_e, w_out):
    """With no inertia the MG torques from T = D F balance the power: Ωᵀ T = 0."""
    model = model_for(code)
    t_mg = model.static_mg_torques(t_e, t_out, k)
    omega = model.node_speeds(w_e, w_out, k)
    T = np.array([t_e, t_out, *t_mg])
    assert omega @ T == pytest.approx(0.0, abs=1e-8 * (1 + np.abs(omega).max() * np.abs(T).max()))


def test_accelerations_broadcast_over_batches():
    model = model_for("C0 0C S0 RS")
    torques = np.random.default_rng(1).uniform(-100, 100, size=(7, 3, 4))
    acc = model.acceleration(torques, [0.3, 20, 0.05, 0.05], [2, 2])
    assert acc.shape == (7, 3, 4)
    np.testing.assert_allclose(acc[2, 1], model.acceleration(torques[2, 1], [0.3, 20, 0.05, 0.05], [2, 2]))


@SETTINGS
@given(code=st.sampled_from(CODES), k=ratios, inertias=st.lists(positive, min_size=4, max_size=4))
def test_numeric_eq_3_4_equals_the_lambdified_symbolic_model(code, k, inertias):
    from splitsearch.design.codes import Design
    from splitsearch.design.model import D_at, dynamics_matrix_numeric, mg_speed_matrix_numeric

    model = model_for(code)
    D = D_at(Design.parse(code), k)
    np.testing.assert_allclose(D, model.D_numeric(k), rtol=1e-12)
    np.testing.assert_allclose(dynamics_matrix_numeric(D, inertias), model.dynamics_matrix(inertias, k), rtol=1e-8, atol=1e-10)
    N = np.column_stack([model.mg_speeds(1.0, 0.0, k), model.mg_speeds(0.0, 1.0, k)])
    np.testing.assert_allclose(mg_speed_matrix_numeric(D), N, rtol=1e-10, atol=1e-12)
