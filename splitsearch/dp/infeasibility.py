"""Why a DDP run cannot follow its cycle, honestly: the first step no input sequence gets past
(:mod:`splitsearch.dp.reachability`) and whether that is physics or a grid or path effect
(:mod:`splitsearch.dp.capability`), as one structured record (the ``infeasibility`` of a DDP
summary) and its one-line rendering (:func:`describe`)."""

from __future__ import annotations

import math
import time

from splitsearch.dp.capability import SearchResolution, capability_at
from splitsearch.dp.diagnosis import diagnose_step
from splitsearch.dp.problem import DPProblem
from splitsearch.dp.reachability import reachability_pass

MAX_STATES_LISTED = 12


def explain(problem: DPProblem, backward, trajectory, soc0: float, resolution: SearchResolution | None = None) -> dict:
    """The ``infeasibility`` record of an infeasible DDP run (``trajectory``: its main forward pass).

    ``step`` is the first step whose reachable states have no feasible transition when there is one
    (``cause`` "no input sequence gets past this step"); when every step can be passed by some input
    sequence, the step the backward pass or the trajectory stopped at. ``verdict`` is "physical"
    (the fine search's maximum is below the demand) or "grid or path effect" (never reported as
    physics), with ``demand_kw``/``demand_nm``, ``max_kw``/``max_nm`` and ``binding_constraint``.
    """
    start = time.perf_counter()
    reach = reachability_pass(problem, soc0)
    if reach.blocked_step is not None:
        step = reach.blocked_step
        cause = "no input sequence gets past this step (forward reachability)"
    else:
        step = backward.blocked_step if backward.blocked_step is not None else trajectory.infeasible_step
        step = 0 if step is None else int(step)
        cause = ("every step can be passed by some input sequence, but no path finishes the cycle from the trace's state "
                 f"(the DP stopped at step {step}: {backward.blocked_cause or 'no path from the state reached'})")
    record = diagnose_step(problem, step, soc0)  # the per-constraint counts on the DP's own grid, kept beside the proof
    cap = capability_at(problem, step, reach, resolution)
    record.update({
        "cause": cause,
        "verdict": cap.verdict,
        "effect": cap.effect,
        "demand_kw": cap.demand_power_kw, "demand_nm": cap.demand_torque_nm,
        "max_kw": cap.max_power_kw, "max_nm": cap.max_torque_nm,
        "binding_constraint": ", ".join(cap.binding) if cap.physical else f"{cap.effect} effect (not physics)",
        "explanation": cap.explanation,
        "capability": cap.to_dict(),
        "reachability": {
            "first_blocked_step": reach.blocked_step,
            "backward_blocked_step": backward.blocked_step,
            "trajectory_stopped_at": trajectory.infeasible_step,
            "transitions_from_reachable": reach.transitions_from_reachable,
            "reachable_states": reach.states(problem, step)[:MAX_STATES_LISTED] if step < len(reach.soc_lo) else [],
            "n_reachable_states": int(reach.reachable(step).sum()) if step < len(reach.soc_lo) else 0,
            "soc_representation": "interval per (mode, engine state), over-approximated",
        },
        "explain_s": round(time.perf_counter() - start, 2),
    })
    return record


def describe(d: dict) -> str:
    """One line for the CLI, the ddp table's ``reason`` and the sweep's: step, time, speeds, verdict,
    demand vs max and the binding limit."""
    where = f"{d['cause']} at step {d['step']} (t = {d['time_s']:g} s, {d['speed_mps'][0]:.2f} -> {d['speed_mps'][1]:.2f} m/s)"
    if "verdict" not in d:  # a record written before this module
        return f"{where}; binding: {d.get('binding_constraint')}"
    max_nm = d.get("max_nm")
    max_text = f"{d['max_kw']:.1f} kW ({max_nm:.0f} N·m)" if max_nm is not None and math.isfinite(max_nm) else "nothing (no operating point within the limits)"
    verdict = "physical" if d["verdict"] == "physical" else f"not physical ({d['effect']} effect)"
    cap = d.get("capability") or {}
    several = len(cap.get("max_torque_nm_by_mode", {})) > 1
    notes = "".join(f"; mode {m} has no operating point: {note}" for m, note in cap.get("mode_notes", {}).items()) if several else ""
    tail = f"binding: {d['binding_constraint']}" if d["verdict"] == "physical" else d.get("explanation", "")
    return f"{where}; {verdict}: wheel demand {d['demand_kw']:.1f} kW ({d['demand_nm']:.0f} N·m at the output shaft) vs max {max_text}; {tail}{notes}"
