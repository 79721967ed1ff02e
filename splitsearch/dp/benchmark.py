"""The DDP fuel benchmark of one design on one cycle (thesis section 5.1), charge-sustained."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from splitsearch.dp.backward import backward_pass
from splitsearch.dp.infeasibility import explain
from splitsearch.dp.forward import DPResult, forward_passes
from splitsearch.dp.problem import DPProblem, Grids
from splitsearch.dp.soc_correction import describe as describe_correction
from splitsearch.dp.soc_correction import soc_corrected_fuel_g
from splitsearch.errors import ConfigError
from splitsearch.plotting import plot_ddp
from splitsearch.units import fuel_economy_mpg

CHARGE_METHODS = ("interpolate", "hard", "penalty")
INTERPOLATION_GAP = 0.05  # the thesis interpolation further than this (relative) from the SOC-corrected figure is reported
TABLE_COLUMNS = ("design", "mode2", "vehicle", "cycle", "mg1_kw", "mg2_kw", "gear_ratios_K", "grid", "engine_off", "charge_sustaining", "feasible",
                 "fuel_g", "fuel_economy_mpg", "soc_start", "soc_end", "soc_corrected_mpg", "solve_s")


@dataclass
class DDPResult:
    """Fuel economy of one design on one cycle by DDP, charge-sustained by the chosen method:
    ``summary`` (figures, diagnosis, audit), the main ``trajectory`` and every forward ``traces``."""

    summary: dict
    trajectory: DPResult
    traces: list
    powertrain: object = field(default=None, repr=False)

    @property
    def feasible(self) -> bool:
        return bool(self.summary["feasible"])

    @property
    def fuel_economy_mpg(self) -> float:
        return float(self.summary["fuel_economy_mpg"])

    def to_pandas(self) -> pd.DataFrame:
        """The main trajectory, one row per step."""
        return self.trajectory.to_pandas()

    def row(self) -> dict:
        """The benchmark table's columns (:data:`TABLE_COLUMNS`)."""
        return {k: self.summary[k] for k in TABLE_COLUMNS}

    def plot(self, folder, prefix: str = "ddp_") -> list[Path]:
        """Fig. 5.2-style panels and the engine points on BSFC (``{prefix}*.png`` in ``folder``)."""
        return plot_ddp(self, self.powertrain, folder, prefix) if len(self.trajectory.frame) else []


DDPBenchmark = DDPResult  # the former name

