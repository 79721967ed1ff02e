"""The audit of a DP trajectory: mechanical energy balance, Coulomb count, constraint margins."""

from __future__ import annotations

import numpy as np

from splitsearch.dp.problem import DPProblem
from splitsearch.dp.transitions import TransitionKind
from splitsearch.powertrain.step import kinetic_energy_j


def audit_trajectory(problem: DPProblem, frame) -> dict:
    """Energy balance of a DP trajectory: Σ T·ω̄·Δt over the nodes against the kinetic-energy change
    (exact for the discretisation), the battery's SOC change against its Coulomb count, and the
    constraint margins that were used."""
    pt = problem.powertrain
    J = pt.inertias
    dt = problem.dt_s
    modes = frame["mode"].to_numpy() - 1
    modes_next = frame["mode_next"].to_numpy() - 1
    t_road = pt.road_load_torque_nm(0.5 * (frame["speed_mps"] + frame["speed_next_mps"]).to_numpy())
    w_out0 = pt.output_speed_radps(frame["speed_mps"].to_numpy())
    w_out1 = pt.output_speed_radps(frame["speed_next_mps"].to_numpy())
    w_e0 = frame["engine_speed_radps"].to_numpy()
    w_e1 = frame["engine_speed_next_radps"].to_numpy()

    def kinetic(w_e, w_out, mode_of_row):
        Ns = np.stack([problem.modes[m].N for m in mode_of_row])
        w1 = Ns[:, 0, 0] * w_e + Ns[:, 0, 1] * w_out
        w2 = Ns[:, 1, 0] * w_e + Ns[:, 1, 1] * w_out
        return kinetic_energy_j(J, w_e, w_out, w1, w2)

    work = (
        frame["engine_torque_nm"] * frame["engine_speed_mid_radps"]
        + frame["mg1_torque_nm"] * frame["mg1_speed_mid_radps"]
        + frame["mg2_torque_nm"] * frame["mg2_speed_mid_radps"]
        + (frame["brake_torque_nm"] - t_road) * frame["output_speed_mid_radps"]
    ).to_numpy() * dt
    dke = kinetic(w_e1, w_out1, modes) - kinetic(w_e0, w_out0, modes)
    shifted = modes_next != modes
    shift_j = float((kinetic(w_e1, w_out1, modes_next) - kinetic(w_e1, w_out1, modes))[shifted].sum()) if shifted.any() else 0.0
    # the engine-stop steps dissipate the engine's kinetic energy in its own (negative) torque
    residual = work - dke
    throughput = np.abs(work).sum() + 1.0
    fuel_j = float(frame["fuel_g"].sum()) * pt.engine.fuel_lhv_j_per_g
    return {
        "mechanical_imbalance_j": float(residual.sum()),
        "mechanical_imbalance_relative": float(np.abs(residual).sum() / throughput),
        "largest_step_imbalance_j": float(np.abs(residual).max()),
        "tolerance_relative": 1e-9,
        "balanced": bool(np.abs(residual).sum() / throughput <= 1e-9),
        "engine_work_mj": float((frame["engine_torque_nm"] * frame["engine_speed_mid_radps"]).sum() * dt / 1e6),
        "fuel_energy_mj": fuel_j / 1e6,
        "soc_change": float(frame["soc_next"].iloc[-1] - frame["soc"].iloc[0]),
        "soc_coulomb_check": _coulomb_check(pt, frame, dt),
        "cycle_following": "exact (the cycle's speeds are imposed at every step)",
        "mode_shifts": int(shifted.sum()),
        "shift_kinetic_mismatch_j": shift_j,
        "constraint_margins": _margins(problem, frame),
    }


def _coulomb_check(pt, frame, dt) -> float:
    """Largest difference between each step's SOC change and −I·Δt/Q recomputed from its power (Eq. 2.12)."""
    batt = pt.battery
    current = batt.current(frame["soc"].to_numpy(), frame["battery_power_w"].to_numpy())
    expected = frame["soc"].to_numpy() - current * dt / batt.capacity_c
    return float(np.abs(expected - frame["soc_next"].to_numpy()).max())


def _margins(problem: DPProblem, frame) -> dict:
    """Smallest normalised margin to each limit of Eq. (5.12) along the trajectory (≥ 0: respected)."""
    pt, g = problem.powertrain, problem.grids
    w1, w2 = frame["mg1_speed_mid_radps"].to_numpy(), frame["mg2_speed_mid_radps"].to_numpy()
    t1, t2 = frame["mg1_torque_nm"].to_numpy(), frame["mg2_torque_nm"].to_numpy()
    lo1, hi1 = pt.mg1.torque_limits(w1)
    lo2, hi2 = pt.mg2.torque_limits(w2)
    braking = frame["brake_torque_nm"].to_numpy() < 0
    p = frame["battery_power_w"].to_numpy()
    p_lo, p_hi = pt.battery.power_limits(frame["soc"].to_numpy())
    on = TransitionKind.ends_on(frame["kind"].to_numpy())
    w_next = frame["engine_speed_next_radps"].to_numpy()
    span = g.engine_speed_radps[-1] - g.engine_speed_radps[0]
    out = {
        "mg1_speed": float(((pt.mg_max_speed_radps(1) - np.abs(w1)) / pt.mg_max_speed_radps(1)).min()),
        "mg2_speed": float(((pt.mg_max_speed_radps(2) - np.abs(w2)) / pt.mg_max_speed_radps(2)).min()),
        "mg1_torque": float((np.minimum(hi1 - t1, t1 - lo1) / np.maximum(hi1 - lo1, 1e-9)).min()),
        "mg2_torque": float((np.where(braking, hi2 - t2, np.minimum(hi2 - t2, t2 - lo2)) / np.maximum(hi2 - lo2, 1e-9)).min()),
        "battery_power": float((np.minimum(p_hi - p, p - p_lo) / np.maximum(p_hi - p_lo, 1e-9)).min()),
        "soc": float(np.minimum(frame["soc_next"] - g.soc[0], g.soc[-1] - frame["soc_next"]).min() / (g.soc[-1] - g.soc[0])),
    }
    if on.any():
        out["engine_speed"] = float((np.minimum(w_next[on] - g.engine_speed_radps[0], g.engine_speed_radps[-1] - w_next[on]) / span).min())
    return out

