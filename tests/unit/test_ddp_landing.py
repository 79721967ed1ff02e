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


@pytest.mark.parametrize("vehicle, design, mode2, mg_kw, update", [
    ("hmmwv.toml", "C0 0C S0 RS", "C0 0C SR RS", 60, {}),  # two modes, synchronous shift copies
    ("hmmwv.toml", "C0 0C S0 RS", "C0 0C SR RS", 30, {"mode_rule": "thesis"}),  # the rule's next mode, no copies
    ("hmmwv.toml", "R0 CC S0 0S", "R0 CC SR 0S", 60, {"engine_off": False}),  # no engine-off rows
    ("prius_ths.toml", None, None, None, {}),  # one mode
])
def test_backward_transitions_equal_all_transitions_and_kernel_inputs(repo_root, vehicle, design, mode2, mg_kw, update):
    """The backward pass's compiled assembly of a step (dp.transitions.backward_transitions) against
    the numpy assembly it replaces there: every row, field and kernel input, in order, bit for bit."""
    from splitsearch.dp.backward import kernel_inputs
    from splitsearch.dp.transitions import backward_transitions

    config = load_vehicle_config(repo_root / "configs" / vehicle)
    if mg_kw:
        config = with_mg_ratings(config, mg_kw, mg_kw)
    config = config.model_copy(update={"ddp": config.ddp.model_copy(update=update)})
    pt = build_powertrain(config, design or config.design.code, mode2)
    problem = DPProblem.build(pt, cycles.load("FTP75").truncated(200), Grids.from_config(config.ddp))
    shifted = 0
    for k in range(0, problem.n_steps, 9):
        slow = all_transitions(problem, k, detail=False)
        fast, inputs = backward_transitions(problem, k)
        for name in FIELDS:
            x, y = getattr(fast, name), getattr(slow, name)
            assert x.dtype == y.dtype and np.array_equal(x, y), (k, name)
        for x, y in zip(inputs, kernel_inputs(problem, slow)):
            assert x.dtype == y.dtype and np.array_equal(x, y), k
        shifted += int((slow.dest_mode != slow.src // problem.grids.n_states).sum())
    if mode2 and not update:
        assert shifted > 0  # shift copies were made


def test_compiled_landing_from_one_grid_speed_equals_the_step_models(repo_root):
    """A forward trace asks for the transitions from its own engine speed, a grid speed under the
    default control: the compiled rows from that source alone (dp.landing with ``sources``) must be
    the step model's, bit for bit, torques, mid-step speeds and fuel included."""
    from splitsearch.dp.transitions import stage_transitions

    problem = _problem(repo_root, "hmmwv.toml", "C0 0C S0 RS", "C0 0C SR RS", 60, 200)
    w = problem.grids.engine_speed_radps
    compared, kinds = 0, {}
    G = len(problem.grids.mg1_torque_nm)
    for k in (5, 24, 40, 60, 120, 150):
        for i in (0, 7, 20, len(w) - 1, None):  # None: the engine off (the rows from the off state, the compiled dp.engine_off)
            for mode in (0, 1):
                sources, from_off = ([w[i]], False) if i is not None else ([], True)
                fast = stage_transitions(problem, k, source_speeds=sources, from_off=from_off, mode=mode, compiled=True)
                slow = stage_transitions(problem, k, source_speeds=sources, from_off=from_off, mode=mode, compiled=False)
                for name in FIELDS[:-1]:
                    x, y = getattr(fast, name), getattr(slow, name)
                    assert x.dtype == y.dtype and np.array_equal(x, y), (k, i, mode, name)
                assert fast.detail.keys() == slow.detail.keys() and fast.dest_mode is None and slow.dest_mode is None
                for name in slow.detail:
                    assert np.array_equal(fast.detail[name], slow.detail[name]), (k, i, mode, name)
                compared += fast.src.size
                for kind, m in zip(fast.kind, fast.mg1_idx):
                    key = (int(kind), int(m) // G)  # MG1 index G + i: MG2's torque on the grid; 2G: the brake alone
                    kinds[key] = kinds.get(key, 0) + 1
    assert compared > 1000
    assert {(1, 0), (1, 1), (1, 2), (2, 0), (3, 0), (3, 1)} <= set(kinds), kinds  # every engine-off batch was compared


def _check_batch_by_batch(batches, dt, detail):
    """The reference of ``_Batches.check``: each batch evaluated by the step model on its own."""
    from splitsearch.dp.transitions import limits_ok

    parts = []
    for src, thr, mg1i, kind, w_e0, w_e1, t_e, t1, t2, t_brake, fuel_on, fuel, power in batches.parts:
        arrays = [np.broadcast_to(x, np.shape(src)) for x in (src, thr, mg1i, w_e0, w_e1, t_e, t1, t2, t_brake)]
        s = None
        if fuel is None:
            s = batches.step.evaluate(batches.out, *arrays[3:])
            rows = np.flatnonzero(limits_ok(s))
            arrays, s = [x[rows] for x in arrays], s.subset(rows)
            fuel = s.fuel_rate_gps() if fuel_on else np.zeros(rows.size)
        if s is None and (power is None or detail):
            s = batches.step.evaluate(batches.out, *arrays[3:])
        n = arrays[0].size
        part = [arrays[0], arrays[1], arrays[2], np.full(n, kind), arrays[4], np.where(fuel_on, fuel, 0.0),
                s.battery_power_w() if power is None else power]
        if detail:
            part += [np.broadcast_to(x, (n,)) for x in (s.engine_torque_nm, s.mg1_torque_nm, s.mg2_torque_nm, s.brake_torque_nm,
                                                          s.engine_mid_radps, s.mg1_mid_radps, s.mg2_mid_radps)]
        parts.append(part)
    return [np.concatenate(c) for c in zip(*parts)]


@pytest.mark.parametrize("vehicle, design, mode2, mg_kw, control", [
    ("hmmwv.toml", "C0 0C S0 RS", "C0 0C SR RS", 60, "next_speed"),
    ("hmmwv.toml", "R0 CC S0 0S", "R0 CC SR 0S", 30, "torque_grid"),
    ("prius_ths.toml", None, None, None, "next_speed"),
])
def test_batches_checked_together_equal_batch_by_batch(repo_root, vehicle, design, mode2, mg_kw, control, monkeypatch):
    """``_Batches.check`` evaluates all its batches as one array; the values and the row order are
    those of one evaluation per batch, bit for bit (landing rows from the numpy path, engine-off,
    cranking, stopping and braking rows, with and without the torques)."""
    from splitsearch.dp import transitions

    problem = _problem(repo_root, vehicle, design, mode2, mg_kw, 200)
    problem = DPProblem(problem.powertrain, problem.speeds_mps, problem.dt_s,
                        Grids(**{**problem.grids.__dict__, "mg1_control": control}), problem.modes)
    checked = []
    real = transitions._Batches.check

    def both(self, dt, detail=True):
        got = real(self, dt, detail)
        ref = _check_batch_by_batch(self, dt, detail)
        names = ("src", "throttle_idx", "mg1_idx", "kind", "dest_speed", "fuel_g", "battery_power_w")
        for i, name in enumerate(names):
            want = ref[i] * dt if name == "fuel_g" else ref[i]
            assert np.array_equal(getattr(got, name), want), name
        for i, name in enumerate(("t_e", "t1", "t2", "t_brake", "w_e_mid", "w1_mid", "w2_mid")):
            if detail:
                assert np.array_equal(got.detail[name], ref[7 + i]), name
        checked.append(len(self.parts))
        return got

    monkeypatch.setattr(transitions._Batches, "check", both)
    a = np.diff(problem.speeds_mps)
    steps = [int(np.flatnonzero(a > 0.5)[0]), int(np.flatnonzero(a < -1.0)[0]), int(np.flatnonzero(problem.speeds_mps[:-1] == 0)[0])]
    for k in steps:
        for detail in (False, True):
            for compiled in (False, True):  # compiled: the landing rows come checked, with their figures
                all_transitions(problem, k, detail=detail, compiled=compiled)
    assert len(checked) >= 12 and max(checked) >= 4
