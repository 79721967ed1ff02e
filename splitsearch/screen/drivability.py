"""The drivability stage (thesis section 4.2, Eq. 4.11, Fig. 4.6).

The launch of Fig. 4.6 is run at constant wheel power ``power_kw`` from rest. Constant power
needs unbounded force only at the instant t = 0, which is not a sample: the profile is
integrated once for the vehicle (analytically for the first 10 ms, then RK4) and sampled every
``step_s`` from t = step_s until it reaches ``final_speed_mph`` (or ``duration_s``). At each sample the vehicle speed and acceleration are given. For every input
of a grid of engine operating points (speed × throttle) and MG1 torques, the MG speeds follow
from the kinematics (Eq. 4.8), and the MG2 torque and the engine acceleration from the two-DOF
dynamics (Eq. 3.4) with the output acceleration imposed. Every constraint of Eq. (4.11) is
checked — engine speed and its rate, MG1 and MG2 speeds and torques — plus the battery power
limit. A design passes when at every sample some input meets them all.

Metrics: ``first_fail_time_s``, ``binding_constraint`` (at the first failing sample, the worst
constraint of the input that comes closest), and ``smallest_margin`` (over the launch, the best
input's smallest normalised margin: ≥ 0 passes; a margin is the distance to the limit divided by
the limit's scale).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pandas as pd

from splitsearch.powertrain.cycles import MPS_PER_MPH
from splitsearch.design.codes import Design
from splitsearch.parallel import Runner
from splitsearch.screen.base import apply_checks
from splitsearch.screen.criteria import ScreeningCriteria

RADPS_PER_RPM = np.pi / 30.0
START_S = 0.01
TOP_CANDIDATES = 2000  # closest inputs whose battery margin is evaluated when none meets the other limits
CONSTRAINTS = ("engine_accel", "mg1_speed", "mg1_torque", "mg2_speed", "mg2_torque", "battery_power")
COLUMNS = ("passed", "reason", "first_fail_time_s", "binding_constraint", "smallest_margin", "launch_samples")


@dataclass(frozen=True)
class LaunchProfile:
    time_s: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    reached_final_speed: bool
    time_to_final_speed_s: float


def launch_profile(criteria: ScreeningCriteria, powertrain) -> LaunchProfile:
    """Fig. 4.6: constant wheel power from rest.

    The start: at constant power the force P/v is unbounded only at t = 0 itself. By default the
    first ``START_S`` are integrated analytically (v = sqrt(2 P t / m), road load negligible at
    walking pace), then RK4 at 10 ms; with ``start_speed_mps`` > 0 the force is held at
    P / v_start below that speed (a gentler, slower launch; the summary says if 50 mph is still
    reached in time); the samples are t = step_s, 2 step_s, ... (t = 0 is not a sample),
    up to the time the final speed is reached, or ``duration_s``.
    """
    c = criteria.drivability
    mass = powertrain.mass_kg + powertrain.vehicle.wheel_inertia_kgm2 / powertrain.vehicle.wheel_radius_m**2
    power = c.power_kw * 1e3
    v_final = c.final_speed_mph * MPS_PER_MPH

    v_start = c.start_speed_mps

    def accel(v):
        return (power / max(v, v_start) - float(powertrain.road_load_force_n(v))) / mass

    h = 0.01
    if v_start > 0:
        t, v = 0.0, 0.0
        ts, vs = [0.0], [0.0]
    else:
        t = START_S
        v = float(np.sqrt(2 * power * t / mass))
        ts, vs = [0.0, t], [0.0, v]
    reached = None
    while t < c.duration_s - 1e-12:
        k1 = accel(v)
        k2 = accel(v + 0.5 * h * k1)
        k3 = accel(v + 0.5 * h * k2)
        k4 = accel(v + h * k3)
        v += h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        t += h
        ts.append(t)
        vs.append(v)
        if v >= v_final:
            reached = t
            break
    ts, vs = np.array(ts), np.array(vs)
    end = ts[-1]
    samples = np.arange(c.step_s, end + 1e-9, c.step_s)
    speed = np.interp(samples, ts, vs)
    acc = np.array([accel(x) for x in speed])
    return LaunchProfile(samples, speed, acc, reached is not None, float(reached if reached is not None else end))


@functools.lru_cache(maxsize=4)
def _setup(criteria_json: str):
    from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

    criteria = ScreeningCriteria.model_validate_json(criteria_json)
    config = load_vehicle_config(criteria.vehicle)
    updates = {}
    if criteria.mg1_power_kw:
        updates["mg1"] = config.mg1.model_copy(update={"rated_power_kw": criteria.mg1_power_kw})
    if criteria.mg2_power_kw:
        updates["mg2"] = config.mg2.model_copy(update={"rated_power_kw": criteria.mg2_power_kw})
    config = config.model_copy(update=updates)
    # any design will do to get the components; the kinematics are rebuilt per design
    powertrain = build_powertrain(config, "C0 0C S0 RS", None, criteria.gear_ratios)
    profile = launch_profile(criteria, powertrain)
    return criteria, powertrain, profile


def check_design(code: str, criteria: ScreeningCriteria) -> dict:
    """Drivability of one design (module docstring)."""
    from splitsearch.design.model import D_at, dynamics_matrix_numeric, mg_speed_matrix_numeric

    criteria, pt, profile = _setup(criteria.model_dump_json())
    design = Design.parse(code)
    D = D_at(design, criteria.gear_ratios)
    scale = np.abs(D).max()
    if abs(np.linalg.det(D[:2])) < 1e-9 * scale**2 or abs(np.linalg.det(D[2:])) < 1e-9 * scale**2:
        return _result(False, f"kinematics singular at K = {criteria.gear_ratios}", 0.0, "kinematics", -np.inf, 0)
    M = dynamics_matrix_numeric(D, pt.inertias)
    N = mg_speed_matrix_numeric(D)
    if abs(M[1, 3]) < 1e-12 * np.abs(M).max():
        return _result(False, "MG2 torque cannot act on the output (M[out, MG2] = 0)", 0.0, "mg2_torque", -np.inf, 0)
    g = _grids(criteria.model_dump_json())
    mg1, mg2 = pt.mg1, pt.mg2
    w_e, t1, T_e = g["w_e"], g["t1"], g["T_e"]
    acc_lim, w1_max, w2_max = g["acc_lim"], g["w1_max"], g["w2_max"]
    p_lo, p_hi, p_scale, t1_scale, t2_scale = g["p_lo"], g["p_hi"], g["p_scale"], g["t1_scale"], g["t2_scale"]
    r_w, fd = pt.vehicle.wheel_radius_m, pt.vehicle.final_drive_ratio

    smallest = np.inf
    for k, (v, a) in enumerate(zip(profile.speed_mps, profile.accel_mps2)):
        w_out = v * fd / r_w
        dw_out = a * fd / r_w
        t_out = -float(pt.road_load_force_n(v)) * r_w / fd
        w1 = w_e * N[0, 0] + w_out * N[0, 1]  # (E,)
        w2 = w_e * N[1, 0] + w_out * N[1, 1]
        lo1, hi1 = mg1.torque_limits(w1)
        lo2, hi2 = mg2.torque_limits(w2)
        # margins that need no map lookup, on the whole grid (E, H, G)
        Te = T_e[:, :, None]
        T1 = t1[None, None, :]
        T2 = (dw_out - M[1, 0] * Te - M[1, 1] * t_out - M[1, 2] * T1) / M[1, 3]
        dw_e = M[0, 0] * Te + M[0, 1] * t_out + M[0, 2] * T1 + M[0, 3] * T2
        cheap = [
            (acc_lim - np.abs(dw_e)) / acc_lim,
            np.broadcast_to(((w1_max - np.abs(w1)) / w1_max)[:, None, None], T2.shape),
            np.broadcast_to((np.minimum(hi1[:, None, None] - T1, T1 - lo1[:, None, None]) / t1_scale), T2.shape),
            np.broadcast_to(((w2_max - np.abs(w2)) / w2_max)[:, None, None], T2.shape),
            np.minimum(hi2[:, None, None] - T2, T2 - lo2[:, None, None]) / t2_scale,
        ]
        cheap_min = np.minimum.reduce(cheap).ravel()
        # the battery margin (MG efficiency maps) on the inputs that meet every other limit,
        # or, when none does, on the closest ones (for the report)
        ok = np.flatnonzero(cheap_min >= 0)
        pool = ok if ok.size else np.argsort(-cheap_min)[:TOP_CANDIDATES]
        e_i, _, g_i = np.unravel_index(pool, T2.shape)
        t2_flat = T2.ravel()[pool]
        p_elec = mg1.electrical_power(w1[e_i], t1[g_i]) + mg2.electrical_power(w2[e_i], t2_flat)
        battery = np.minimum(p_hi - p_elec, p_elec - p_lo) / p_scale
        total = np.minimum(cheap_min[pool], battery)
        best = int(np.argmax(total))
        best_margin = float(total[best])
        smallest = min(smallest, best_margin)
        if best_margin < 0:
            flat = pool[best]
            names = list(CONSTRAINTS)
            values = [float(m.ravel()[flat]) for m in cheap] + [float(battery[best])]
            binding = names[int(np.argmin(values))]
            t = float(profile.time_s[k])
            return _result(
                False,
                f"launch fails at t = {t:g} s ({v / MPS_PER_MPH:.1f} mph): {binding} limit binds for every input",
                t,
                binding,
                smallest,
                k + 1,
            )
    return _result(True, "", np.nan, "", smallest, len(profile.time_s))


@functools.lru_cache(maxsize=4)
def _grids(criteria_json: str) -> dict:
    criteria, pt, _ = _setup(criteria_json)
    c = criteria.drivability
    w_e = c.engine_speed_rpm.values() * RADPS_PER_RPM
    p_lo, p_hi = (float(x) for x in pt.battery.power_limits(c.soc))
    return {
        "w_e": w_e,
        "t1": c.mg1_torque_nm.values(),
        "T_e": pt.engine.torque_from_throttle(c.throttle.values()[None, :], w_e[:, None]),
        "acc_lim": c.engine_accel_limit_rpm_per_s * RADPS_PER_RPM,
        "w1_max": pt.mg_max_speed_radps(1),
        "w2_max": pt.mg_max_speed_radps(2),
        "p_lo": p_lo,
        "p_hi": p_hi,
        "p_scale": max(p_hi, -p_lo, 1.0),
        "t1_scale": float(pt.mg1.max_torque_nm_vs_speed.max()),
        "t2_scale": float(pt.mg2.max_torque_nm_vs_speed.max()),
    }


def _result(passed, reason, t, binding, margin, samples) -> dict:
    return {
        "passed": bool(passed),
        "reason": reason,
        "first_fail_time_s": float(t) if not passed else float("nan"),
        "binding_constraint": binding,
        "smallest_margin": float(margin),
        "launch_samples": int(samples),
    }


def drivability_stage(designs: pd.DataFrame, criteria: ScreeningCriteria, runner: Runner | None = None, chunks: int = 16) -> pd.DataFrame:
    """The drivability stage over a design table; adds :data:`COLUMNS`, keeps every row in order."""
    return apply_checks(designs, check_design, COLUMNS, criteria, runner, chunks)


def launch_info(criteria: ScreeningCriteria) -> dict:
    """The launch profile's figures, for the summary."""
    _, pt, profile = _setup(criteria.model_dump_json())
    return {
        "vehicle_mass_kg": round(pt.mass_kg, 1),
        "samples": int(len(profile.time_s)),
        "reached_final_speed": bool(profile.reached_final_speed),
        "time_to_final_speed_s": round(profile.time_to_final_speed_s, 2),
        "final_speed_mph": round(float(profile.speed_mps[-1]) / MPS_PER_MPH, 2),
    }
