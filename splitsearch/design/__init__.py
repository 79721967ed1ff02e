"""Design space layer (thesis ch. 3-4.1): design codes and D (Rules 1-5, :mod:`~splitsearch.design.codes`),
the enumerator (:mod:`~splitsearch.design.space`), the universal model, mechanical points, split types and
each mode's numeric matrices (:mod:`~splitsearch.design.model`), the rank check as a property of D
(:mod:`~splitsearch.design.rank`), the published designs of Table 3.1 (:mod:`~splitsearch.design.catalog`).

May import only the base modules (errors, config, units) from the package (and sympy/numpy).
"""

from splitsearch.design.codes import Design
from splitsearch.design.model import ModeMatrices, UniversalModel, mechanical_points
from splitsearch.design.rank import check_design as rank_check

__all__ = ["Design", "ModeMatrices", "UniversalModel", "mechanical_points", "rank_check"]
