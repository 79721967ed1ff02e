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
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from splitsearch.units import MPS_PER_MPH, RADPS_PER_RPM
from splitsearch.design.codes import Design
from splitsearch.design.model import ModeMatrices, D_at
from splitsearch.powertrain.step import OutputMotion, StepModel, StepState
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.parallel import Runner
from splitsearch.screen.base import apply_checks
from splitsearch.powertrain.sizing import with_mg_ratings
from splitsearch.screen.criteria import ScreeningCriteria
from splitsearch.screen.sizing import SIZING_COLUMNS, required_rating

START_S = 0.01
TOP_CANDIDATES = 2000  # closest inputs whose battery margin is evaluated when none meets the other limits
CONSTRAINTS = ("engine_accel", "mg1_speed", "mg1_torque", "mg2_speed", "mg2_torque", "battery_power")
COLUMNS = ("passed", "reason", "first_fail_time_s", "binding_constraint", "smallest_margin", "launch_samples", "launch_shift_s")


@dataclass(frozen=True)
class LaunchProfile:
    time_s: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    reached_final_speed: bool
    time_to_final_speed_s: float
    end_speed_mps: float = float("nan")  # the launch's speed where it ends (the last sample can lie a little before it)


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
    return LaunchProfile(samples, speed, acc, reached is not None, float(reached if reached is not None else end), float(vs[-1]))


@functools.lru_cache(maxsize=1024)
def _setup(criteria_json: str):
    criteria = ScreeningCriteria.model_validate_json(criteria_json)
    config = with_mg_ratings(load_vehicle_config(criteria.vehicle_path()), criteria.mg1_power_kw, criteria.mg2_power_kw, criteria.sizing.battery)
    # any design will do to get the components; the kinematics are rebuilt per design
    powertrain = build_powertrain(config, "C0 0C S0 RS", None, criteria.gear_ratios)
    profile = launch_profile(criteria, powertrain)
    return criteria, powertrain, profile


def check_design(code: str, criteria: ScreeningCriteria, mode2: str | None = None) -> dict:
    """Drivability of one design (module docstring); with ``mode2``, the dual-mode launch that may
    shift synchronously to the second mode (:func:`shift_schedule`)."""
    criteria, pt, profile = _setup(criteria.model_dump_json())
    steps = []
    for item in [code] + ([mode2] if mode2 else []):
        design = Design.parse(item)
        ratios = criteria.ratios_for(design.n_pgs)
        D = D_at(design, ratios)
        scale = np.abs(D).max()
        if abs(np.linalg.det(D[:2])) < 1e-9 * scale**2 or abs(np.linalg.det(D[2:])) < 1e-9 * scale**2:
            return _result(False, f"kinematics of {item!r} singular at K = {ratios}", 0.0, "kinematics", -np.inf, 0)
        step = StepModel(pt, ModeMatrices.build(design, pt.inertias, ratios, D))
        if abs(step.M[1, 3]) < 1e-12 * np.abs(step.M).max():
            return _result(False, f"MG2 torque cannot act on the output in {item!r} (M[out, MG2] = 0)", 0.0, "mg2_torque", -np.inf, 0)
        steps.append(step)
    g = _grids(criteria.model_dump_json())
    if mode2 is None:
        verdicts = launch_verdicts(steps[0], profile, g, stop_at_failure=True)
        fail = next((k for k, (m, _) in enumerate(verdicts) if m < 0), None)
        smallest = min(m for m, _ in verdicts)
        if fail is None:
            return _result(True, "", np.nan, "", smallest, len(profile.time_s))
        return _failure(profile, fail, verdicts[fail][1], smallest, "")
    mode1, second = (launch_verdicts(st, profile, g, stop_at_failure=False) for st in steps)
    join = replace(pt, design=Design.parse(code), mode2=Design.parse(mode2)).join_mg
    sync = synchronous_samples(steps[0].mode, join, profile, pt, g["w_e"])
    shift = shift_schedule([m >= 0 for m, _ in mode1], [m >= 0 for m, _ in second], sync)
    used = [mode1[k] if shift is None or k < shift else second[k] for k in range(len(profile.time_s))]
    smallest = min(m for m, _ in used)
    fail = next((k for k, (m, _) in enumerate(used) if m < 0), None)
    row = _result(fail is None, "", np.nan, "", smallest, len(profile.time_s)) if fail is None else None
    if row is None:
        note = " in mode 2 after the shift" if shift is not None and fail >= shift else ""
        if shift is None and not any(sync):
            note = " (no synchronous shift point within the engine-speed grid)"
        row = _failure(profile, fail, used[fail][1], smallest, note)
    row["launch_shift_s"] = float(profile.time_s[shift]) if shift is not None else float("nan")
    return row


