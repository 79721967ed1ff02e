"""The compiled on -> on landing rows (splitsearch.dp.landing) against the step model's numpy path,
their reference: every transition of a step, bit for bit, for the HMMWV two-modes and the Prius,
on steps that accelerate, cruise, stand still and brake (where MG2's regeneration limit and the
extra braking of StepModel._more_brake act), with and without the torques and mid-step speeds."""

import numpy as np
import pytest

from splitsearch.dp import DPProblem, Grids
from splitsearch.dp.transitions import all_transitions
from splitsearch.powertrain import cycles
from splitsearch.powertrain.sizing import with_mg_ratings
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

FIELDS = ("src", "throttle_idx", "mg1_idx", "kind", "dest_speed", "fuel_g", "battery_power_w", "dest_mode")


def _problem(repo_root, vehicle, design, mode2, mg_kw, end_s):
    config = load_vehicle_config(repo_root / "configs" / vehicle)
    if mg_kw:
        config = with_mg_ratings(config, mg_kw, mg_kw)
    pt = build_powertrain(config, design or config.design.code, mode2)
    return DPProblem.build(pt, cycles.load("FTP75").truncated(end_s), Grids.from_config(config.ddp))


@pytest.mark.parametrize("vehicle, design, mode2, mg_kw", [
    ("hmmwv.toml", "C0 0C S0 RS", "C0 0C SR RS", 60),
    ("hmmwv.toml", "R0 CC S0 0S", "R0 CC SR 0S", 30),
    ("prius_ths.toml", None, None, None),
])
def test_compiled_landing_rows_equal_the_step_models(repo_root, vehicle, design, mode2, mg_kw):
    problem = _problem(repo_root, vehicle, design, mode2, mg_kw, 200)
    a = np.diff(problem.speeds_mps)
    picks = {"accelerating": np.flatnonzero(a > 0.5), "braking": np.flatnonzero(a < -0.5), "hard braking": np.flatnonzero(a < -1.2),
             "standing": np.flatnonzero((problem.speeds_mps[:-1] == 0) & (a == 0)), "cruising": np.flatnonzero((np.abs(a) < 0.1) & (problem.speeds_mps[:-1] > 5))}
    steps = sorted({int(v[len(v) // 2]) for v in picks.values() if len(v)} | {int(v[0]) for v in picks.values() if len(v)})
    assert len(steps) >= 6
    braked = 0
    for k in steps:
        for detail in (False, True):
            fast = all_transitions(problem, k, detail=detail, compiled=True)
            slow = all_transitions(problem, k, detail=detail, compiled=False)
            for name in FIELDS:
                x, y = getattr(fast, name), getattr(slow, name)
                assert x.dtype == y.dtype and np.array_equal(x, y), (k, name, detail)
            assert fast.detail.keys() == slow.detail.keys()
            for name in fast.detail:
                assert np.array_equal(fast.detail[name], slow.detail[name]), (k, name)
            if detail:
                braked += int((fast.detail["t_brake"] < 0).sum())
    assert braked > 0  # the brake rule was exercised
