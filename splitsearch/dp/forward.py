"""The forward pass: the optimal trajectory from one initial SOC, re-optimised each step from the
actual (off-grid) state against the interpolated cost-to-go."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from splitsearch.dp.audit import audit_trajectory
from splitsearch.dp.backward import Backward, best_of_step
from splitsearch.dp.kernel import FEASIBLE_TOL
from splitsearch.dp.problem import DPProblem
from splitsearch.dp.transitions import TransitionKind, stage_transitions, with_shifts

@dataclass
class DPResult:
    """The optimal trajectory from one initial SOC: per-step table, fuel and audit."""

    frame: "object"
    fuel_g: float
    soc_start: float
    soc_end: float
    feasible: bool
    infeasible_step: int | None
    audit: dict

    def to_pandas(self) -> pd.DataFrame:
        """One row per step: state, decision, torques, mid-step speeds, fuel, battery power, SOC."""
        return self.frame


def forward_pass(problem: DPProblem, backward: Backward, soc0: float, engine_on0: bool = False) -> DPResult:
    """Follow the optimum from (engine off, or running at its best grid speed, SOC0), re-optimising
    each step against the interpolated cost-to-go from the actual (off-grid) state."""
    return forward_passes(problem, backward, [soc0], engine_on0)[0]


def forward_passes(problem: DPProblem, backward: Backward, socs, engine_on0: bool = False) -> list[DPResult]:
    """:func:`forward_pass` from each initial SOC, the traces advanced step by step together so that
    a (step, mode, engine state) that several of them reach has its transitions evaluated once and
    the kernel called once, with their SOCs as its columns (each column is computed on its own: each
    trace is what it would be alone, ``tests/unit/test_ddp.py``)."""
    traces = [_trace(problem, backward, float(s), engine_on0) for s in socs]
    requests = [next(t) for t in traces]
    results: list = [None] * len(traces)
    while any(r is None for r in results):
        k = min(req[0][0] for req, r in zip(requests, results) if r is None)
        sharing: dict = {}
        for i in range(len(traces)):
            if results[i] is None and requests[i][0][0] == k:
                sharing.setdefault(requests[i][0], []).append(i)
        for key, members in sharing.items():
            _, mode, on, w_e = key
            tr = with_shifts(problem, k, stage_transitions(problem, k, source_speeds=[w_e] if on else [], from_off=not on, mode=mode), mode)
            if tr.src.size:
                _, best_row, best_next, _ = best_of_step(problem, tr, backward.cost_to_go[k + 1], backward.violation[k + 1], 1,
                                                         soc=[requests[i][1] for i in members], src=np.zeros(tr.src.size, dtype=np.int64))
            for n, i in enumerate(members):
                answer = (tr, int(best_row[0, n]), float(best_next[0, n])) if tr.src.size else (tr, -1, 0.0)
                try:
                    requests[i] = traces[i].send(answer)
                except StopIteration as done:
                    results[i] = done.value
    return results


def _trace(problem: DPProblem, backward: Backward, soc0: float, engine_on0: bool):
    """One forward trace as a generator: yields ((step, mode, engine on, engine speed), SOC) and
    receives that step's transitions, the best of them from its SOC (−1: none) and the next SOC;
    returns the :class:`DPResult`."""
    g, pt = problem.grids, problem.powertrain
    on = engine_on0 or not g.engine_off
    soc = float(soc0)
    mode = int(problem.rule_modes[0]) if problem.rule_modes is not None else 0
    w_e = 0.0
    if on:
        # a running engine starts at the grid speed with the least cost-to-go (the initial engine
        # speed is free; with the engine-off state the vehicle starts with the engine off)
        rows_on = slice(mode * g.n_states, mode * g.n_states + g.n_on)
        J0, V0 = backward.cost_to_go[0][rows_on], backward.violation[0][rows_on]
        j = int(np.clip(np.searchsorted(g.soc, soc), 1, len(g.soc) - 1))
        h = (soc - g.soc[j - 1]) / (g.soc[j] - g.soc[j - 1])
        cost = (1 - h) * J0[:, j - 1] + h * J0[:, j]
        violation = (1 - h) * V0[:, j - 1] + h * V0[:, j]
        pick = np.argmin(np.where(violation <= FEASIBLE_TOL, cost, np.inf)) if (violation <= FEASIBLE_TOL).any() else np.argmin(violation)
        w_e = float(g.engine_speed_radps[int(pick)])
    rows = []
    infeasible = None
    for k in range(problem.n_steps):
        tr, best, soc_next = yield (k, mode, on, w_e), soc
        if best < 0:
            infeasible = k
            break
        d = {key: float(v[best]) for key, v in tr.detail.items()}
        v0, v1 = problem.speeds_mps[k], problem.speeds_mps[k + 1]
        rows.append({
            "step": k, "time_s": k * problem.dt_s, "speed_mps": v0, "speed_next_mps": v1,
            "mode": mode + 1, "mode_next": int(tr.dest_mode[best]) + 1,
            "engine_on": bool(on), "kind": int(tr.kind[best]),
            "throttle": float(g.throttle[tr.throttle_idx[best]]) if tr.throttle_idx[best] >= 0 else 0.0,
            "engine_speed_radps": w_e, "engine_speed_next_radps": float(tr.dest_speed[best]),
            "engine_torque_nm": d["t_e"], "mg1_torque_nm": d["t1"], "mg2_torque_nm": d["t2"], "brake_torque_nm": d["t_brake"],
            "engine_speed_mid_radps": d["w_e_mid"], "mg1_speed_mid_radps": d["w1_mid"], "mg2_speed_mid_radps": d["w2_mid"],
            "output_speed_mid_radps": float(pt.output_speed_radps(0.5 * (v0 + v1))),
            "fuel_g": float(tr.fuel_g[best]), "battery_power_w": float(tr.battery_power_w[best]),
            "soc": soc, "soc_next": soc_next,
        })
        soc = soc_next
        mode = int(tr.dest_mode[best])
        on = bool(TransitionKind.ends_on(tr.kind[best]))
        w_e = float(tr.dest_speed[best]) if on else 0.0
    frame = pd.DataFrame(rows)
    fuel = float(frame["fuel_g"].sum()) if len(frame) else 0.0
    audit = audit_trajectory(problem, frame) if len(frame) else {}
    return DPResult(frame, fuel, float(soc0), soc, infeasible is None, infeasible, audit)

