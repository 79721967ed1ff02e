"""Issue 11 item 3: deceleration is always drivable where the friction brake can absorb the surplus.

For a braking step (14.17 -> 12.79 m/s, FTP75-like, and a hard stop 3 -> 0 m/s) of the HMMWV's GM
and Timken two-modes at 30 kW, in each mode and under both mode rules: from every engine state
whose MG speeds are within their limits (no control can change those), there is a DP transition —
with the engine on, held at its own grid speed by MG1 (``next_speed``), and with the engine held at
rest — whose battery power is within the battery's limits at mid-window SOC and whose next SOC stays
in the grid. Before the brake rule of :mod:`splitsearch.powertrain.step` took MG2 turning backwards
(it regenerates with a positive torque) and the brake's relief of MG1 into account, GM's mode 2
could not brake with the engine off and the Timken's mode 2 could not hold the engine at 1000-1150 rpm.
"""

from pathlib import Path

import numpy as np
import pytest

from splitsearch.dp import DPProblem, Grids, TransitionKind, all_transitions
from splitsearch.dp.backward import soc_step
from splitsearch.dp.transitions import limits_ok
from splitsearch.powertrain.cycles import Cycle
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

ROOT = Path(__file__).resolve().parents[2]
DESIGNS = {"GM": ("C0 0C S0 RS", "C0 0C SR RS"), "Timken": ("R0 CC S0 0S", "R0 CC SR 0S")}
STEPS = {"cruise braking": (14.17, 12.79), "hard stop": (3.0, 0.0)}
TORQUE_GRID_MODE2 = pytest.mark.xfail(strict=True, reason=(
    "Table 5.2's 15 N·m MG1 grid (torque_grid only): in the Timken two-mode's mode 2 at 14 m/s one MG1 grid step moves "
    "the engine by ~800 rad/s², so from a few grid speeds (1000-1050 and 1350-1700 rpm) no MG1 grid torque holds it "
    "within the grid while the vehicle brakes; mg1_control next_speed (the default) has no such gap"))


def problem_for(design, control, rule, speeds, mode_rule_speed=10.0):
    config = load_vehicle_config(ROOT / "configs/hmmwv.toml")
    section = config.ddp.model_copy(update={"mg1_control": control, "mode_rule": rule, "mode_rule_speed_mps": mode_rule_speed})
    pt = build_powertrain(config.model_copy(update={"ddp": section}), *DESIGNS[design])
    v0, v1 = speeds
    return DPProblem.build(pt, Cycle("braking", np.arange(3.0), np.array([v0, v1, v1])), Grids.from_config(section))


def admissible(problem, mode, k=0):
    """Engine states (grid speeds, and off) whose MG speeds stay within limits when the engine holds its speed."""
    g, step = problem.grids, problem.steps[mode]
    out = step.output_over_step(problem.speeds_mps[k], problem.speeds_mps[k + 1], problem.dt_s)
    speeds = list(g.engine_speed_radps) + [0.0]
    ok = []
    for e, w in enumerate(speeds):
        (a1, a2), (b1, b2) = step.mg_speeds(w, out.start_radps), step.mg_speeds(w, out.end_radps)
        if max(abs(a1), abs(b1)) <= step.mg_max_speed_radps[0] and max(abs(a2), abs(b2)) <= step.mg_max_speed_radps[1]:
            ok.append(e)
    return ok


def cases():
    for design in DESIGNS:
        for control in ("next_speed", "torque_grid"):
            for rule in ("optimal", "thesis"):
                for name in STEPS:
                    for mode in (0, 1):
                        grid_gap = control == "torque_grid" and mode == 1 and design == "Timken" and name == "cruise braking"
                        marks = [TORQUE_GRID_MODE2] if grid_gap else []
                        yield pytest.param(design, control, rule, name, mode, marks=marks, id=f"{design}-{control}-{rule}-{name}-mode{mode + 1}")


@pytest.mark.parametrize("design, control, rule, name, mode", list(cases()))
def test_braking_step_has_a_transition_from_every_admissible_state(design, control, rule, name, mode):
    # under the thesis rule the mode is prescribed by speed: put the threshold so that this step runs in `mode`
    threshold = 0.0 if mode == 1 else 1e3
    problem = problem_for(design, control, rule, STEPS[name], mode_rule_speed=threshold if rule == "thesis" else 10.0)
    if rule == "thesis":
        assert int(problem.rule_modes[0]) == mode
    g = problem.grids
    tr = all_transitions(problem, 0)
    nxt, ok = soc_step(problem, tr, np.array([0.55]))
    usable = ok[:, 0]
    states = admissible(problem, mode)
    assert len(states) >= 2, "the case must have admissible engine states"
    missing = []
    for e in states:
        src = mode * g.n_states + (g.n_on if e == g.n_on else e)
        rows = usable & (tr.src == src)
        if e < g.n_on:
            rows &= tr.kind == TransitionKind.ON_ON
            if control == "next_speed":  # held at its own speed by MG1
                rows &= np.abs(tr.dest_speed - g.engine_speed_radps[e]) < 1e-9
        else:
            rows &= tr.kind == TransitionKind.OFF_OFF
        if not rows.any():
            missing.append("off" if e == g.n_on else f"{g.engine_speed_radps[e] * 30 / np.pi:.0f} rpm")
        else:
            assert (tr.detail["t_brake"][rows] <= 1e-9).all()
    assert not missing, f"no braking transition from {missing}"


