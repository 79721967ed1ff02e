"""Stochastic dynamic programming controller for power-split designs (thesis section 6.2).

States x = (P_d, v, SOC) on grids, control u = P_e (engine off or a power on the optimal
operating line; the engine layer of section 6.1 does the rest, :mod:`splitsearch.sim.powerflow`).
Per step (Δt = ``[sdp] step_s``):

* P_d' ~ the Markov chain of Eq. (6.5) given (P_d, v) (:mod:`splitsearch.sim.markov`);
* v' from the vehicle's energy balance at demand P_d (:func:`splitsearch.sim.markov.next_speed_mps`);
* SOC' from the battery (Eqs. 2.12-2.13) at the power the engine layer draws at the mid-step
  speed, P_d and P_e;
* cost g(x, u) = fuel_k + α Δ_SOC², Δ_SOC = SOC_k − SOC_d below the target and 0 above (Eq. 6.6),
  plus ``penalty_g`` for a control that violates Eq. (6.7) (engine speed, MG speeds and torques,
  through the engine layer) or leaves the battery's power limits or SOC window.

J_π(x) = g(x, π(x)) + γ Σ p_xx' J_π(x') (Eq. 6.6) is solved by policy iteration (Howard): exact
policy evaluation by successive approximation until no cost changes by more than
``tolerance_g · (1 − γ) / γ`` (so J is within ``tolerance_g`` of its fixed point), then the
improvement of Eq. (6.8); repeated until the policy no longer changes. The cost-to-go at the next
state is interpolated linearly in v' and SOC' (P_d' lies on its grid).

For dual-mode designs the model uses mode 2 at mid-step speeds ≥ ``[controller]
shift_up_speed_mps`` (the thesis maps the gear from the vehicle speed, section 6.2).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from splitsearch.errors import ConfigError
from splitsearch.memory import check_memory, sdp_bytes
import splitsearch.sim.markov as markov
from splitsearch.sim.powerflow import EnginePowerMap, MapController, PowerFlowModel, battery_step, engine_power_candidates

POLICY_FORMAT = "splitsearch-sdp-policy-1"


@dataclass
class SDPProblem:
    """Arrays of one SDP: states (P_d i, v l, SOC m), controls a."""

    power_demand_w: np.ndarray  # (n_pd,)
    speed_mps: np.ndarray  # (n_v,)
    soc: np.ndarray  # (n_soc,) uniform
    engine_power_w: np.ndarray  # (n_a,)
    transition: np.ndarray  # P[l, i, j]
    cost: np.ndarray  # g[i, l, a, m]
    speed_lo: np.ndarray  # (n_pd, n_v) index of the grid speed below v'
    speed_w: np.ndarray  # weight of speed_lo + 1
    soc_lo: np.ndarray  # (n_pd, n_v, n_a, n_soc) index of the grid SOC below SOC'
    soc_w: np.ndarray
    discount: float
    chain: object = None
    info: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        return len(self.power_demand_w), len(self.speed_mps), len(self.soc)

    def expected_on_grid(self, J: np.ndarray) -> np.ndarray:
        """E0[i, l, m] = Σ_j P[l, i, j] J(P_d^j, v'(i, l), SOC^m), linear in v'."""
        Jt = J.transpose(1, 0, 2)  # (n_v, n_pd_j, n_soc)
        w = self.speed_w[:, :, None, None]
        Jv = (1.0 - w) * Jt[self.speed_lo] + w * Jt[np.minimum(self.speed_lo + 1, len(self.speed_mps) - 1)]
        return np.einsum("lij,iljm->ilm", self.transition, Jv, optimize=True)

    def q_values(self, J: np.ndarray) -> np.ndarray:
        """Q[i, l, a, m] = g + γ E[J(x')] (the bracket of Eq. 6.8) for every control."""
        E0 = self.expected_on_grid(J)
        n_pd, n_v, _ = self.shape
        ii = np.arange(n_pd)[:, None, None, None]
        ll = np.arange(n_v)[None, :, None, None]
        hi = np.minimum(self.soc_lo + 1, len(self.soc) - 1)
        E = (1.0 - self.soc_w) * E0[ii, ll, self.soc_lo] + self.soc_w * E0[ii, ll, hi]
        return self.cost + self.discount * E

    def policy_parts(self, policy: np.ndarray):
        """g_π and the SOC interpolation indices/weights under a policy π[i, l, m]."""
        a = policy[:, :, None, :]
        pick = lambda arr: np.take_along_axis(arr, a, axis=2)[:, :, 0, :]  # noqa: E731
        return pick(self.cost), pick(self.soc_lo), pick(self.soc_w)

    def evaluate_once(self, J, g_pi, lo_pi, w_pi) -> np.ndarray:
        E0 = self.expected_on_grid(J)
        n_pd, n_v, _ = self.shape
        ii = np.arange(n_pd)[:, None, None]
        ll = np.arange(n_v)[None, :, None]
        hi = np.minimum(lo_pi + 1, len(self.soc) - 1)
        return g_pi + self.discount * ((1.0 - w_pi) * E0[ii, ll, lo_pi] + w_pi * E0[ii, ll, hi])


@dataclass
class SDPSolution:
    policy: np.ndarray  # π[i, l, m]: control index
    cost_to_go: np.ndarray  # J[i, l, m]
    iterations: int
    evaluation_sweeps: list
    seconds: float
    converged: bool

    @property
    def seconds_per_iteration(self) -> float:
        return self.seconds / max(self.iterations, 1)


def evaluate_policy(problem: SDPProblem, policy, J0=None, tolerance: float = 1e-3, max_sweeps: int = 100_000):
    """J_π of Eq. (6.6) by successive approximation from J0, to within ``tolerance`` of the fixed point."""
    g_pi, lo_pi, w_pi = problem.policy_parts(policy)
    J = np.zeros(problem.shape) if J0 is None else J0.copy()
    threshold = tolerance * (1.0 - problem.discount) / problem.discount
    for sweep in range(1, max_sweeps + 1):
        J_new = problem.evaluate_once(J, g_pi, lo_pi, w_pi)
        change = float(np.max(np.abs(J_new - J)))
        J = J_new
        if change <= threshold:
            return J, sweep
    return J, max_sweeps


def policy_iteration(problem: SDPProblem, tolerance: float = 1e-3, max_iterations: int = 50, progress=None) -> SDPSolution:
    """Howard's policy iteration (Eq. 6.8) from the greedy policy (least immediate cost)."""
    start = time.perf_counter()
    policy = np.argmin(problem.cost, axis=2)
    J, sweeps = None, []
    converged = False
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        J, n = evaluate_policy(problem, policy, J, tolerance)
        sweeps.append(n)
        Q = problem.q_values(J)
        current = np.take_along_axis(Q, policy[:, :, None, :], axis=2)[:, :, 0, :]
        best = np.argmin(Q, axis=2)
        best_q = np.take_along_axis(Q, best[:, :, None, :], axis=2)[:, :, 0, :]
        # keep the current control unless another is better by more than rounding (no cycling on ties)
        improve = best_q < current - 1e-9 * np.maximum(1.0, np.abs(current))
        if progress:
            progress(iterations / max_iterations)
        if not improve.any():
            converged = True
            break
        policy = np.where(improve, best, policy)
    return SDPSolution(policy, J, iterations, sweeps, time.perf_counter() - start, converged)


def value_iteration(problem: SDPProblem, tolerance: float = 1e-6, max_sweeps: int = 100_000) -> SDPSolution:
    """J ← min_u [g + γ E J] until converged (the reference policy iteration must reproduce)."""
    start = time.perf_counter()
    J = np.zeros(problem.shape)
    threshold = tolerance * (1.0 - problem.discount) / problem.discount
    for sweep in range(1, max_sweeps + 1):
        J_new = problem.q_values(J).min(axis=2)
        change = float(np.max(np.abs(J_new - J)))
        J = J_new
        if change <= threshold:
            break
    policy = np.argmin(problem.q_values(J), axis=2)
    return SDPSolution(policy, J, sweep, [sweep], time.perf_counter() - start, change <= threshold)


def _grids(powertrain):
    sec, batt = powertrain.config.sdp, powertrain.config.battery
    speeds = sec.speed_mps.values()
    if sec.power_demand_kw is not None:
        power = sec.power_demand_kw.values() * 1e3
    else:
        demand = markov.training_demand_w(powertrain, sec.training_cycles, sec.step_s)
        lo, hi = float(demand.min()), float(demand.max())
        power = np.linspace(lo, hi, sec.power_demand_points)
        if not (power == 0).any():  # keep P_d = 0 a grid point (standstill and coasting)
            power = np.sort(np.r_[power[np.argsort(np.abs(power))[1:]], 0.0])
    n_soc = int(round((batt.soc_max - batt.soc_min) / sec.soc_step))
    shape = (len(power), len(speeds), sec.engine_power_points, n_soc + 1)  # the guard before any table over them is made
    check_memory(sdp_bytes(*shape), f"the SDP controller (P_d {shape[0]} x v {shape[1]} x SOC {shape[3]} states, {shape[2]} engine powers)")
    soc = np.linspace(batt.soc_min, batt.soc_max, n_soc + 1)
    if len(speeds) < 2 or len(power) < 3 or len(soc) < 3:
        raise ConfigError("[sdp] grids: need at least 2 speeds, 3 power demands and 3 SOC points")
    return power, speeds, soc


def check_size(powertrain) -> None:
    """The memory guard on the SDP's grids (``[sdp]``), before anything is solved or written."""
    _grids(powertrain)


def build_problem(powertrain, power_demand_w=None, speed_mps=None, soc=None, engine_power_w=None, chain=None) -> SDPProblem:
    """The SDP of ``powertrain`` with its ``[sdp]`` settings (grids may be given, for tests)."""
    pt, sec, batt = powertrain, powertrain.config.sdp, powertrain.config.battery
    start = time.perf_counter()
    if power_demand_w is None or speed_mps is None or soc is None:
        power_demand_w, speed_mps, soc = _grids(pt)
    power_demand_w, speed_mps, soc = (np.asarray(x, dtype=float) for x in (power_demand_w, speed_mps, soc))
    candidates = engine_power_candidates(pt, sec.engine_power_points) if engine_power_w is None else np.asarray(engine_power_w, float)
    if chain is None:
        chain = markov.estimate(pt, speed_mps, power_demand_w, sec.training_cycles, sec.step_s, sec.smoothing_cells)
    dt = sec.step_s
    # next speed, its interpolation on the speed grid, and the mid-step speed the powertrain runs at
    P, V = np.meshgrid(power_demand_w, speed_mps, indexing="ij")
    v_next = markov.next_speed_mps(pt, V, P, dt)
    v_next_c = np.clip(v_next, speed_mps[0], speed_mps[-1])
    speed_lo = np.clip(np.searchsorted(speed_mps, v_next_c, side="right") - 1, 0, len(speed_mps) - 2)
    speed_w = (v_next_c - speed_mps[speed_lo]) / (speed_mps[speed_lo + 1] - speed_mps[speed_lo])
    v_mid = 0.5 * (V + v_next)
    model = PowerFlowModel(pt)
    shape = (len(power_demand_w), len(speed_mps), len(candidates))
    fuel, pb, ok = np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=bool)
    braking = np.zeros(shape, dtype=bool)
    modes = np.zeros(V.shape, dtype=int)
    if model.n_modes == 2:
        modes = (v_mid >= pt.config.controller.shift_up_speed_mps).astype(int)
    for mode in range(model.n_modes):
        flow = model.evaluate(P[:, :, None], v_mid[:, :, None], candidates[None, None, :], mode)
        sel = (modes == mode)[:, :, None] & np.ones(shape, dtype=bool)
        fuel[sel], pb[sel], ok[sel], braking[sel] = flow.fuel_gps[sel], flow.battery_power_w[sel], flow.feasible[sel], flow.braking[sel]
    # battery over the SOC grid
    soc4 = soc[None, None, None, :]
    soc_next, batt_ok, _ = battery_step(pt.battery, soc4, pb[..., None], braking[..., None], dt)
    # the SOC window; a braking step may push SOC over the top (the simulation regenerates anyway)
    window_ok = (soc_next >= batt.soc_min - 1e-9) & ((soc_next <= batt.soc_max + 1e-9) | braking[..., None])
    feasible = ok[..., None] & batt_ok & window_ok
    target = sec.soc_target if sec.soc_target is not None else batt.soc_initial
    delta = np.minimum(soc - target, 0.0)
    cost = fuel[..., None] * dt + sec.soc_weight * delta[None, None, None, :] ** 2 + np.where(feasible, 0.0, sec.penalty_g)
    s_c = np.clip(soc_next, soc[0], soc[-1])
    dsoc = soc[1] - soc[0]
    soc_lo = np.clip(np.floor((s_c - soc[0]) / dsoc + 1e-12).astype(np.int64), 0, len(soc) - 2)
    soc_w = np.clip((s_c - soc[soc_lo]) / dsoc, 0.0, 1.0)
    info = {
        "states": int(len(power_demand_w) * len(speed_mps) * len(soc)),
        "grid": f"P_d {len(power_demand_w)} ({power_demand_w[0] / 1e3:.1f}..{power_demand_w[-1] / 1e3:.1f} kW) x v {len(speed_mps)} "
                f"({speed_mps[0]:g}..{speed_mps[-1]:g} m/s) x SOC {len(soc)} ({soc[0]:.2f}..{soc[-1]:.2f}); P_e {len(candidates)} (incl. off)",
        "soc_target": target, "soc_weight": sec.soc_weight, "discount": sec.discount, "penalty_g": sec.penalty_g,
        "step_s": dt, "training_cycles": list(chain.cycles), "markov_observations": chain.n_observations,
        "markov_rows_visited": int(chain.visited.sum()), "markov_rows": int(chain.visited.size),
        "build_s": round(time.perf_counter() - start, 3),
    }
    return SDPProblem(power_demand_w, speed_mps, soc, candidates, chain.probabilities, cost, speed_lo, speed_w, soc_lo, soc_w,
                      sec.discount, chain, info)


def solve(powertrain, progress=None) -> tuple[EnginePowerMap, dict]:
    """Build and solve the SDP of ``powertrain``: the policy map P_e(P_d, v, SOC) (Fig. 6.6) and a record."""
    problem = build_problem(powertrain)
    sec = powertrain.config.sdp
    solution = policy_iteration(problem, sec.tolerance_g, sec.max_iterations, progress)
    table = EnginePowerMap(problem.power_demand_w, problem.speed_mps, problem.soc,
                           problem.engine_power_w[solution.policy][None, ...])
    record = {
        **problem.info,
        "iterations": solution.iterations,
        "converged": solution.converged,
        "evaluation_sweeps": solution.evaluation_sweeps,
        "solve_s": round(solution.seconds, 2),
        "seconds_per_iteration": round(solution.seconds_per_iteration, 3),
        "tolerance_g": sec.tolerance_g,
        "expected_cost_at_target_g": float(np.interp(problem.info["soc_target"], problem.soc,
                                                     solution.cost_to_go[np.argmin(np.abs(problem.power_demand_w)), 0])),
    }
    return table, record


def policy_meta(powertrain, record: dict) -> dict:
    return {"format": POLICY_FORMAT, "vehicle": powertrain.vehicle.name, "design": powertrain.design.code,
            "mode2": powertrain.mode2.code if powertrain.mode2 else None, "gear_ratios": list(powertrain.gear_ratios),
            "sdp": powertrain.config.sdp.model_dump(), "battery": powertrain.config.battery.model_dump(), "record": record}


def load_policy(powertrain, path) -> tuple[EnginePowerMap, dict]:
    """A saved policy, checked against the powertrain it is to drive (same vehicle, design and settings)."""
    table, meta = EnginePowerMap.load(path)
    expected = policy_meta(powertrain, {})
    for key in ("format", "vehicle", "design", "mode2", "gear_ratios", "sdp", "battery"):
        if meta.get(key) != expected[key]:
            raise ConfigError(f"policy file {path}: its {key} {meta.get(key)!r} differs from this run's {expected[key]!r}; re-solve (omit --policy)")
    return table, meta


class SDPController(MapController):
    """The SDP policy (section 6.2), interpolated online (time-invariant state feedback)."""

    def __init__(self, powertrain, table: EnginePowerMap | None = None, record: dict | None = None):
        if table is None:
            table, record = solve(powertrain)
        self.record = record or {}
        super().__init__(powertrain, table)