def _failure(profile, k, binding, smallest, note) -> dict:
    t, v = float(profile.time_s[k]), float(profile.speed_mps[k])
    return _result(False, f"launch fails at t = {t:g} s ({v / MPS_PER_MPH:.1f} mph){note}: {binding} limit binds for every input",
                   t, binding, smallest, k + 1)


def launch_verdicts(step: StepModel, profile: "LaunchProfile", g: dict, stop_at_failure: bool) -> list[tuple[float, str]]:
    """Per launch sample: the best input's smallest normalised margin (≥ 0: the sample can be
    driven) and, where it is < 0, the limit that binds it; up to the first failing sample when
    ``stop_at_failure``."""
    verdicts = []
    for v, a in zip(profile.speed_mps, profile.accel_mps2):
        margins, state = launch_sample(step, step.output_at(v, a), g)
        cheap = [margins[name] for name in CONSTRAINTS[:-1]]
        cheap_min = np.minimum.reduce(cheap).ravel()
        # the battery margin (MG efficiency maps) on the inputs that meet every other limit,
        # or, when none does, on the closest ones (for the report)
        ok = np.flatnonzero(cheap_min >= 0)
        pool = ok if ok.size else np.argsort(-cheap_min)[:TOP_CANDIDATES]
        e_i, _, g_i = np.unravel_index(pool, state.mg2_torque_nm.shape)
        picked = StepState(step, state.output, 0.0, 0.0, state.mg1_start_radps[e_i, 0, 0], state.mg1_end_radps[e_i, 0, 0],
                           state.mg2_start_radps[e_i, 0, 0], state.mg2_end_radps[e_i, 0, 0], 0.0,
                           g["t1"][g_i], state.mg2_torque_nm.ravel()[pool], 0.0)
        battery = step.battery_margin(picked.battery_power_w(), (g["p_lo"], g["p_hi"]), g["p_scale"])
        total = np.minimum(cheap_min[pool], battery)
        best = int(np.argmax(total))
        margin = float(total[best])
        binding = ""
        if margin < 0:
            values = [float(m.ravel()[pool[best]]) for m in cheap] + [float(battery[best])]
            binding = CONSTRAINTS[int(np.argmin(values))]
        verdicts.append((margin, binding))
        if margin < 0 and stop_at_failure:
            break
    return verdicts


def synchronous_samples(mode1: ModeMatrices, join_mg: int, profile: "LaunchProfile", pt, engine_speeds_radps) -> list[bool]:
    """Per launch sample: whether a synchronous shift is possible there — the engine speed that puts
    the joining MG at rest in mode 1 (Eq. 4.8, section 4.3) lies within the engine-speed grid."""
    n_e, n_out = mode1.N[join_mg]
    w_out = np.asarray(pt.output_speed_radps(profile.speed_mps), dtype=float)
    if abs(n_e) < 1e-12:
        return [False] * len(w_out)  # the joining MG's speed does not depend on the engine
    w_sync = -n_out * w_out / n_e
    return list((w_sync >= engine_speeds_radps[0]) & (w_sync <= engine_speeds_radps[-1]))


