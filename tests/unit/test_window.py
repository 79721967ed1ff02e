"""The viability sweep of splitsearch.dp.window (issue 11 item 4: a path effect that is physics over a
window of steps) against a forward sweep written the other way round, and against the DP itself."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from splitsearch.dp import DPProblem, Grids
from splitsearch.dp.capability import SearchResolution, engine_pairs, search_locked, search_pairs, speed_lattice
from splitsearch.dp.infeasibility import describe, explain
from splitsearch.dp.reachability import power_bounds, reachability_pass
from splitsearch.dp.window import window_proof, window_resolution
from splitsearch.powertrain import cycles
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

ROOT = Path(__file__).resolve().parents[2]
COARSE = SearchResolution(engine_speed_rpm=25.0, engine_accel_rpm_per_s=250.0, throttle_step=0.05, mg_torque_fraction=0.05)


@pytest.fixture(scope="module")
def gm30():
    """The HMMWV's GM two-mode at the vehicle file's 30 kW MGs, next_speed, engine-off state, FTP75's first 230 s
    (the first step no input sequence of the DP gets past: 217)."""
    config = load_vehicle_config(ROOT / "configs/hmmwv.toml")
    section = config.ddp.model_copy(update={"mg1_control": "next_speed"})
    pt = build_powertrain(config.model_copy(update={"ddp": section}), "C0 0C S0 RS", "C0 0C SR RS")
    return DPProblem.build(pt, cycles.load("FTP75").truncated(230), Grids.from_config(section))


def forward_survives(problem, k0, k1, res):
    """The slow twin: from every state of the lattice at step k0, propagate forward step by step
    through every pair the fine search can drive (then the synchronous shifts), as sets; whether any
    state is left after step k1."""
    res = window_resolution(problem, res)
    lattice = speed_lattice(problem, res)
    g = problem.grids
    p_bounds = tuple(float(v[0]) for v in power_bounds(problem.powertrain.battery, np.array([g.soc[0]]), np.array([g.soc[-1]]),
                                                     (g.soc[0], g.soc[-1])))

    def index(w):
        i = int(np.searchsorted(lattice, w - 1e-6))
        if i < lattice.size and abs(lattice[i] - w) <= 1e-6:
            return {i}
        return {min(max(i - 1, 0), lattice.size - 1), min(i, lattice.size - 1)}

    on = [set(range(lattice.size)) for _ in range(2)]
    off = [True, True]
    for k in range(k0, k1 + 1):
        new_on, new_off = [set(), set()], [False, False]
        for m in range(2):
            for kind, w0, w1 in engine_pairs(problem, res):
                c = search_pairs(problem, m, kind, w0, w1, p_bounds, res, k)
                for a, b, x in zip(w0, w1, c.surplus_nm):
                    if x < 0:
                        continue
                    start_ok = off[m] if kind == "crank" else bool(index(a) & on[m])
                    if start_ok and kind in ("on", "crank"):
                        new_on[m] |= index(b)
                    elif start_ok:
                        new_off[m] = True
            if off[m] and (search_locked(problem, m, p_bounds, res, k).surplus_nm >= 0).any():
                new_off[m] = True
        w_out = problem.powertrain.output_speed_radps(problem.speeds_mps[k + 1])
        tol = problem.shift_tolerance_radps
        shifted_on, shifted_off = [set(s) for s in new_on], list(new_off)
        for m in range(2):
            joined = problem.modes[m].joined_mg_speed
            shifted_on[1 - m] |= {i for i in new_on[m] if abs(joined(problem.join_mg, lattice[i], w_out)) <= tol}
            if new_off[m] and abs(joined(problem.join_mg, 0.0, w_out)) <= tol:
                shifted_off[1 - m] = True
        on, off = shifted_on, shifted_off
        if not (on[0] or on[1] or off[0] or off[1]):
            return False
    return True


def test_window_proof_is_the_boundary_of_a_forward_sweep(gm30):
    """The sweep's window start k0 is exact: from every state at k0 the forward twin dies by the blocked
    step, from every state at k0 + 1 it gets past it. Mode 1 (input split) leads nowhere in the window,
    and mode 2 cannot drive its first step at all."""
    proof = window_proof(gm30, 217, COARSE)
    assert proof is not None and proof.end_step == 217 and 190 <= proof.start_step < 217
    assert not forward_survives(gm30, proof.start_step, 217, COARSE)
    assert forward_survives(gm30, proof.start_step + 1, 217, COARSE)
    assert proof.viable_from["1"] is None and proof.viable_from["2"] == proof.start_step + 1


def test_a_window_the_dp_drives_is_never_proved_physical(gm30):
    """The DP's own paths get past step 200 from the real initial state, and every move of the DP is on
    the sweep's lattice: the sweep must find viable states all the way back, never a proof."""
    reach = reachability_pass(gm30, 0.55)
    assert reach.reachable(201).any()
    assert window_proof(gm30, 200, COARSE, max_steps=30) is None


def test_explain_reports_the_window_as_physics(gm30):
    """The DDP's infeasibility record turns the path effect at step 217 into physics over the window,
    with each mode's reason, and the one-line description says so."""
    record = explain(gm30, SimpleNamespace(blocked_step=None, blocked_cause=None), SimpleNamespace(infeasible_step=None), 0.55, COARSE)
    assert record["step"] == 217 and record["verdict"] == "physical" and record["effect"] == "path"
    w = record["window"]
    assert w["end_step"] == 217 and len(w["reasons"]) == 2
    assert w["start_max_nm_by_mode"]["2"] < w["start_demand_nm"] <= w["start_max_nm_by_mode"]["1"]
    line = describe(record)
    assert f"physical over steps {w['start_step']}-217" in line and "mode 2 cannot drive step" in line
    assert record["max_nm"] >= record["demand_nm"]  # at step 217 itself the demand is deliverable, only not from a reachable state