def test_the_brake_rule_never_pushes_and_keeps_mg2_within_limits():
    """Wherever the rule brakes, the brake torque is ≤ 0 and MG2 sits at a limit at the speed it judges by."""
    problem = problem_for("GM", "next_speed", "optimal", STEPS["hard stop"])
    for mode in (0, 1):
        step = problem.steps[mode]
        out = step.output_over_step(3.0, 0.0, 1.0)
        t1 = problem.grids.mg1_torque_nm
        t2, brake = step.mg2_with_brake(out, np.zeros_like(t1), t1, np.zeros_like(t1), M=step.M_locked)
        lo2, hi2 = step._brake_rule_limits(out, 0.0)
        braking = brake < 0
        assert braking.any()
        assert np.all((np.abs(t2[braking] - lo2) < 1e-9) | (np.abs(t2[braking] - hi2) < 1e-9))
        # the step's dynamics close: the output acceleration is the cycle's
        acc = step.M_locked[1, 1] * (out.torque_nm + brake) + step.M_locked[1, 2] * t1 + step.M_locked[1, 3] * t2
        np.testing.assert_allclose(acc, out.accel_radps2, rtol=0, atol=1e-9)


def test_least_brake_is_the_brake_closest_to_zero_within_the_limits():
    """Slow twin of StepModel.least_brake: scan the brake finely; the scan's admissible brake closest
    to 0 is within one scan step of the analytic one, and none closer to 0 is admissible."""
    problem = problem_for("Timken", "next_speed", "optimal", STEPS["cruise braking"])
    step = problem.steps[1]
    out = step.output_over_step(14.17, 12.79, 1.0)
    M = step.M
    w0 = problem.grids.engine_speed_radps[:4]  # 1000-1150 rpm: held only with the brake's help
    t_e = problem.powertrain.engine.torque_from_throttle(0.5, w0)
    r0 = -M[0, 0] * t_e - M[0, 1] * out.torque_nm
    r1 = out.accel_radps2 - M[1, 0] * t_e - M[1, 1] * out.torque_nm
    w1_mid, w2_mid = step.mg_speeds(w0, out.mid_radps)
    lo1, hi1 = problem.powertrain.mg1.torque_limits(w1_mid)
    lo2 = step._regen_limit(out, w0)
    hi2 = problem.powertrain.mg2.torque_limits(w2_mid)[1]
    fast = step.least_brake(r0, r1, lo1, hi1, lo2, hi2)
    assert np.isfinite(fast).all() and (fast < 0).all()
    scan = np.linspace(-3000.0, 0.0, 300_001)  # 0.01 N·m
    for j in range(w0.size):
        t1, t2 = step.solve_rows(2, 3, r0[j] - M[0, 1] * scan, r1[j] - M[1, 1] * scan)
        ok = (t1 >= lo1[j]) & (t1 <= hi1[j]) & (t2 >= lo2[j]) & (t2 <= hi2[j])
        assert ok.any()
        assert abs(scan[ok].max() - fast[j]) <= 0.011
        t1f, t2f = step.solve_rows(2, 3, r0[j] - M[0, 1] * fast[j], r1[j] - M[1, 1] * fast[j])
        assert lo1[j] - 1e-9 <= t1f <= hi1[j] + 1e-9 and lo2[j] - 1e-9 <= t2f <= hi2[j] + 1e-9


def test_braking_at_the_top_of_the_soc_window_engine_off():
    """A full battery cannot take the regenerated charge: the friction brake alone (both machines idle) must remain."""
    problem = problem_for("Timken", "next_speed", "optimal", STEPS["cruise braking"])
    g = problem.grids
    tr = all_transitions(problem, 0)
    _, ok = soc_step(problem, tr, np.array([g.soc[-1]]))
    assert (ok[:, 0] & (tr.src == g.n_on) & (tr.kind == TransitionKind.OFF_OFF)).any()


def test_limits_ok_keeps_what_the_brake_rule_clamps_at_mg2s_upper_limit():
    problem = problem_for("GM", "torque_grid", "optimal", STEPS["cruise braking"])
    g, step = problem.grids, problem.steps[1]
    out = step.output_over_step(14.17, 12.79, 1.0)
    w0, t_e, t1 = g.engine_speed_radps[:, None, None], problem.grid_engine_torque_nm[:, :, None], g.mg1_torque_nm[None, None, :]
    t2, brake = step.mg2_with_brake(out, t_e, t1, w0)
    w1 = w0 + problem.dt_s * step.engine_accel(t_e, out.torque_nm + brake, t1, t2)
    s = step.evaluate(out, w0, w1, t_e, t1, t2, brake)
    hi_clamped = (brake < 0) & (np.abs(t2 - step._brake_rule_limits(out, w0)[1]) < 1e-12)
    lo1, hi1 = s.mg1_limits_nm
    w1_max, w2_max = step.mg_max_speed_radps
    otherwise_fine = ((t1 >= lo1 - 1e-9) & (t1 <= hi1 + 1e-9) & (s.mg1_peak_speed_radps <= w1_max) & (s.mg2_peak_speed_radps <= w2_max))
    assert (hi_clamped & otherwise_fine).sum() > 100
    assert limits_ok(s)[hi_clamped & otherwise_fine].all()
