"""The energy audit and the summary of a simulation run (fuel economy, SOC correction, cycle following, limits)."""

from __future__ import annotations

import numpy as np
import pandas as pd

import splitsearch.sim.soc_correction as soc_correction
from splitsearch.powertrain.cycles import Cycle
from splitsearch.powertrain.vehicle import Powertrain
from splitsearch.units import MPS_PER_MPH, RPM_PER_RADPS, fuel_economy_mpg

AUDIT_TOLERANCE = 1e-3  # energy imbalance / energy throughput
LIMIT_FLAGS = (
    "mg1_torque",
    "mg2_torque",
    "battery_power",
    "engine_torque",
    "mg1_speed",
    "mg2_speed",
    "engine_speed",
    "brake_force",
)
ENERGY_TERMS = ("fuel_j", "engine_shaft_j", "mg1_shaft_j", "mg2_shaft_j", "mg1_elec_j", "mg2_elec_j", "road_j", "brake_j",
                "battery_chem_j", "battery_loss_j", "accessory_j", "clutch_j", "shift_j", "gen_elec_out_j", "gen_mech_in_j")


def energy_audit(e: dict, kinetic_change_j: float) -> dict:
    """Energy balance of a run: sources (engine shaft, battery chemistry) against sinks (road,
    brakes, MG and battery losses, accessories, kinetic energy change, clutch and shift impulses).

    imbalance = engine shaft + battery chemical − road − brakes − MG losses − battery loss −
    accessories − ΔKE − shift loss + clutch work; tolerance = 1e-3 of the energy throughput.
    """
    mg_loss = (e["mg1_elec_j"] - e["mg1_shaft_j"]) + (e["mg2_elec_j"] - e["mg2_shaft_j"])
    sources = e["engine_shaft_j"] + e["battery_chem_j"] + e["clutch_j"]
    sinks = e["road_j"] + e["brake_j"] + mg_loss + e["battery_loss_j"] + e["accessory_j"] + kinetic_change_j + e["shift_j"]
    throughput = abs(e["engine_shaft_j"]) + abs(e["battery_chem_j"]) + e["road_j"] + abs(e["brake_j"]) + 1.0
    imbalance = sources - sinks
    return {
        "fuel_energy_mj": e["fuel_j"] / 1e6,
        "engine_shaft_mj": e["engine_shaft_j"] / 1e6,
        "engine_loss_mj": (e["fuel_j"] - e["engine_shaft_j"]) / 1e6,
        "battery_chemical_out_mj": e["battery_chem_j"] / 1e6,
        "battery_loss_mj": e["battery_loss_j"] / 1e6,
        "mg_loss_mj": mg_loss / 1e6,
        "road_mj": e["road_j"] / 1e6,
        "brake_mj": e["brake_j"] / 1e6,
        "accessory_mj": e["accessory_j"] / 1e6,
        "kinetic_change_mj": kinetic_change_j / 1e6,
        "shift_loss_mj": e["shift_j"] / 1e6,
        "one_way_clutch_mj": e["clutch_j"] / 1e6,
        "imbalance_mj": imbalance / 1e6,
        "imbalance_relative": imbalance / throughput,
        "tolerance_relative": AUDIT_TOLERANCE,
        "balanced": bool(abs(imbalance / throughput) <= AUDIT_TOLERANCE),
    }


def below_map(pt: Powertrain, frame: pd.DataFrame, dt: float) -> dict:
    """How long the engine is fuelled below its map's lowest speed (cranking, and the engine-speed
    loop settling from below on an idle command): seconds, first time and the map's speed; {}
    where never. Not a limit of Eq. (5.12) the simulation enforces, so it does not make a run infeasible."""
    w_min = pt.engine.min_speed_radps
    hit = (frame["fuel_rate_gps"].to_numpy() > 0) & (frame["engine_speed_radps"].to_numpy() < w_min * (1 - 1e-3))
    if not hit.any():
        return {}
    return {"seconds": float(hit.sum() * dt), "first_time_s": float(frame["time_s"].to_numpy()[int(np.argmax(hit))]),
            "map_min_rpm": w_min * RPM_PER_RADPS}


