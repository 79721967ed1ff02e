"""Supervisory controllers by name (``simulate --controller``): rule-based (Table 2.1), ECMS
(section 6.3) and SDP (section 6.2), with their offline parts (the ECMS map and its equivalence
factor, the SDP policy) built or loaded here."""

from __future__ import annotations

import time
from pathlib import Path

import splitsearch.sim.ecms as ecms
import splitsearch.sim.sdp as sdp
from splitsearch.errors import ConfigError
from splitsearch.sim.controllers import RuleBasedController

CAUSAL = ("rule-based", "ecms", "sdp")


def check_controller_options(name: str, policy=None, equivalence_factor=None, tune_cycle=None) -> None:
    """Reject a controller name or an option that does not belong to it (before any work)."""
    if name not in CAUSAL:
        raise ConfigError(f"--controller {name!r}: allowed: {', '.join(CAUSAL)}")
    if name != "sdp" and policy is not None:
        raise ConfigError(f"--policy {policy}: only for --controller sdp")
    if name != "ecms" and (equivalence_factor is not None or tune_cycle is not None):
        raise ConfigError("--equivalence-factor/--tune-equivalence: only for --controller ecms")
    if equivalence_factor is not None and tune_cycle is not None:
        raise ConfigError("give --equivalence-factor or --tune-equivalence, not both")
    if equivalence_factor is not None and not equivalence_factor > 0:
        raise ConfigError(f"--equivalence-factor {equivalence_factor}: must be > 0")


def make_controller(powertrain, name: str, run_dir: Path | None = None, policy: Path | None = None,
                    equivalence_factor: float | None = None, tune_cycle=None, step_s: float | None = None) -> tuple[object, dict]:
    """A system controller by name, and a record of how it was made (solve times, factor, tuning).

    ``sdp``: the policy from ``policy`` (checked against this powertrain) or solved now and saved
    to ``run_dir/sdp_policy.npz``. ``ecms``: the map at ``equivalence_factor`` (default ``[ecms]``),
    or at the factor tuned on ``tune_cycle`` by bisection.
    """
    check_controller_options(name, policy, equivalence_factor, tune_cycle)
    if name == "rule-based":
        return RuleBasedController(powertrain), {}
    start = time.perf_counter()
    if name == "sdp":
        if policy is not None:
            table, meta = sdp.load_policy(powertrain, policy)
            return sdp.SDPController(powertrain, table, meta["record"]), {"policy_file": str(policy), "loaded": True, **meta["record"]}
        table, record = sdp.solve(powertrain)
        if run_dir is not None:
            table.save(Path(run_dir) / "sdp_policy.npz", sdp.policy_meta(powertrain, record))
            record["policy_file"] = str(Path(run_dir) / "sdp_policy.npz")
        return sdp.SDPController(powertrain, table, record), record
    tables = ecms.build_tables(powertrain)
    record = {"map_s": round(tables.build_s, 3), "fuel_factor_g_per_kwh": tables.fuel_factor_g_per_j * 3.6e6,
              "transmission_efficiency": tables.transmission_efficiency}
    factor = equivalence_factor
    if tune_cycle is not None:
        tuning = ecms.tune_equivalence(powertrain, tune_cycle, step_s, tables)
        factor = tuning.factor
        record["tuning"] = {"cycle": tune_cycle.name, "factor": tuning.factor, "soc_change": tuning.soc_change,
                            "iterations": tuning.iterations, "converged": tuning.converged, "seconds": round(tuning.seconds, 1)}
    controller = ecms.ECMSController(powertrain, factor, tables)
    record["equivalence_factor"] = controller.equivalence_factor
    record["offline_s"] = round(time.perf_counter() - start, 2)
    return controller, record
