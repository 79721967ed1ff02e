"""Screening stages (thesis ch. 4): each a pure function from a design table and typed criteria to
the table with ``passed``, ``reason`` and its metrics, every row kept in order
(:func:`splitsearch.screen.base.apply_checks`); the stages in pipeline order are
:data:`splitsearch.screen.registry.STAGES` (rank → drivability → mechanical-point → mode-shift).
Stages never touch files: the study layer reads and writes the tables.

May import :mod:`splitsearch.powertrain` (drivability: the vehicle and the step model),
:mod:`splitsearch.design` and the base modules; never sim, dp, the study layer or the CLI.
"""

from splitsearch.screen.criteria import ScreeningCriteria, load_criteria
from splitsearch.screen.registry import PREVIOUS, STAGE_NAMES, STAGES, STEPS, Stage, get_stage

__all__ = ["PREVIOUS", "STAGES", "STAGE_NAMES", "STEPS", "ScreeningCriteria", "Stage", "get_stage", "load_criteria"]
