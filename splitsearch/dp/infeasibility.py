"""Why a DDP run cannot follow its cycle, honestly: the first step no input sequence gets past
(:mod:`splitsearch.dp.reachability`) and whether that is physics or a grid or path effect
(:mod:`splitsearch.dp.capability`; a path effect that is physics over a window of steps:
:mod:`splitsearch.dp.window`), as one structured record (the ``infeasibility`` of a DDP summary)
and its one-line rendering (:func:`describe`)."""

from __future__ import annotations

import math
import time

from splitsearch.dp.capability import SearchResolution, capability_at
from splitsearch.dp.diagnosis import diagnose_step
from splitsearch.dp.problem import DPProblem
from splitsearch.dp.reachability import reachability_pass
from splitsearch.dp.window import window_proof

MAX_STATES_LISTED = 12


def explain(problem: DPProblem, backward, trajectory, soc0: float, resolution: SearchResolution | None = None) -> dict:
    """The ``infeasibility`` record of an infeasible DDP run (``trajectory``: its main forward pass).

    ``step`` is the first step whose reachable states have no feasible transition when there is one
    (``cause`` "no input sequence gets past this step"); when every step can be passed by some input
    sequence, the step the backward pass or the trajectory stopped at. ``verdict`` is "physical"
    (the fine search's maximum is below the demand) or "grid or path effect" (never reported as
    physics), with ``demand_kw``/``demand_nm``, ``max_kw``/``max_nm`` and ``binding_constraint``.
    A path effect that the viability sweep of :func:`splitsearch.dp.window.window_proof` shows no
    sequence can get through is "physical" over that window (``window``: its steps, the per-mode
    reasons at its start; ``demand``/``max`` stay those of the blocked step, whose maximum needs a
    state no sequence reaches).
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
    if reach.blocked_step is not None and not cap.physical and cap.effect == "path":  # the DP's reachable states cannot pass: is that physics?
        proof = window_proof(problem, step, resolution)
        if proof is not None:
            record.update(_window_record(problem, proof, cap, resolution))
        record["explain_s"] = round(time.perf_counter() - start, 2)
    return record


def _window_record(problem: DPProblem, proof, cap, resolution) -> dict:
    """The fields of a path effect shown physical over ``proof``'s window: per mode why no state at
    its start leads through (the single-step search at the start: a mode that cannot drive it)."""
    k0 = proof.start_step
    first = capability_at(problem, k0, None, resolution)
    reasons = []
    for m, t_max in first.max_torque_nm_by_mode.items():
        if not t_max >= first.demand_torque_nm:
            most = f"max {t_max:.0f} N·m" if math.isfinite(t_max) else "no operating point within the limits"
            reasons.append(f"mode {m} cannot drive step {k0} ({first.demand_torque_nm:.0f} N·m demanded, {most})")
        elif proof.viable_from.get(m) is None:
            reasons.append(f"no state in mode {m} at any step {k0 + 1}-{proof.end_step} leads past step {proof.end_step}")
        else:
            reasons.append(f"mode {m} drives step {k0} only into states that lead nowhere (its states lead through from step {proof.viable_from[m]})")
    window = proof.to_dict() | {"reasons": reasons, "start_demand_nm": first.demand_torque_nm, "start_max_nm_by_mode": first.max_torque_nm_by_mode}
    return {
        "verdict": "physical", "effect": "path",
        "binding_constraint": f"no sequence through steps {k0}-{proof.end_step} ({'; '.join(reasons)})",
        "explanation": f"{proof.text()}; at step {proof.end_step} only such unreachable states could deliver the demand ({cap.explanation})",
        "window": window,
    }


def describe(d: dict) -> str:
    """One line for the CLI, the ddp table's ``reason`` and the sweep's: step, time, speeds, verdict,
    demand vs max and the binding limit."""
    where = f"{d['cause']} at step {d['step']} (t = {d['time_s']:g} s, {d['speed_mps'][0]:.2f} -> {d['speed_mps'][1]:.2f} m/s)"
    if "verdict" not in d:  # a record written before this module
        return f"{where}; binding: {d.get('binding_constraint')}"
    max_nm = d.get("max_nm")
    max_text = f"{d['max_kw']:.1f} kW ({max_nm:.0f} N·m)" if max_nm is not None and math.isfinite(max_nm) else "nothing (no operating point within the limits)"
    if d["verdict"] == "physical" and d.get("window"):
        w = d["window"]
        return (f"{where}; physical over steps {w['start_step']}-{w['end_step']}: {d['binding_constraint']}; at step {d['step']} the "
                f"wheel demand of {d['demand_kw']:.1f} kW ({d['demand_nm']:.0f} N·m) is met (max {max_text}) only from states no sequence reaches")
    verdict = "physical" if d["verdict"] == "physical" else f"not physical ({d['effect']} effect)"
    cap = d.get("capability") or {}
    several = len(cap.get("max_torque_nm_by_mode", {})) > 1
    notes = "".join(f"; mode {m} has no operating point: {note}" for m, note in cap.get("mode_notes", {}).items()) if several else ""
    tail = f"binding: {d['binding_constraint']}" if d["verdict"] == "physical" else d.get("explanation", "")
    return f"{where}; {verdict}: wheel demand {d['demand_kw']:.1f} kW ({d['demand_nm']:.0f} N·m at the output shaft) vs max {max_text}; {tail}{notes}"
