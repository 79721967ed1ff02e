"""Deterministic dynamic programming benchmark (thesis section 5.1) and its compiled SOC kernel.

May import :mod:`splitsearch.sim`, :mod:`splitsearch.powertrain`, :mod:`splitsearch.design` and the base modules.
"""

from splitsearch.dp.ddp import DDPBenchmark, DPProblem, DPResult, Grids, backward_pass, forward_pass, solve

__all__ = ["DDPBenchmark", "DPProblem", "DPResult", "Grids", "backward_pass", "forward_pass", "solve"]
