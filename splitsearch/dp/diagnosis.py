"""Why a DP step is infeasible: which constraint of Eq. (5.12) (or the battery) blocks it."""

from __future__ import annotations

import numpy as np

from splitsearch.dp.problem import DPProblem

CONSTRAINT_NAMES = ("engine_speed", "engine_accel", "mg1_speed", "mg2_speed", "mg1_torque", "mg2_torque", "battery_power")


def diagnose_step(problem: DPProblem, k: int, soc: float) -> dict:
    """Which constraint of Eq. (5.12) (or the battery) blocks step k: for every engine speed and
    control of every mode (engine on), count the inputs that fail *only* that constraint."""
    g, pt = problem.grids, problem.powertrain
    dt = problem.dt_s
    v0, v1 = problem.speeds_mps[k], problem.speeds_mps[k + 1]
    only = dict.fromkeys(CONSTRAINT_NAMES, 0)
    total = 0
    all_fails = []
    for step in problem.steps:
        c = step_inputs(problem, step, k)
        s, t1, t2, dw_e, w1 = c["state"], c["mg1_torque_nm"], c["mg2_torque_nm"], c["engine_accel_radps2"], c["engine_speed_next_radps"]
        lo1, hi1 = s.mg1_limits_nm
        lo2, hi2 = s.mg2_limits_nm
        p = s.battery_power_w()
        p_lo, p_hi = pt.battery.power_limits(soc)
        w1_max, w2_max = step.mg_max_speed_radps
        fails = {
            "engine_speed": (w1 < g.engine_speed_radps[0]) | (w1 > g.engine_speed_radps[-1]),
            "engine_accel": np.abs(dw_e) > g.engine_accel_limit_radps2,
            "mg1_speed": s.mg1_peak_speed_radps > w1_max,
            "mg2_speed": s.mg2_peak_speed_radps > w2_max,
            "mg1_torque": (t1 < lo1) | (t1 > hi1),
            "mg2_torque": (t2 < lo2) | (t2 > hi2),
            "battery_power": (p < p_lo) | (p > p_hi),
        }
        fails = {name: np.broadcast_to(v, t2.shape) for name, v in fails.items()}
        all_fails.append(fails)
        count = sum(v.astype(int) for v in fails.values())
        for name, v in fails.items():
            only[name] += int((v & (count == 1)).sum())
        total += int(t2.size)
    if any(only.values()):
        binding = max(only, key=only.get)
    else:  # every input breaks several limits: name the one broken most often
        broken = {name: 0 for name in CONSTRAINT_NAMES}
        for numbers_fails in all_fails:
            for name, v in numbers_fails.items():
                broken[name] += int(v.sum())
        binding = max(broken, key=broken.get)
    return {"step": k, "time_s": k * dt, "speed_mps": [float(v0), float(v1)], "binding_constraint": binding,
            "inputs_failing_only_this": only, "inputs": total}



def step_inputs(problem: DPProblem, step, k: int) -> dict:
    """Every engine-on input of step k in one mode on the (engine speed, throttle, MG1 or next speed)
    grid, without braking: the torques, the engine acceleration and next speed, and the step state."""
    g, pt, dt = problem.grids, problem.powertrain, problem.dt_s
    M = step.M
    out = step.output_over_step(problem.speeds_mps[k], problem.speeds_mps[k + 1], dt)
    w0 = g.engine_speed_radps[:, None, None]
    t_e = pt.engine.torque_from_throttle(g.throttle[None, :, None], w0)
    if g.mg1_control == "next_speed":  # inputs: throttle x next grid speed, MG1 and MG2 solved
        w1 = np.broadcast_to(g.engine_speed_radps[None, None, :], (g.n_on, len(g.throttle), g.n_on))
        dw_e = (w1 - w0) / dt
        t1, t2 = step.solve_rows(2, 3, dw_e - M[0, 0] * t_e - M[0, 1] * out.torque_nm, out.accel_radps2 - M[1, 0] * t_e - M[1, 1] * out.torque_nm)
    else:
        t1 = g.mg1_torque_nm[None, None, :]
        t2 = step.mg2_torque(out.accel_radps2, t_e, out.torque_nm, t1)
        dw_e = step.engine_accel(t_e, out.torque_nm, t1, t2)
        w1 = w0 + dt * dw_e
    return {"engine_torque_nm": t_e, "mg1_torque_nm": t1, "mg2_torque_nm": t2, "engine_accel_radps2": dw_e,
            "engine_speed_next_radps": w1, "state": step.evaluate(out, w0, w1, t_e, t1, t2)}
