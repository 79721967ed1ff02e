"""Unit conversions at the edges (SI inside): named constants and the one fuel-economy formula."""

from __future__ import annotations

import math

RADPS_PER_RPM = math.pi / 30.0
RPM_PER_RADPS = 30.0 / math.pi
M_PER_MILE = 1609.344
MPS_PER_MPH = 0.44704
LITERS_PER_GALLON = 3.785411784


def fuel_economy_mpg(distance_m: float, fuel_g: float, fuel_density_g_per_l: float) -> float:
    """Miles per US gallon for ``fuel_g`` of fuel over ``distance_m``; infinite without fuel."""
    liters = fuel_g / fuel_density_g_per_l
    return (distance_m / M_PER_MILE) / (liters / LITERS_PER_GALLON) if liters > 0 else float("inf")
