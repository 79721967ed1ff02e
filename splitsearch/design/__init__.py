"""Design space layer (thesis ch. 3-4.1): design codes and D (Rules 1-5), the enumerator, the universal model, the published designs.

Imports only :mod:`splitsearch.errors` and :mod:`splitsearch.config` from the package (and sympy/numpy).
"""

from splitsearch.design.codes import Design

__all__ = ["Design"]