def shift_schedule(mode1_ok: list[bool], mode2_ok: list[bool], sync: list[bool]) -> int | None:
    """The sample at which a dual-mode launch shifts up (None: it stays in mode 1): the launch passes
    where mode 1 drives every sample before the shift, mode 2 every sample from it, and the shift
    sample is synchronous. Mode 1 alone is kept when it drives the whole launch; else the earliest
    such shift, or, when none exists, the latest synchronous sample mode 1 reaches (the report then
    names the first sample that fails after it)."""
    n = len(mode1_ok)
    first_fail1 = next((k for k in range(n) if not mode1_ok[k]), n)
    if first_fail1 == n:
        return None
    last_fail2 = max((k for k in range(n) if not mode2_ok[k]), default=-1)
    for k in range(last_fail2 + 1, first_fail1 + 1):
        if k < n and sync[k]:
            return k
    reachable = [k for k in range(first_fail1 + 1) if k < n and sync[k]]
    return reachable[-1] if reachable else None


def launch_sample(step: StepModel, out: OutputMotion, grids: dict) -> tuple[dict, StepState]:
    """One launch sample on the whole input grid (engine speed E × throttle H × MG1 torque G): the
    MG2 torque and the engine acceleration from the step model with the output acceleration imposed,
    and every margin that needs no efficiency map (Eq. 4.11), each (E, H, G)."""
    w_e = grids["w_e"][:, None, None]
    T_e = grids["T_e"][:, :, None]
    T1 = grids["t1"][None, None, :]
    T2 = step.mg2_torque(out.accel_radps2, T_e, out.torque_nm, T1)
    dw_e = step.engine_accel(T_e, out.torque_nm, T1, T2)
    state = step.evaluate(out, w_e, w_e, T_e, T1, T2)
    m = state.margins()
    shape = T2.shape
    margins = {
        "engine_accel": step.engine_accel_margin(dw_e, grids["acc_lim"]),
        "mg1_speed": np.broadcast_to(m["mg1_speed"], shape),
        "mg1_torque": np.broadcast_to(m["mg1_torque"], shape),
        "mg2_speed": np.broadcast_to(m["mg2_speed"], shape),
        "mg2_torque": m["mg2_torque"],
    }
    return margins, state


@functools.lru_cache(maxsize=1024)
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
        "p_lo": p_lo,
        "p_hi": p_hi,
        "p_scale": max(p_hi, -p_lo, 1.0),
    }


def _result(passed, reason, t, binding, margin, samples) -> dict:
    return {
        "passed": bool(passed),
        "reason": reason,
        "first_fail_time_s": float(t) if not passed else float("nan"),
        "binding_constraint": binding,
        "smallest_margin": float(margin),
        "launch_samples": int(samples),
        "launch_shift_s": float("nan"),
    }


def drivability_stage(designs: pd.DataFrame, criteria: ScreeningCriteria, runner: Runner | None = None, chunks: int = 16) -> pd.DataFrame:
    """The drivability stage over a design table; adds :data:`COLUMNS` (and, with ``[sizing]
    enabled``, :data:`SIZING_COLUMNS`), keeps every row in order. A table with a ``mode2`` column
    (after the mode-shift stage) is launched dual-mode."""
    columns = COLUMNS + (SIZING_COLUMNS if criteria.sizing.enabled else ())
    return apply_checks(designs, check_and_size, columns, criteria, runner, chunks, with_mode2="mode2" in designs.columns)


def check_and_size(code: str, criteria: ScreeningCriteria, mode2: str | None = None) -> dict:
    """The verdict at the configured ratings and, with ``[sizing] enabled``, the required rating."""
    verdict = check_design(code, criteria, mode2)
    if criteria.sizing.enabled:
        verdict.update(required_rating((code, mode2), criteria, _check_pair))
    return verdict


def _check_pair(key: tuple, criteria: ScreeningCriteria) -> dict:
    return check_design(key[0], criteria, key[1])


def launch_info(criteria: ScreeningCriteria) -> dict:
    """The launch profile's figures, for the summary."""
    _, pt, profile = _setup(criteria.model_dump_json())
    return {
        "vehicle_mass_kg": round(pt.mass_kg, 1),
        "samples": int(len(profile.time_s)),
        "reached_final_speed": bool(profile.reached_final_speed),
        "time_to_final_speed_s": round(profile.time_to_final_speed_s, 2),
        "final_speed_mph": round(float(profile.end_speed_mps) / MPS_PER_MPH, 2),  # where the launch ends (>= the target when reached)
        "last_sample_speed_mph": round(float(profile.speed_mps[-1]) / MPS_PER_MPH, 2),
    }
