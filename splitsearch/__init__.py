"""splitsearch: search the design space of planetary-gear power-split hybrid powertrains.

Implements J. Liu, *Modeling, configuration and control optimization of power-split hybrid
vehicles* (PhD thesis, University of Michigan, 2007). Importing the package does no work: the
symbolic layer (sympy) is imported by the modules that need it.
"""

__version__ = "0.1.0"
