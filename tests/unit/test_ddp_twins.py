"""MG-relabelled twins (issue 11 item 5): a design and the same design with MG1 and MG2 swapped, with
identical machines, are physically the same vehicle, so the default DDP must give them the same fuel.
The engine-off decisions are parametrised by either machine's torque (dp/transitions.py), and the
brake rule is the same for either machine; before that the GM two-mode and its twin differed by
0.75 % on FTP75's first 200 s at 60 kW (benchmarks/ddp_twins.py)."""

import numpy as np
import pytest

from splitsearch.config import Grid
from splitsearch.dp import Grids, solve
from splitsearch.powertrain import cycles
from splitsearch.powertrain.sizing import with_mg_ratings
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

TWINS = {
    "GM two-mode": (("C0 0C S0 RS", "C0 0C SR RS"), ("C0 0C RS S0", "C0 0C RS SR")),
    "Timken two-mode": (("R0 CC S0 0S", "R0 CC SR 0S"), ("R0 CC 0S S0", "R0 CC 0S SR")),
}


@pytest.mark.parametrize("name", sorted(TWINS))
def test_mg_relabelled_twins_get_the_same_fuel(name, repo_root):
    config = with_mg_ratings(load_vehicle_config(repo_root / "configs" / "hmmwv.toml"), 60, 60)
    section = config.ddp.model_copy(update={
        "engine_speed_rpm": Grid(start=1000, stop=3000, step=100), "soc": Grid(start=0.45, stop=0.65, step=0.005),
        "throttle": Grid(start=0.0, stop=1.0, step=0.05),
    })
    assert section.mg1_control == "next_speed" and section.engine_off  # the default control, engine-off state on
    config = config.model_copy(update={"ddp": section})
    cycle = cycles.load("FTP75").truncated(90)  # standstill, launch, braking to a stop, a second launch
    results = []
    for design, mode2 in TWINS[name]:
        s = solve(build_powertrain(config, design, mode2), cycle, Grids.from_config(section), "interpolate", 0.55).summary
        assert s["feasible"], (design, s.get("reason"))
        results.append((s["fuel_g"], s["soc_corrected_mpg"]))
    (fuel_a, mpg_a), (fuel_b, mpg_b) = results
    assert fuel_a > 0
    np.testing.assert_allclose(fuel_b, fuel_a, rtol=1e-9)  # the issue asks for 0.5 %; the formulation is label-symmetric
    np.testing.assert_allclose(mpg_b, mpg_a, rtol=1e-9)
