"""Forward-looking simulation (thesis ch. 2, section 6.1), one module per concern:

- :mod:`~splitsearch.sim.driver` — the PI driver (section 2.5);
- :mod:`~splitsearch.sim.controllers` — the :class:`SupervisoryController` interface and the
  rule-based THS controller of Table 2.1 (ECMS and SDP controllers implement the same Protocol);
- :mod:`~splitsearch.sim.stepper` — :func:`simulate`: a :class:`Stepper` advancing a small
  :class:`SimState` (engine command, MG torques, battery limits, brakes, dynamics, shifts), the
  physics of each step from :mod:`splitsearch.powertrain.step`;
- :mod:`~splitsearch.sim.audit` — the energy audit and the run summary;
- :mod:`~splitsearch.sim.result` — :class:`SimulationResult` (``.to_pandas()``, ``.plot()``).

May import :mod:`splitsearch.powertrain`, :mod:`splitsearch.design` and the base modules (errors,
config, units, plotting); never :mod:`splitsearch.dp`, :mod:`splitsearch.screen`, the study layer or the CLI.
"""

from splitsearch.sim.audit import AUDIT_TOLERANCE, LIMIT_FLAGS, energy_audit, summarize
from splitsearch.sim.controllers import ControllerInput, ControllerOutput, RuleBasedController, SupervisoryController
from splitsearch.sim.driver import Driver
from splitsearch.sim.result import SimulationResult
from splitsearch.sim.stepper import SimState, Stepper, simulate

__all__ = [
    "AUDIT_TOLERANCE", "LIMIT_FLAGS", "ControllerInput", "ControllerOutput", "Driver", "RuleBasedController", "SimState",
    "SimulationResult", "Stepper", "SupervisoryController", "energy_audit", "simulate", "summarize",
]
