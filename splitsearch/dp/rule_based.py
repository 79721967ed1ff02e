"""The rule-based controller of Table 2.1 driven through the DP's own model and grids (the DP's optimality check)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from splitsearch.dp.backward import Backward, soc_step, speed_weights
from splitsearch.dp.forward import DPResult
from splitsearch.dp.kernel import FEASIBLE_TOL, violation_rows
from splitsearch.dp.problem import DPProblem
from splitsearch.dp.transitions import TransitionKind, stage_transitions, with_shifts
from splitsearch.sim.controllers import ControllerInput, RuleBasedController

def rule_based_trajectory(problem: DPProblem, soc0: float, reachable: Backward | None = None) -> DPResult:
    """The rule-based controller of Table 2.1 driven through the DP's own model and grids.

    Each step, the controller (:class:`splitsearch.simulate.RuleBasedController`) decides engine
    on/off and its power from the step's wheel-power demand; among the DP's feasible transitions
    from the actual state, the one closest to that decision is taken (engine on: next engine
    speed nearest the optimal-line speed for the power, then engine power nearest the command;
    engine off: the least MG1 torque). Used as the optimality sanity check of the DP: on the same
    model, grid and cycle the DP must not need more fuel. With ``reachable`` (a backward pass),
    only transitions from which the cycle can still be finished are taken — its feasibility is
    used, not its costs — so the rules do not steer into a dead end of the grid.
    """
    g, pt = problem.grids, problem.powertrain
    controller = RuleBasedController(pt)
    ool = pt.engine.optimal_line()
    mass = pt.mass_kg
    on = False if g.engine_off else True
    w_e = 0.0 if not on else float(g.engine_speed_radps[0])
    soc, mode = float(soc0), 0
    rows, fuel, infeasible = [], 0.0, None
    for k in range(problem.n_steps):
        v0, v1 = problem.speeds_mps[k], problem.speeds_mps[k + 1]
        v_mid = 0.5 * (v0 + v1)
        p_d = (mass * (v1 - v0) / problem.dt_s + float(pt.road_load_force_n(v_mid))) * v_mid
        decision = controller.decide(ControllerInput(k * problem.dt_s, v0, p_d, soc, w_e, on, mode))
        tr = with_shifts(problem, k, stage_transitions(problem, k, source_speeds=[w_e] if on else [], from_off=not on, mode=mode), mode)
        soc_next, ok = soc_step(problem, tr, np.array([soc]))
        ok = ok[:, 0] & (tr.dest_mode == mode)
        if reachable is not None:
            i0, i1, f = speed_weights(problem, tr)
            ok &= violation_rows(np.ascontiguousarray(reachable.violation[k + 1]), i0, i1, f, np.ascontiguousarray(soc_next[:, 0]), g.soc) <= FEASIBLE_TOL
        if not ok.any():
            infeasible = k
            break
        dest_on = TransitionKind.ends_on(tr.kind)
        if decision.engine_on and (ok & dest_on).any():
            target = float(np.clip(ool.speed_for_power(max(decision.engine_power_w, 1.0)), g.engine_speed_radps[0], g.engine_speed_radps[-1]))
            power = tr.detail["t_e"] * tr.detail["w_e_mid"]
            score = ((tr.dest_speed - target) / (g.engine_speed_radps[1] - g.engine_speed_radps[0])) ** 2 + ((power - decision.engine_power_w) / 1e3) ** 2
            score = np.where(ok & dest_on, score, np.inf)
        elif not decision.engine_on and (ok & ~dest_on).any():
            score = np.where(ok & ~dest_on, np.abs(tr.detail["t1"]), np.inf)
        else:
            score = np.where(ok, tr.fuel_g, np.inf)  # the decision cannot be followed: least fuel
        best = int(np.argmin(score))
        fuel += float(tr.fuel_g[best])
        rows.append({"step": k, "engine_on_decision": decision.engine_on, "kind": int(tr.kind[best]), "fuel_g": float(tr.fuel_g[best]),
                     "soc": soc, "soc_next": float(soc_next[best, 0])})
        soc = float(soc_next[best, 0])
        on = bool(TransitionKind.ends_on(tr.kind[best]))
        w_e = float(tr.dest_speed[best]) if on else 0.0
    return DPResult(pd.DataFrame(rows), fuel, float(soc0), soc, infeasible is None, infeasible, {})