def solve(powertrain, cycle, grids: Grids, charge: str = "interpolate", soc_target: float = 0.55,
          soc_spread: float = 0.03, n_traces: int = 5, weight: float = 1e6, progress=None, explain_infeasible: bool = True) -> DDPResult:
    """DDP benchmark (section 5.1) with a charge-sustaining method:

    * ``interpolate`` (the thesis's Figs. 5.3-5.4): one backward pass with the terminal penalty of
      Eq. (5.11) towards ``soc_target``, forward traces from several initial SOCs around it, and
      the fuel interpolated (least squares, linear) to zero SOC change;
    * ``hard``: SOC_N within one SOC grid step of SOC_0 = ``soc_target``;
    * ``penalty``: Eq. (5.11) alone, one trace from ``soc_target``.

    Where the main trace cannot follow the cycle, ``summary["infeasibility"]`` says why
    (:func:`splitsearch.dp.infeasibility.explain`: the first step no input sequence gets past and
    whether that is physics); ``explain_infeasible=False`` skips that (a forward reachability pass and
    a fine search at one step) and leaves it None.
    """
    start = time.perf_counter()
    problem = DPProblem.build(powertrain, cycle, grids)
    terminal = "hard" if charge == "hard" else "penalty"
    if charge not in CHARGE_METHODS:
        raise ConfigError(f"charge {charge!r}: allowed: {', '.join(CHARGE_METHODS)}")
    backward = backward_pass(problem, terminal, soc_target, weight, progress)
    socs = [soc_target] if charge != "interpolate" else list(np.linspace(soc_target - soc_spread, soc_target + soc_spread, n_traces))
    traces = forward_passes(problem, backward, socs)  # in step, sharing the transitions of the states they share
    main = min(traces, key=lambda r: abs(r.soc_start - soc_target))
    seconds = time.perf_counter() - start
    diagnosis = explain(problem, backward, main, soc_target) if (explain_infeasible and not main.feasible) else None
    distance_m = float(np.trapezoid(problem.speeds_mps, dx=problem.dt_s))
    density = powertrain.engine.fuel_density_g_per_l

    def mpg(fuel_g):
        return fuel_economy_mpg(distance_m, fuel_g, density)

    feasible = [t for t in traces if t.feasible]
    interpolated, note = float("nan"), ""
    if charge == "interpolate" and len(feasible) >= 2:  # the thesis's figure (Figs. 5.3-5.4), kept beside the correction
        dsoc = np.array([t.soc_end - t.soc_start for t in feasible])
        fuel = np.array([t.fuel_g for t in feasible])
        slope, intercept = np.polyfit(dsoc, fuel, 1)
        interpolated = mpg(float(intercept))
        if not dsoc.min() <= 0.0 <= dsoc.max():
            note = (f"is extrapolated: the traces' SOC changes ({dsoc.min():+.3f} to {dsoc.max():+.3f}) do not include 0; "
                    "the SOC-corrected figure does not depend on the other traces")
    corrected, correction = float("nan"), "infeasible: no correction"
    corrections = [soc_corrected_fuel_g(powertrain, t, problem.dt_s) if t.feasible else (float("nan"), None) for t in traces]
    if main.feasible:
        corrected_fuel, figures = corrections[next(i for i, t in enumerate(traces) if t is main)]
        corrected, correction = mpg(corrected_fuel), describe_correction(figures)
        gap = abs(interpolated - corrected) / corrected if corrected > 0 and np.isfinite(interpolated) else 0.0
        if not note and gap > INTERPOLATION_GAP:  # e.g. a cycle too short for SOC changes of the traces' spread to even out
            note = (f"{interpolated:.2f} mpg is {100 * gap:.0f} % from the SOC-corrected {corrected:.2f} mpg: the fuel is not linear "
                    "in the SOC change over this cycle (too short for the traces' spread?); prefer the SOC-corrected figure")
    summary = {
        "design": powertrain.design.code,
        "mode2": powertrain.mode2.code if powertrain.mode2 else None,
        "vehicle": powertrain.vehicle.name,
        # the machines and ratios as built (the vehicle file's, or the command line's overrides)
        "mg1_kw": round(powertrain.mg1.rated_power_w / 1e3, 3),
        "mg2_kw": round(powertrain.mg2.rated_power_w / 1e3, 3),
        "gear_ratios_K": " ".join(f"{k:g}" for k in powertrain.gear_ratios),
        "powertrain": powertrain.describe(),
        "cycle": cycle.name,
        "grid": (
            f"w_e {len(grids.engine_speed_radps)} x SOC {len(grids.soc)} x throttle {len(grids.throttle)} x "
            f"T_MG1 {len(grids.mg1_torque_nm)}" + (" + engine off" if grids.engine_off else "")
            + (" | engine on: next grid speed (MG1 torque solved)" if grids.mg1_control == "next_speed" else "")
        ),
        "engine_off": grids.engine_off,
        "mg1_control": grids.mg1_control,
        "charge_sustaining": charge,
        "feasible": main.feasible,
        "infeasible_step": None if diagnosis is None else diagnosis["step"],
        "infeasibility": diagnosis,
        "fuel_g": main.fuel_g,
        "fuel_economy_mpg": mpg(main.fuel_g) if main.feasible else float("nan"),
        "soc_start": main.soc_start,
        "soc_end": main.soc_end,
        "soc_corrected_mpg": corrected,
        "soc_correction": correction,
        "interpolated_mpg": interpolated,
        "interpolation_note": note,
        "traces": [{"soc_start": t.soc_start, "soc_end": t.soc_end, "fuel_g": t.fuel_g, "feasible": t.feasible,
                    "fuel_economy_mpg": mpg(t.fuel_g) if t.feasible else float("nan"),
                    "soc_corrected_mpg": mpg(c[0]) if t.feasible else float("nan")} for t, c in zip(traces, corrections)],
        "audit": main.audit,
        "solve_s": round(seconds, 2),
    }
    return DDPResult(summary, main, traces, powertrain)

