"""One SOC correction for every charge-sustaining method (and the same form as the simulation's,
:func:`splitsearch.sim.audit`): the battery's chemical energy used over the run is charged to the
fuel at the run's mean engine efficiency times its generating-path efficiency.

    fuel_corrected = fuel + E_chem / (η_engine · η_gen · LHV),   E_chem = (SOC_0 − SOC_N) · Q · V_oc(SOC_mid)

E_chem > 0 (the battery was drawn down) adds fuel; E_chem < 0 (it ended above its start) removes
fuel, so a run that ends above its start SOC never gets a lower corrected figure than its raw one.
The thesis's interpolation to zero SOC change (Figs. 5.3-5.4) is kept beside it as
``interpolated_mpg``; unlike this correction it depends on the other traces and can fall on either
side of the raw figure.
"""

from __future__ import annotations

import numpy as np

DEFAULT_GEN_EFFICIENCY = 0.85  # when no MG generated (as in the simulation's audit)


def soc_corrected_fuel_g(powertrain, trace, dt_s: float) -> tuple[float, dict]:
    """(corrected fuel in g, the figures used) for one DP trajectory (``trace``: a forward pass)."""
    pt, f = powertrain, trace.frame
    lhv = pt.engine.fuel_lhv_j_per_g
    fuel_j = trace.fuel_g * lhv
    if len(f):
        shaft_j = float(np.clip(f["engine_torque_nm"] * f["engine_speed_mid_radps"], 0.0, None).sum() * dt_s)
        mech_in = elec_out = 0.0
        for mg, t, w in ((pt.mg1, f["mg1_torque_nm"], f["mg1_speed_mid_radps"]), (pt.mg2, f["mg2_torque_nm"], f["mg2_speed_mid_radps"])):
            t, w = np.asarray(t, dtype=float), np.asarray(w, dtype=float)
            generating = t * w < 0
            mech_in += float(-(t * w)[generating].sum() * dt_s)
            elec_out += float(-mg.electrical_power(w[generating], t[generating]).sum() * dt_s) if generating.any() else 0.0
    else:
        shaft_j = mech_in = elec_out = 0.0
    eta_engine = shaft_j / fuel_j if fuel_j > 0 and shaft_j > 0 else _peak_efficiency(pt.engine)
    eta_gen = elec_out / mech_in if mech_in > 0 and elec_out > 0 else DEFAULT_GEN_EFFICIENCY
    battery = pt.battery
    chem_j = (trace.soc_start - trace.soc_end) * battery.capacity_c * float(battery.voc(0.5 * (trace.soc_start + trace.soc_end)))
    corrected = max(trace.fuel_g + chem_j / (eta_engine * eta_gen * lhv), 0.0)
    return corrected, {"battery_chemical_mj": chem_j / 1e6, "eta_engine": eta_engine, "eta_gen": eta_gen}


def describe(figures: dict) -> str:
    return (f"battery chemical energy {figures['battery_chemical_mj']:+.3f} MJ charged to fuel at mean engine efficiency "
            f"{figures['eta_engine']:.3f} x generating-path efficiency {figures['eta_gen']:.3f} (every charge mode)")


def _peak_efficiency(engine) -> float:
    """The best efficiency on the engine's optimal operating line (a run that burned no fuel)."""
    line = engine.optimal_line()
    return float(np.max(line.power_w / np.maximum(line.fuel_rate_gps * engine.fuel_lhv_j_per_g, 1e-12)))