def summarize(pt: Powertrain, cycle: Cycle, frame: pd.DataFrame, e: dict, fuel_g: float, audit: dict, dt: float, shifts: int) -> dict:
    """Fuel economy (raw and SOC-corrected), cycle following, limits reached."""
    distance_m = float(np.trapezoid(frame["speed_mps"], frame["time_s"]))
    liters = fuel_g / pt.engine.fuel_density_g_per_l
    mpg = fuel_economy_mpg(distance_m, fuel_g, pt.engine.fuel_density_g_per_l)
    # SOC correction: the one rule of splitsearch.sim.soc_correction (energy-equivalent)
    fuel_corr_g, eta_engine, eta_gen = soc_correction.corrected_fuel_g(
        fuel_g, e["battery_chem_j"], e["engine_shaft_j"], e["fuel_j"], e["gen_elec_out_j"], e["gen_mech_in_j"], pt.engine.fuel_lhv_j_per_g)
    mpg_corr = fuel_economy_mpg(distance_m, fuel_corr_g, pt.engine.fuel_density_g_per_l)
    # speed error at each whole second of the cycle
    seconds = frame["time_s"].to_numpy()
    on_second = np.isclose(seconds, np.round(seconds), atol=dt / 4)
    err_mph = (frame["speed_mps"] - frame["speed_ref_mps"]).to_numpy() / MPS_PER_MPH
    err_s = np.abs(err_mph[on_second])
    worst = int(np.argmax(np.abs(err_mph) * on_second))
    limits = {name: int(frame[f"limit_{name}"].sum()) for name in LIMIT_FLAGS}
    over = np.abs(err_mph) > 2.0
    over_limits = {}
    if over.any():
        for name in LIMIT_FLAGS:
            n = int((frame[f"limit_{name}"].to_numpy() & over).sum())
            if n:
                over_limits[name] = n
    follows = bool((err_s <= 2.0).all())
    exceeded = {}
    for name in ("mg1_speed", "mg2_speed", "engine_speed"):
        hit = frame[f"limit_{name}"].to_numpy()
        if hit.any():
            exceeded[name] = {"seconds": float(hit.sum() * dt), "first_time_s": float(seconds[int(np.argmax(hit))])}
    parts = []
    if follows:
        parts.append(f"follows {cycle.name} within 2 mph at every second (max {err_s.max():.2f} mph)")
    else:
        binding = ", ".join(f"{k} ({v} steps)" for k, v in sorted(over_limits.items(), key=lambda kv: -kv[1])) or "none flagged"
        parts.append(
            f"off {cycle.name} by more than 2 mph for {int((err_s > 2.0).sum())} s, worst {err_s.max():.2f} mph at "
            f"t = {seconds[worst]:.0f} s; limits active then: {binding}"
        )
    for name, info in exceeded.items():
        parts.append(f"{name.replace('_', ' ')} limit exceeded for {info['seconds']:.1f} s from t = {info['first_time_s']:.1f} s")
    below = below_map(pt, frame, dt)
    if below:
        parts.append(f"engine fuelled below its map's {below['map_min_rpm']:.0f} rpm for {below['seconds']:.1f} s from t = "
                     f"{below['first_time_s']:.1f} s (cranking, and the speed loop settling from below on an idle command; "
                     "torque and fuel are read at the map's lowest speed there)")
    return {
        "verdict": "; ".join(parts),
        "feasible": follows and not exceeded,
        "limits_exceeded": exceeded,
        "engine_below_map": below,
        "cycle": cycle.name,
        "vehicle": pt.vehicle.name,
        "design": pt.design.code,
        "mode2": pt.mode2.code if pt.mode2 else None,
        "step_s": dt,
        "distance_km": distance_m / 1000.0,
        "fuel_g": fuel_g,
        "fuel_l_per_100km": liters / (distance_m / 1e5) if distance_m > 0 else float("nan"),
        "fuel_economy_mpg": mpg,
        "soc_start": float(frame["soc"].iloc[0]),
        "soc_end": float(frame["soc"].iloc[-1]),
        "soc_corrected_fuel_g": fuel_corr_g,
        "soc_corrected_mpg": mpg_corr,
        "soc_correction": soc_correction.describe(e["battery_chem_j"], eta_engine, eta_gen),
        "max_speed_error_mph": float(err_s.max()),
        "max_speed_error_time_s": float(seconds[worst]),
        "follows_cycle_within_2mph": follows,
        "seconds_off_by_more_than_2mph": int((err_s > 2.0).sum()),
        "limits_when_off_cycle": over_limits,
        "limit_steps": limits,
        "engine_on_fraction": float(frame["engine_on"].mean()),
        "mode_shifts": shifts,
        "energy_audit_balanced": bool(audit["balanced"]),
        "energy_imbalance_relative": audit["imbalance_relative"],
        "energy_tolerance_relative": audit["tolerance_relative"],
    }
