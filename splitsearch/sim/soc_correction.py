"""One SOC correction for every controller and the DDP (energy-equivalent correction).

The battery's net chemical energy E_batt (> 0: drawn from it over the run) is charged to the
fuel at what it would cost to make it again in this run: at the run's mean engine efficiency
η_e = engine shaft energy / fuel energy and its mean generating-path efficiency η_gen =
electrical energy out of the MGs when generating / their shaft energy in,

    fuel_corrected = fuel + E_batt / (η_e · η_gen · LHV).

A charged battery (E_batt < 0) is credited the same way. With no engine or no generating in a
run, η_e = 0.3 and η_gen = 0.85 stand in.
"""

from __future__ import annotations

DEFAULT_ENGINE_EFFICIENCY = 0.3
DEFAULT_GENERATING_EFFICIENCY = 0.85


def corrected_fuel_g(fuel_g: float, battery_chemical_j: float, engine_shaft_j: float, fuel_energy_j: float,
                     gen_elec_out_j: float, gen_mech_in_j: float, lhv_j_per_g: float) -> tuple[float, float, float]:
    """(corrected fuel in g, η_e, η_gen) by the module's rule."""
    eta_engine = engine_shaft_j / fuel_energy_j if fuel_energy_j > 0 else DEFAULT_ENGINE_EFFICIENCY
    eta_gen = gen_elec_out_j / gen_mech_in_j if gen_mech_in_j > 0 else DEFAULT_GENERATING_EFFICIENCY
    return fuel_g + battery_chemical_j / (eta_engine * eta_gen * lhv_j_per_g), eta_engine, eta_gen


def describe(battery_chemical_j: float, eta_engine: float, eta_gen: float) -> str:
    return (f"battery chemical energy {battery_chemical_j / 1e6:+.3f} MJ charged to fuel at mean engine "
            f"efficiency {eta_engine:.3f} x generating-path efficiency {eta_gen:.3f}")
