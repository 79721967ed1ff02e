"""Forward-looking simulation (thesis ch. 2, section 6.1): driver, supervisory controllers, the stepper, the energy audit.

May import :mod:`splitsearch.powertrain`, :mod:`splitsearch.design` and the base modules.
"""

from splitsearch.sim.simulate import RuleBasedController, SimulationResult, SupervisoryController, simulate

__all__ = ["RuleBasedController", "SimulationResult", "SupervisoryController", "simulate"]
