"""The result of a simulation run."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from splitsearch.plotting import plot_simulation


@dataclass
class SimulationResult:
    """Time series (``frame``), ``summary`` and energy ``audit`` of one run; ``.plot(folder)`` draws the figures."""

    frame: pd.DataFrame
    summary: dict
    audit: dict
    powertrain: object = field(repr=False)
    cycle: object = field(repr=False)

    @property
    def fuel_economy_mpg(self) -> float:
        return float(self.summary["fuel_economy_mpg"])

    def to_pandas(self) -> pd.DataFrame:
        """The time series, one row per step (speeds, torques, powers, SOC, ``limit_*`` flags)."""
        return self.frame

    to_frame = to_pandas

    def plot(self, folder, prefix: str = "simulate_") -> list[Path]:
        """PREFIXspeed.png, PREFIXsoc.png, PREFIXengine_map.png in ``folder``."""
        return plot_simulation(self, folder, prefix)
