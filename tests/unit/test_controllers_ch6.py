"""Chapter 6 controllers: Markov chain (Eq. 6.5), SDP policy iteration (Eqs. 6.6-6.8) against value
iteration and a slow loop, ECMS map (Eqs. 6.10-6.13) against a loop and its equivalence factor,
the shared engine layer (section 6.1) in steady state, and the energy audit of every controller."""

from pathlib import Path
import numpy as np
import pytest

from splitsearch.errors import ConfigError
from splitsearch.powertrain import cycles
from splitsearch.powertrain.cycles import Cycle
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.screen.criteria import Grid
from splitsearch.sim import ecms, markov, sdp
from splitsearch.sim.powerflow import EnginePowerMap, PowerFlowModel, battery_step
from splitsearch.sim import ControllerOutput, RuleBasedController, simulate

ROOT = Path(__file__).resolve().parents[2]  # the repository root: tests do not depend on the working folder

PRIUS = str(ROOT / "configs/prius_ths.toml")
HMMWV = str(ROOT / "configs/hmmwv_timken.toml")


def small_sdp(config):
    """[sdp] on coarse grids, so a policy solves in about a second."""
    return config.model_copy(update={"sdp": config.sdp.model_copy(update={
        "speed_mps": Grid(start=0, stop=30, step=5), "power_demand_points": 9, "soc_step": 0.05, "engine_power_points": 8})})


@pytest.fixture(scope="module")
def prius():
    return build_powertrain(small_sdp(load_vehicle_config(PRIUS)))


@pytest.fixture(scope="module")
def hmmwv():
    return build_powertrain(small_sdp(load_vehicle_config(HMMWV)))


@pytest.fixture(scope="module")
def tiny_problem(prius):
    power = np.linspace(-10e3, 10e3, 5)
    speeds = np.array([0.0, 5.0, 10.0, 15.0])
    soc = np.linspace(0.4, 0.8, 5)
    candidates = np.array([0.0, 1.0, 6e3, 15e3, 30e3])
    return sdp.build_problem(prius, power, speeds, soc, candidates)


# ----------------------------------------------------------------------------------- Markov chain (Eq. 6.5)
def test_transition_counts_of_a_hand_made_sequence():
    speed_idx = np.array([0, 0, 1, 1, 1, 0])
    power_idx = np.array([0, 1, 1, 2, 1, 0])
    counts = markov.transition_counts(speed_idx, power_idx, 2, 3)
    expected = np.zeros((2, 3, 3))
    expected[0, 0, 1] = 1  # v0: P0 -> P1
    expected[0, 1, 1] = 1  # v0: P1 -> P1
    expected[1, 1, 2] = 1  # v1: P1 -> P2
    expected[1, 2, 1] = 1  # v1: P2 -> P1
    expected[1, 1, 0] = 1  # v1: P1 -> P0
    assert np.array_equal(counts, expected)
    probs, visited = markov.smooth_unvisited(counts)
    assert np.allclose(probs.sum(axis=2), 1.0)
    assert np.allclose(probs[1, 1], [0.5, 0.0, 0.5])  # m_il,j / m_il
    assert visited.sum() == 4


def test_unvisited_rows_borrow_the_neighbours_shifted_distribution():
    counts = np.zeros((1, 4, 4))
    counts[0, 1, 1] = counts[0, 1, 2] = 3  # the only visited row: stay or rise by one
    probs, visited = markov.smooth_unvisited(counts)
    assert np.allclose(probs.sum(axis=2), 1.0)
    assert np.allclose(probs[0, 2], [0, 0, 0.5, 0.5])  # shifted by +1
    assert np.allclose(probs[0, 3], [0, 0, 0, 1.0])  # shifted by +2, mass kept at the grid's edge
    assert np.allclose(probs[0, 0], [0.5, 0.5, 0, 0])


def test_chain_of_a_tiny_cycle_reproduces_its_counts(prius, tmp_path):
    speeds = [0, 2, 4, 4, 4, 2, 0, 0]
    path = tmp_path / "tiny.csv"
    path.write_text("time_s,speed_mps\n" + "".join(f"{t},{v}\n" for t, v in enumerate(speeds)))
    speed_grid = np.array([0.0, 2.0, 4.0])
    p = markov.step_power_demand_w(prius, np.array(speeds, float))
    power_grid = np.linspace(p.min(), p.max(), 4)
    chain = markov.estimate(prius, speed_grid, power_grid, [str(path)])
    assert chain.n_observations == len(speeds) - 2  # one transition per pair of consecutive steps
    # the same counts by hand
    v_idx = [int(np.argmin(np.abs(speed_grid - v))) for v in speeds[:-1]]
    p_idx = [int(np.argmin(np.abs(power_grid - x))) for x in p]
    expected = np.zeros_like(chain.counts)
    for k in range(len(p) - 1):
        expected[v_idx[k], p_idx[k], p_idx[k + 1]] += 1
    assert np.array_equal(chain.counts, expected)
    assert np.allclose(chain.probabilities.sum(axis=2), 1.0)
    rows = chain.visited
    assert np.allclose(chain.probabilities[rows], chain.counts[rows] / chain.counts[rows].sum(axis=1, keepdims=True))


