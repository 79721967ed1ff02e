"""Powertrain layer (thesis ch. 2): component maps, drive cycles, vehicle configs and the assembled powertrain.

May import :mod:`splitsearch.design` and the base modules (errors, config, units), nothing above.
"""
