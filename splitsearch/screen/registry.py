"""The one list of screening stages, in pipeline order. It feeds the CLI's ``--stage``/``--from``
choices, the main config's allowed ``[search] stages`` and the pipeline (:func:`splitsearch.study.pipeline.screen_run`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

import pandas as pd

from splitsearch.errors import ConfigError
from splitsearch.parallel import Runner
from splitsearch.screen import drivability, mechanical_point, mode_shift, rank
from splitsearch.screen.criteria import ScreeningCriteria


@dataclass(frozen=True)
class Stage:
    """A screening stage: its name, what it adds, and how to run it on a design table."""

    name: str
    thesis: str
    columns: tuple[str, ...]
    function: Callable[..., pd.DataFrame]
    needs_criteria: bool = True

    def run(self, designs: pd.DataFrame, criteria: ScreeningCriteria | None, runner: Runner | None = None) -> pd.DataFrame:
        """The stage over ``designs`` (every row kept, in order)."""
        if self.needs_criteria:
            return self.function(designs, criteria, runner)
        return self.function(designs, runner=runner)


STAGES: dict[str, Stage] = {
    s.name: s
    for s in (
        Stage("rank", "section 4.1, Eqs. (4.6)-(4.9)", rank.COLUMNS, rank.rank_stage, needs_criteria=False),
        Stage("drivability", "section 4.2, Eq. (4.11), Fig. 4.6", drivability.COLUMNS, drivability.drivability_stage),
        Stage("mechanical-point", "section 4.3, Appendix B", mechanical_point.COLUMNS, mechanical_point.mechanical_point_stage),
        Stage("mode-shift", "section 4.3, Eqs. (4.13)-(4.16)", mode_shift.COLUMNS, mode_shift.mode_shift_stage),
    )
}
STAGE_NAMES: tuple[str, ...] = tuple(STAGES)
StageName = Literal[STAGE_NAMES]  # for typed configs
STEPS: tuple[str, ...] = ("enumerate", *STAGE_NAMES)  # every table a stage can start from
PREVIOUS: dict[str, str] = dict(zip(STAGE_NAMES, STEPS))  # each stage reads the previous step's survivors


def get_stage(name: str) -> Stage:
    if name not in STAGES:
        raise ConfigError(f"--stage {name!r}: allowed: {', '.join(STAGE_NAMES)}, all")
    return STAGES[name]