def test_next_speed_inverts_the_step_power_demand(prius):
    v = np.array([0.0, 3.0, 10.0, 25.0, 12.0, 0.5])
    p = markov.step_power_demand_w(prius, v)
    assert np.allclose(markov.next_speed_mps(prius, v[:-1], p, iterations=30), v[1:], atol=1e-6)


# ----------------------------------------------------------------------------------- SDP (Eqs. 6.6-6.8)
def test_q_values_match_a_slow_loop(tiny_problem):
    pb = tiny_problem
    rng = np.random.default_rng(3)
    J = rng.uniform(0, 50, pb.shape)
    Q = pb.q_values(J)
    n_pd, n_v, n_soc = pb.shape
    slow = np.zeros_like(Q)
    for i in range(n_pd):
        for l in range(n_v):
            lo, w = pb.speed_lo[i, l], pb.speed_w[i, l]
            for a in range(len(pb.engine_power_w)):
                for m in range(n_soc):
                    ms, ws = pb.soc_lo[i, l, a, m], pb.soc_w[i, l, a, m]
                    expected = 0.0
                    for j in range(n_pd):
                        for dl, wl in ((0, 1 - w), (1, w)):
                            for dm, wm in ((0, 1 - ws), (1, ws)):
                                expected += pb.transition[l, i, j] * wl * wm * J[j, min(lo + dl, n_v - 1), min(ms + dm, n_soc - 1)]
                    slow[i, l, a, m] = pb.cost[i, l, a, m] + pb.discount * expected
    assert np.allclose(Q, slow, rtol=1e-12, atol=1e-9)


def test_policy_iteration_converges_to_the_value_iteration_answer(tiny_problem):
    pi = sdp.policy_iteration(tiny_problem, tolerance=1e-6)
    vi = sdp.value_iteration(tiny_problem, tolerance=1e-7)
    assert pi.converged and vi.converged and pi.iterations >= 2
    assert np.allclose(pi.cost_to_go, vi.cost_to_go, atol=1e-4)
    # the policies agree wherever the best control is not a (near) tie
    Q = tiny_problem.q_values(vi.cost_to_go)
    q_pi = np.take_along_axis(Q, pi.policy[:, :, None, :], axis=2)[:, :, 0, :]
    assert np.allclose(q_pi, Q.min(axis=2), atol=1e-4)
    # J is the fixed point of Eq. (6.6) under the policy
    g, lo, w = tiny_problem.policy_parts(pi.policy)
    assert np.allclose(tiny_problem.evaluate_once(pi.cost_to_go, g, lo, w), pi.cost_to_go, atol=1e-4)


def test_sdp_costs_follow_eq_6_6(tiny_problem, prius):
    pb = tiny_problem
    sec = prius.config.sdp
    below = pb.soc < pb.info["soc_target"]
    # engine off at standstill with zero demand: no fuel, only the SOC penalty below the target
    i0, l0 = int(np.argmin(np.abs(pb.power_demand_w))), 0
    g = pb.cost[i0, l0, 0, :]
    expected = sec.soc_weight * np.minimum(pb.soc - pb.info["soc_target"], 0.0) ** 2
    feasible = g < sec.penalty_g
    assert below.any() and feasible.sum() >= 3
    assert np.allclose(g[feasible], expected[feasible])


def test_policy_file_round_trip_and_mismatch(prius, hmmwv, tmp_path):
    table, record = sdp.solve(prius)
    assert record["converged"] and record["iterations"] >= 1
    path = tmp_path / "policy.npz"
    table.save(path, sdp.policy_meta(prius, record))
    loaded, meta = sdp.load_policy(prius, path)
    assert np.array_equal(loaded.engine_power_w, table.engine_power_w)
    assert meta["record"]["iterations"] == record["iterations"]
    with pytest.raises(ConfigError, match="vehicle"):
        sdp.load_policy(hmmwv, path)


# ----------------------------------------------------------------------------------- ECMS (Eqs. 6.10-6.13)
def test_ecms_map_matches_a_loop_over_the_candidates(prius):
    tables = ecms.build_tables(prius)
    table = ecms.ecms_map(prius, tables, 1.3)
    model = PowerFlowModel(prius)
    batt = prius.config.battery
    lam = 1.3 * tables.fuel_factor_g_per_j / tables.transmission_efficiency
    for i, l, m in ((5, 10, 3), (20, 15, 10), (30, 3, 0), (45, 25, 20), (2, 20, 7)):
        p_d, v, soc = tables.power_demand_w[i], tables.speed_mps[l], tables.soc[m]
        best, best_cost = None, np.inf
        for p_e in tables.engine_power_w:
            f = model.evaluate(p_d, v, p_e)
            _, ok, used = battery_step(prius.battery, soc, f.battery_power_w, f.braking, 1.0)
            cost = float(f.fuel_gps) + float(ecms.soc_weighting(soc, tables.soc_target, batt.soc_min, batt.soc_max)) * lam * float(used)
            if bool(f.feasible) and bool(ok) and cost < best_cost:
                best, best_cost = p_e, cost
        if best is not None:
            assert table.engine_power_w[0, i, l, m] == best


