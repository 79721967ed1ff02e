"""Powertrain layer (thesis ch. 2): component maps (:mod:`~splitsearch.powertrain.components`), drive
cycles (:mod:`~splitsearch.powertrain.cycles`), vehicle configs and the assembled :class:`Powertrain`
(:mod:`~splitsearch.powertrain.vehicle`), and the step model every consumer of the physics calls
(:mod:`~splitsearch.powertrain.step`: output motion, Eq. 4.8 kinematics, Eq. 3.4 dynamics, limits
and mid-step power terms).

May import :mod:`splitsearch.design` and the base modules (errors, config, units), nothing above.
"""

from splitsearch.powertrain.cycles import Cycle
from splitsearch.powertrain.step import OutputMotion, StepModel, StepState, kinetic_energy_j, step_models
from splitsearch.powertrain.vehicle import Powertrain, VehicleConfig, build_powertrain, load_vehicle_config

__all__ = [
    "Cycle", "OutputMotion", "Powertrain", "StepModel", "StepState", "VehicleConfig", "build_powertrain", "kinetic_energy_j",
    "load_vehicle_config", "step_models",
]
