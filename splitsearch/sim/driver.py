"""The driver (thesis section 2.5): a PI on the normalised speed error with conditional-integration
anti-windup, plus (optionally) a feed-forward of the cycle's acceleration and road load. The pedal
lies in [−1, 1] and maps to a wheel-force demand (``max_accel_mps2`` × mass at ±1)."""

from __future__ import annotations

from dataclasses import dataclass


def saturate(value, lo, hi):
    return lo if value < lo else hi if value > hi else value


@dataclass
class Driver:
    """The PI driver; ``integral`` is its only state."""

    kp: float
    ki: float
    speed_norm_mps: float
    feedforward: bool
    mass_kg: float
    max_force_n: float
    integral: float = 0.0

    @classmethod
    def for_powertrain(cls, powertrain) -> "Driver":
        drv = powertrain.config.driver
        mass = powertrain.mass_kg
        return cls(drv.kp, drv.ki, drv.speed_norm_mps, drv.feedforward, mass, mass * drv.max_accel_mps2)

    def pedal(self, speed_ref_mps: float, speed_next_ref_mps: float, speed_mps: float, dt_s: float, road_force_n) -> float:
        """The pedal for this step (and the integral updated); ``road_force_n(v)`` for the feed-forward."""
        err = (speed_ref_mps - speed_mps) / self.speed_norm_mps
        ff = 0.0
        if self.feedforward:
            ff = (self.mass_kg * (speed_next_ref_mps - speed_ref_mps) / dt_s + float(road_force_n(speed_ref_mps))) / self.max_force_n
        raw = ff + self.kp * err + self.ki * self.integral
        pedal = saturate(raw, -1.0, 1.0)
        if raw == pedal or (raw > 1.0 and err < 0) or (raw < -1.0 and err > 0):
            self.integral += err * dt_s  # conditional integration: anti-windup
        if speed_ref_mps <= 0.0 and speed_mps < 0.05:
            pedal = min(pedal, -0.05)  # hold the vehicle at rest
        return pedal
