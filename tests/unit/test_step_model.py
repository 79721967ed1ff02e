"""The step model (powertrain/step.py) against a slow twin (the block system of Eq. 3.2), and the
four consumers of its physics — the DP transitions, the DP diagnosis, the drivability stage and
the simulation — giving the same numbers for the same state and inputs."""

import numpy as np
import pytest

from splitsearch.config import Grid
from splitsearch.dp import DPProblem, Grids, TransitionKind, stage_transitions
from splitsearch.dp.diagnosis import step_inputs
from splitsearch.powertrain import Cycle, StepModel, build_powertrain, load_vehicle_config, step_models
from splitsearch.screen.drivability import launch_sample


@pytest.fixture(scope="module")
def prius_problem(repo_root):
    config = load_vehicle_config(repo_root / "configs/prius_ths.toml")
    pt = build_powertrain(config)
    section = config.ddp.model_copy(update={
        "engine_speed_rpm": Grid(start=1000, stop=3000, step=250),
        "throttle": Grid(start=0.0, stop=1.0, step=0.25),
        "mg1_torque_nm": Grid(start=-40, stop=40, step=10), "mg1_control": "torque_grid",  # the consumers share the MG1-grid input
    })
    # step 1 is at constant speed (10 m/s), so an instantaneous sample (drivability) and a step agree
    cycle = Cycle("const", np.arange(4.0), np.array([8.0, 10.0, 10.0, 9.0]))
    return DPProblem.build(pt, cycle, Grids.from_config(section)), pt


def slow_accelerations(D, J, T):
    """Ω̇ from [[J, D], [Dᵀ, 0]] [Ω̇; F] = [T; 0] (Eq. 3.2), solved directly."""
    n = D.shape[1]
    block = np.block([[np.diag(J), D], [D.T, np.zeros((n, n))]])
    return np.linalg.solve(block, np.concatenate([T, np.zeros(n)]))[:4]


def test_step_model_equals_the_block_system(prius_problem):
    problem, pt = prius_problem
    step = problem.steps[0]
    out = step.output_over_step(8.0, 10.0, 1.0)
    rng = np.random.default_rng(5)
    for _ in range(20):
        t_e, t1 = rng.uniform(0, 100), rng.uniform(-40, 40)
        t2 = step.mg2_torque(out.accel_radps2, t_e, out.torque_nm, t1)
        acc = slow_accelerations(step.mode.D, pt.inertias, np.array([t_e, out.torque_nm, t1, t2]))
        assert acc[1] == pytest.approx(out.accel_radps2, rel=1e-9, abs=1e-9)  # the imposed output acceleration
        assert step.engine_accel(t_e, out.torque_nm, t1, t2) == pytest.approx(acc[0], rel=1e-9, abs=1e-9)
        w_e = rng.uniform(100, 400)
        w1, w2 = step.mg_speeds(w_e, out.start_radps)
        assert abs(np.array([w_e, out.start_radps, w1, w2]) @ step.mode.D).max() < 1e-9 * w_e  # Dᵀ Ω = 0 (Eq. 4.8)


def test_scalar_and_array_inputs_are_the_same_code(prius_problem):
    problem, _ = prius_problem
    step = problem.steps[0]
    out = step.output_over_step(8.0, 10.0, 1.0)
    w0, w1 = np.array([150.0, 200.0, 250.0]), np.array([160.0, 190.0, 255.0])
    t_e, t1, t2 = np.array([40.0, 60.0, 80.0]), np.array([-10.0, 5.0, 20.0]), np.array([30.0, -20.0, 10.0])
    arrays = step.evaluate(out, w0, w1, t_e, t1, t2)
    for j in range(3):
        one = step.evaluate(out, float(w0[j]), float(w1[j]), float(t_e[j]), float(t1[j]), float(t2[j]))
        assert one.battery_power_w() == arrays.battery_power_w()[j]
        assert one.fuel_rate_gps() == arrays.fuel_rate_gps()[j]
        assert one.mg2_limits_nm[0] == arrays.mg2_limits_nm[0][j]
        for name, margin in one.margins().items():
            assert margin == arrays.margins()[name][j], name


def test_the_four_consumers_give_identical_numbers(prius_problem):
    """Step 1 (10 -> 10 m/s) from a grid engine speed, for inputs the DP keeps: the DP transition,
    the diagnosis's input grid and the drivability sample agree to the last bit; the simulation
    (the symbolic route to M, and M T in matrix form) agrees to rounding."""
    problem, pt = prius_problem
    g, k = problem.grids, 1
    e = 3
    tr = stage_transitions(problem, k, source_speeds=[g.engine_speed_radps[e]], from_off=False)
    rows = np.flatnonzero(tr.kind == TransitionKind.ON_ON)
    assert rows.size > 5
    diag = step_inputs(problem, problem.steps[0], k)
    step = problem.steps[0]
    grids = {"w_e": g.engine_speed_radps, "T_e": problem.grid_engine_torque_nm, "t1": g.mg1_torque_nm, "acc_lim": g.engine_accel_limit_radps2}
    margins, launch = launch_sample(step, step.output_at(10.0, 0.0), grids)
    sim_step = step_models(pt, symbolic=True)[0]
    for r in rows[:: max(1, rows.size // 10)]:
        h, i = int(tr.throttle_idx[r]), int(tr.mg1_idx[r])
        t_e, t1, t2 = tr.detail["t_e"][r], tr.detail["t1"][r], tr.detail["t2"][r]
        # diagnosis: the same input on its grid
        s = diag["state"]
        assert diag["mg2_torque_nm"][e, h, i] == t2
        assert diag["engine_speed_next_radps"][e, h, i] == tr.dest_speed[r]
        assert s.mg1_mid_radps[e, h, i] == tr.detail["w1_mid"][r] and s.mg2_mid_radps[e, h, i] == tr.detail["w2_mid"][r]
        assert s.battery_power_w()[e, h, i] == tr.battery_power_w[r]
        assert s.fuel_rate_gps()[e, h, i] * problem.dt_s == tr.fuel_g[r]
        # drivability: the instantaneous sample at 10 m/s with no acceleration
        assert launch.mg2_torque_nm[e, h, i] == t2
        dw_e = (tr.dest_speed[r] - g.engine_speed_radps[e]) / problem.dt_s
        assert margins["engine_accel"][e, h, i] == pytest.approx(StepModel.engine_accel_margin(dw_e, g.engine_accel_limit_radps2), rel=0, abs=1e-12)
        # simulation: Ω̇ = M T with the simulator's matrices
        out = sim_step.output_at(10.0, 0.0)
        acc = sim_step.mode.M @ np.array([t_e, out.torque_nm, t1, t2])
        assert abs(acc[1]) < 1e-9 * np.abs(sim_step.mode.M).max() * max(abs(t2), 1.0)
        assert acc[0] == pytest.approx(dw_e, rel=1e-9, abs=1e-9)