def test_soc_weighting_of_fig_6_8():
    f = ecms.soc_weighting(np.array([0.4, 0.6, 0.8]), 0.6, 0.4, 0.8)
    assert f[1] == 1.0 and f[0] > 1.0 > f[2] >= 0.0


def test_equivalence_factor_drains_or_charges_and_the_bisection_lands_between(prius):
    cycle = cycles.load("UDDS").truncated(250)
    config = prius.config.model_copy(update={"ecms": prius.config.ecms.model_copy(update={"tune_tolerance": 0.004, "tune_max_iterations": 6})})
    pt = build_powertrain(config)
    tables = ecms.build_tables(pt)
    tuning = ecms.tune_equivalence(pt, cycle, 0.1, tables)
    low, high = tuning.iterations[0], tuning.iterations[1]
    assert low["soc_change"] < -0.004  # a cheap battery is drained ...
    assert high["soc_change"] > 0.004  # ... an expensive one is charged
    assert low["factor"] < tuning.factor < high["factor"]
    assert abs(tuning.soc_change) < min(abs(low["soc_change"]), high["soc_change"])


# ----------------------------------------------------------------------------------- engine layer (section 6.1)
class ConstantPower:
    def __init__(self, power_w):
        self.power_w = power_w

    def decide(self, s):
        return ControllerOutput(True, self.power_w, s.mode)


def _cruise(speed_mps, ramp_s=25.0, hold_s=80.0):
    t = np.arange(0.0, ramp_s + hold_s + 1.0)
    return Cycle("cruise", t, np.minimum(t / ramp_s, 1.0) * speed_mps)


@pytest.mark.parametrize("which, speed_mps, power_w", [("prius", 20.0, 15e3), ("hmmwv", 12.0, 30e3), ("hmmwv", 6.0, 15e3)])
def test_engine_layer_holds_the_engine_on_its_line_in_steady_state(which, speed_mps, power_w, prius, hmmwv):
    pt = prius if which == "prius" else hmmwv
    run = simulate(pt, _cruise(speed_mps), ConstantPower(power_w), 0.05)
    f = run.frame[run.frame["time_s"] >= run.frame["time_s"].iloc[-1] - 10.0]
    line = pt.engine.optimal_line()
    w_line = float(line.speed_for_power(power_w))
    assert not f[[c for c in f.columns if c.startswith("limit_")]].to_numpy().any()  # no limit binds: a free steady state
    assert np.allclose(f["engine_speed_radps"], w_line, rtol=0.01)
    assert np.allclose(f["engine_torque_nm"], power_w / w_line, rtol=0.01)
    assert run.audit["balanced"]
    if which == "hmmwv" and speed_mps > pt.config.controller.shift_up_speed_mps:
        assert run.summary["mode_shifts"] >= 1 and f["mode"].iloc[-1] == 2  # held in mode 2 too: the layer is not THS-specific


# ----------------------------------------------------------------------------------- every controller in the simulation
@pytest.mark.parametrize("which", ["prius", "hmmwv"])
def test_each_controller_follows_the_cycle_and_passes_the_energy_audit(which, prius, hmmwv):
    pt = prius if which == "prius" else hmmwv
    cycle = cycles.load("UDDS").truncated(200)
    table, record = sdp.solve(pt)
    for controller in (RuleBasedController(pt), ecms.ECMSController(pt), sdp.SDPController(pt, table, record)):
        run = simulate(pt, cycle, controller, 0.1)
        assert run.audit["balanced"], (type(controller).__name__, run.audit)
        assert run.summary["follows_cycle_within_2mph"], (type(controller).__name__, run.summary["verdict"])
        assert 0.3 < run.summary["soc_end"] < 0.9


def test_map_lookup_interpolates_and_keeps_the_engine_off_by_majority():
    table = EnginePowerMap(np.array([0.0, 10e3]), np.array([0.0, 10.0]), np.array([0.4, 0.8]),
                           np.array([[[[0.0, 0.0], [0.0, 0.0]], [[20e3, 20e3], [10e3, 10e3]]]]))
    assert table.lookup(2e3, 5.0, 0.6) == 0.0  # mostly "off" corners
    assert table.lookup(10e3, 5.0, 0.6) == pytest.approx(15e3)  # the on corners, averaged
    assert table.lookup(8e3, 0.0, 0.5) == pytest.approx(20e3)
