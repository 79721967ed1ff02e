"""Machine sizing in the drivability stage (thesis section 4.2, "Drivability and Power Source
Component Sizing": the launch gives necessary limits on the component sizes).

For a design, the smallest common rating P (MG1 = MG2 = P, torque-scaled; the battery by the
criteria's rule, :mod:`splitsearch.powertrain.sizing`; the vehicle mass counting both) with which
the launch passes, to ``resolution_kw``, up to ``cap_kw``:

* first the verdict at the cap: a design that fails there gets ``inf`` and the reason, which then
  does not go away with more machine (kinematics, the engine's speed or acceleration, an MG speed
  limit — torque scaling leaves speeds alone — or the launch itself);
* else a bisection over the ratings ``resolution_kw · i`` between 0 (taken as failing) and the
  cap. It returns a rating that passes while the one a step below fails; if the verdict is not
  monotone in P (a heavier vehicle can undo a stronger machine), it is one such rating, not
  necessarily the least. ``required_binding`` is the limit that binds one step below it.

The per-rating setup (components, launch profile, grids) is cached by the drivability stage, so
designs share it: with the same bounds, every design's bisection visits the same ratings until
its verdicts differ, at most ``cap_kw / resolution_kw`` setups in all.
"""

from __future__ import annotations

import math
from typing import Callable

from splitsearch.screen.criteria import ScreeningCriteria

SIZING_COLUMNS = ("required_mg_kw", "required_binding", "sizing_note", "passing_splits")


def at_rating(criteria: ScreeningCriteria, mg1_kw: float, mg2_kw: float) -> ScreeningCriteria:
    """The criteria with the machines rated ``mg1_kw`` / ``mg2_kw``. MG1's torque is the launch
    check's input grid: it is scaled with MG1's rating (torque scaling), so that a larger machine
    is searched over its whole torque range with the same number of points."""
    scale = mg1_kw / criteria.mg1_power_kw if criteria.mg1_power_kw else 1.0
    grid = criteria.drivability.mg1_torque_nm
    scaled = grid.model_copy(update={"start": grid.start * scale, "stop": grid.stop * scale, "step": grid.step * scale})
    return criteria.model_copy(update={"mg1_power_kw": float(mg1_kw), "mg2_power_kw": float(mg2_kw),
                                       "drivability": criteria.drivability.model_copy(update={"mg1_torque_nm": scaled})})


def required_rating(key, criteria: ScreeningCriteria, check: Callable[[object, ScreeningCriteria], dict]) -> dict:
    """:data:`SIZING_COLUMNS` for one design (module docstring); ``check(key, criteria)`` is the
    launch verdict at the criteria's ratings (a dict with ``passed`` and ``binding_constraint``)."""
    s = criteria.sizing
    steps = int(math.floor(s.cap_kw / s.resolution_kw + 1e-9))
    splits = [f"{a:g}/{b:g}" for a, b in s.mg_splits if check(key, at_rating(criteria, a, b))["passed"]]
    top = check(key, at_rating(criteria, steps * s.resolution_kw, steps * s.resolution_kw))
    if not top["passed"]:
        binding = top["binding_constraint"]
        return {
            "required_mg_kw": math.inf,
            "required_binding": binding,
            "sizing_note": f"fails at the {steps * s.resolution_kw:g} kW cap too: {binding} ({top['reason']})",
            "passing_splits": ",".join(splits),
        }
    lo, hi = 0, steps  # lo fails (0 kW is taken as failing), hi passes
    below = None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        verdict = check(key, at_rating(criteria, mid * s.resolution_kw, mid * s.resolution_kw))
        if verdict["passed"]:
            hi = mid
        else:
            lo, below = mid, verdict
    binding = below["binding_constraint"] if below is not None else ""
    return {
        "required_mg_kw": float(hi * s.resolution_kw),
        "required_binding": binding,
        "sizing_note": "" if below is None else f"{lo * s.resolution_kw:g} kW fails: {below['reason']}",
        "passing_splits": ",".join(splits),
    }
