"""The step model: one mode of a design in a vehicle, over one step (or at one instant).

The chain every consumer shares (the DP's transitions and its diagnosis, the drivability stage,
the forward simulation):

1. the output node from the vehicle: ω_out = v K / R_tire, its acceleration, and the external
   torque on it, minus the road load (Eq. 2.19 bracket, at mid-step speed over a step);
2. the MG speeds from the engine and output speeds, Eq. (4.8): [ω_MG1, ω_MG2] = N [ω_e, ω_out];
3. the two-DOF dynamics Ω̇ = M T (Eq. 3.4) with the output acceleration imposed: the output row
   gives the MG2 torque, the engine row the engine acceleration (or, with both accelerations
   imposed, two torques by Cramer's rule);
4. the limits at mid-step speeds (MG torque curves, MG speed limits) and the power terms at
   mid-step speeds: fuel rate, MG electrical power (Eq. 2.10), battery power.

Every function is elementwise numpy: the arguments may be candidate arrays of any (broadcastable)
shape or plain floats, through the same code. Torques are held over a step and the speeds move
linearly (explicit Euler), so with every power term at mid-step speeds Σ T·ω̄·Δt equals the change
of kinetic energy exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from splitsearch.design.model import ModeMatrices


@dataclass(frozen=True)
class OutputMotion:
    """The output node over a step: speeds at its start and end, acceleration, external torque (−road load)."""

    start_radps: float
    end_radps: float
    accel_radps2: float
    torque_nm: float

    @property
    def mid_radps(self) -> float:
        return 0.5 * (self.start_radps + self.end_radps)


@dataclass
class StepState:
    """Speeds and torques of a step (arrays of candidates or floats) with its limits and power terms
    at mid-step speeds. Built by :meth:`StepModel.evaluate`."""

    model: "StepModel"
    output: OutputMotion | None  # None where the caller integrates the output node itself (the simulation)
    engine_start_radps: object
    engine_end_radps: object
    mg1_start_radps: object
    mg1_end_radps: object
    mg2_start_radps: object
    mg2_end_radps: object
    engine_torque_nm: object
    mg1_torque_nm: object
    mg2_torque_nm: object
    brake_torque_nm: object

    @cached_property
    def engine_mid_radps(self):
        return 0.5 * (self.engine_start_radps + self.engine_end_radps)

    @cached_property
    def mg1_mid_radps(self):
        return 0.5 * (self.mg1_start_radps + self.mg1_end_radps)

    @cached_property
    def mg2_mid_radps(self):
        return 0.5 * (self.mg2_start_radps + self.mg2_end_radps)

    @cached_property
    def mg1_limits_nm(self):
        """(min, max) MG1 torque at its mid-step speed."""
        return self.model.powertrain.mg1.torque_limits(self.mg1_mid_radps)

    @cached_property
    def mg2_limits_nm(self):
        return self.model.powertrain.mg2.torque_limits(self.mg2_mid_radps)

    @property
    def mg1_peak_speed_radps(self):
        return np.maximum(np.abs(self.mg1_start_radps), np.abs(self.mg1_end_radps))

    @property
    def mg2_peak_speed_radps(self):
        return np.maximum(np.abs(self.mg2_start_radps), np.abs(self.mg2_end_radps))

    def margins(self) -> dict:
        """Normalised margins to the MG limits (≥ 0: respected): speed by the speed limit, torque by
        the torque range at mid-step speed. Engine and battery margins need grids and a SOC: see
        :meth:`StepModel.battery_margin` and :meth:`StepModel.engine_accel_margin`."""
        pt = self.model.powertrain
        lo1, hi1 = self.mg1_limits_nm
        lo2, hi2 = self.mg2_limits_nm
        w1_max, w2_max = self.model.mg_max_speed_radps
        return {
            "mg1_speed": (w1_max - self.mg1_peak_speed_radps) / w1_max,
            "mg2_speed": (w2_max - self.mg2_peak_speed_radps) / w2_max,
            "mg1_torque": np.minimum(hi1 - self.mg1_torque_nm, self.mg1_torque_nm - lo1) / float(pt.mg1.max_torque_nm_vs_speed.max()),
            "mg2_torque": np.minimum(hi2 - self.mg2_torque_nm, self.mg2_torque_nm - lo2) / float(pt.mg2.max_torque_nm_vs_speed.max()),
        }

    def fuel_rate_gps(self, fuelled=True):
        """Fuel rate at the mid-step engine speed and the step's engine torque; 0 where not ``fuelled``."""
        rate = self.model.powertrain.engine.fuel_rate(self.engine_mid_radps, self.engine_torque_nm)
        return rate if fuelled is True else np.where(fuelled, rate, 0.0)

    def electrical_power_w(self):
        """(MG1, MG2) electrical power at mid-step speeds (Eq. 2.10; W, > 0 drawn)."""
        pt = self.model.powertrain
        return pt.mg1.electrical_power(self.mg1_mid_radps, self.mg1_torque_nm), pt.mg2.electrical_power(self.mg2_mid_radps, self.mg2_torque_nm)

    def battery_power_w(self):
        """Power drawn from the battery: both MGs plus the accessories (W, > 0 discharging)."""
        p1, p2 = self.electrical_power_w()
        return p1 + p2 + self.model.accessory_power_w

    def subset(self, rows) -> "StepState":
        """The candidates ``rows`` (flat index) of an array step."""
        pick = lambda x: x[rows] if np.ndim(x) else x  # noqa: E731
        out = StepState(self.model, self.output, *(pick(getattr(self, f)) for f in _ARRAY_FIELDS))
        for name in _MID_SPEEDS:  # mid-step speeds already computed are carried over, not recomputed
            if name in self.__dict__:
                out.__dict__[name] = pick(self.__dict__[name])
        return out


_MID_SPEEDS = ("engine_mid_radps", "mg1_mid_radps", "mg2_mid_radps")
_ARRAY_FIELDS = ("engine_start_radps", "engine_end_radps", "mg1_start_radps", "mg1_end_radps", "mg2_start_radps", "mg2_end_radps",
                 "engine_torque_nm", "mg1_torque_nm", "mg2_torque_nm", "brake_torque_nm")


class StepModel:
    """One mode (:class:`ModeMatrices`) of a design in a powertrain: the step chain of the module docstring."""

    def __init__(self, powertrain, mode: ModeMatrices):
        self.powertrain = powertrain
        self.mode = mode
        self.M, self.M_locked, self.N = mode.M, mode.M_locked, mode.N
        self.mg_max_speed_radps = (powertrain.mg_max_speed_radps(1), powertrain.mg_max_speed_radps(2))
        self.accessory_power_w = powertrain.vehicle.accessory_power_w

    # ---- 1. the output node
    def output_over_step(self, speed_start_mps: float, speed_end_mps: float, dt_s: float) -> OutputMotion:
        """Output speeds at both ends of a step, its mean acceleration, and minus the road load at mid-step speed."""
        pt = self.powertrain
        w0, w1 = float(pt.output_speed_radps(speed_start_mps)), float(pt.output_speed_radps(speed_end_mps))
        road = float(pt.road_load_torque_nm(0.5 * (speed_start_mps + speed_end_mps)))
        return OutputMotion(w0, w1, (w1 - w0) / dt_s, -road)

    def output_at(self, speed_mps: float, accel_mps2: float) -> OutputMotion:
        """The output node at one instant (start = end) with an imposed acceleration (drivability)."""
        pt = self.powertrain
        w = float(pt.output_speed_radps(speed_mps))
        return OutputMotion(w, w, float(pt.output_speed_radps(accel_mps2)), self.output_torque_nm(speed_mps))

    def output_torque_nm(self, speed_mps) -> float:
        """The external torque on the output node at a vehicle speed: minus the road load."""
        return -float(self.powertrain.road_load_torque_nm(speed_mps))

    # ---- 2. kinematics
    def mg_speeds(self, engine_speed_radps, output_speed_radps):
        """Eq. (4.8): (ω_MG1, ω_MG2) from ω_e and ω_out."""
        N = self.N
        return N[0, 0] * engine_speed_radps + N[0, 1] * output_speed_radps, N[1, 0] * engine_speed_radps + N[1, 1] * output_speed_radps

    # ---- 3. dynamics, Eq. (3.4)
    def mg2_torque(self, accel_out, engine_torque, output_torque, mg1_torque, M=None):
        """Output row of Ω̇ = M T solved for T_MG2 (output acceleration imposed)."""
        M = self.M if M is None else M
        return (accel_out - M[1, 0] * engine_torque - M[1, 1] * output_torque - M[1, 2] * mg1_torque) / M[1, 3]

    def engine_accel(self, engine_torque, output_torque, mg1_torque, mg2_torque, M=None):
        """Engine row of Ω̇ = M T: ω̇_e."""
        M = self.M if M is None else M
        return M[0, 0] * engine_torque + M[0, 1] * output_torque + M[0, 2] * mg1_torque + M[0, 3] * mg2_torque

    def solve_rows(self, a: int, b: int, r0, r1, M=None):
        """Rows 0 and 1 of Ω̇ = M T (engine and output accelerations) solved for the torques on
        nodes ``a`` and ``b``, the other torques moved into ``r0`` and ``r1`` (Cramer's rule)."""
        M = self.M if M is None else M
        det = M[0, a] * M[1, b] - M[0, b] * M[1, a]
        # where the two torques cannot set both accelerations (det = 0, e.g. MG1 and the brake of some
        # designs) they come out inf or NaN, which every limit check rejects: no warning for that
        with np.errstate(divide="ignore", invalid="ignore"):
            return (r0 * M[1, b] - M[0, b] * r1) / det, (M[0, a] * r1 - M[1, a] * r0) / det

    def solvable(self, a: int, b: int) -> bool:
        """Whether torques on nodes ``a`` and ``b`` can set both accelerations independently."""
        M = self.M
        det = M[0, a] * M[1, b] - M[0, b] * M[1, a]
        return abs(det) >= 1e-12 * max(abs(M[0, a] * M[1, b]), abs(M[0, b] * M[1, a]), 1e-300)

    def _regen_limit(self, out: OutputMotion, engine_start_radps):
        """MG2's generating limit at the speed the brake rule judges by (start engine speed, mid output speed)."""
        return self._brake_rule_limits(out, engine_start_radps)[0]

    def _brake_rule_limits(self, out: OutputMotion, engine_start_radps):
        """MG2's (min, max) torque at the speed the brake rule judges by (start engine speed, mid output speed)."""
        w2 = self.N[1, 0] * engine_start_radps + self.N[1, 1] * out.mid_radps
        return self.powertrain.mg2.torque_limits(w2)

    def mg2_with_brake(self, out: OutputMotion, engine_torque, mg1_torque, engine_start_radps, M=None):
        """MG2 torque for the imposed output acceleration; where it would regenerate beyond MG2's limit
        while decelerating, MG2 stays at the limit and the friction brake (≤ 0) takes the rest. The
        limit is the lower one where MG2 turns forwards and the upper one where it turns backwards
        (a backwards-turning MG2 regenerates with a positive torque); a brake that would have to push
        (> 0) is left for the limit check to reject. Returns (T_MG2, T_brake)."""
        return self._machine_with_brake(1, out, engine_torque, mg1_torque, engine_start_radps, M)

    def _machine_with_brake(self, which: int, out: OutputMotion, engine_torque, other_torque, engine_start_radps, M=None):
        """The brake rule for MG ``which + 1`` (0: MG1, 1: MG2), the other machine's torque given: its
        torque from the output row, held at its limit (at the start engine speed and mid-step output
        speed) with the brake taking the rest where it would regenerate beyond it while decelerating."""
        M = self.M if M is None else M
        this, other = 2 + which, 3 - which
        t = (out.accel_radps2 - M[1, 0] * engine_torque - M[1, 1] * out.torque_nm - M[1, other] * other_torque) / M[1, this]
        w = self.N[which, 0] * engine_start_radps + self.N[which, 1] * out.mid_radps
        lo, hi = (self.powertrain.mg1 if which == 0 else self.powertrain.mg2).torque_limits(w)
        need_lo = (t < lo) & (out.accel_radps2 < 0)
        need_hi = (t > hi) & (out.accel_radps2 < 0)
        tb = np.where(need_lo, lo, np.where(need_hi, hi, t))
        t_mg = (other_torque, tb) if which == 1 else (tb, other_torque)
        rest = out.accel_radps2 - M[1, 0] * engine_torque - M[1, 1] * out.torque_nm - M[1, 2] * t_mg[0] - M[1, 3] * t_mg[1]
        return tb, np.where(need_lo | need_hi, rest / M[1, 1], 0.0)

    def landing_torques(self, out: OutputMotion, engine_accel, engine_torque, engine_start_radps):
        """MG1 and MG2 torques for imposed engine and output accelerations; where MG2 would regenerate
        beyond its limit while decelerating, MG2 stays at the limit and MG1 and the brake (≤ 0) are
        solved instead. Where that still leaves an MG torque out of its limits while decelerating,
        the friction brake takes more of the deceleration (:meth:`least_brake`). Returns (T_MG1, T_MG2, T_brake)."""
        M = self.M
        r0 = engine_accel - M[0, 0] * engine_torque - M[0, 1] * out.torque_nm
        r1 = out.accel_radps2 - M[1, 0] * engine_torque - M[1, 1] * out.torque_nm
        t1, t2 = self.solve_rows(2, 3, r0, r1)
        lo2 = self._regen_limit(out, engine_start_radps)
        need = (t2 < lo2) & (out.accel_radps2 < 0)
        t_brake = np.zeros_like(t1)
        if np.any(need):
            t2 = np.where(need, lo2, t2)
            t1_b, brake = self.solve_rows(2, 1, r0 - M[0, 3] * t2, r1 - M[1, 3] * t2)  # unknowns T_MG1 and the brake
            t1 = np.where(need, t1_b, t1)
            t_brake = np.where(need, brake, 0.0)
        if np.any(out.accel_radps2 < 0):
            t1, t2, t_brake = self._more_brake(out, engine_accel, engine_start_radps, r0, r1, lo2, t1, t2, t_brake)
        return t1, t2, t_brake

    def _more_brake(self, out: OutputMotion, engine_accel, engine_start_radps, r0, r1, lo2, t1, t2, t_brake):
        """Where (t1, t2, t_brake) leaves an MG torque out of its limits, the least braking (closest to
        0) that brings both within them, if any; elsewhere the torques are returned unchanged (bit for bit)."""
        decel = np.asarray(out.accel_radps2) < 0  # an array output (several steps at once) brakes where it decelerates
        with np.errstate(divide="ignore", invalid="ignore"):
            dt = np.where(decel, (out.end_radps - out.start_radps) / np.where(decel, out.accel_radps2, 1.0), 0.0)
        w_end = engine_start_radps + engine_accel * dt
        w1_mid, w2_mid = self.mg_speeds(0.5 * (engine_start_radps + w_end), out.mid_radps)
        lo1, hi1 = self.powertrain.mg1.torque_limits(w1_mid)
        hi2 = self.powertrain.mg2.torque_limits(w2_mid)[1]
        bad = ((t1 < lo1 - 1e-9) | (t1 > hi1 + 1e-9) | (t2 > hi2 + 1e-9) | ((t2 < lo2 - 1e-9) & ~(t_brake < 0)) | (t_brake > 1e-9)) & decel
        if not np.any(bad):
            return t1, t2, t_brake
        # solved where it is needed only (elementwise, so the same values as over the whole array)
        shape = np.broadcast_shapes(np.shape(bad), np.shape(t1), np.shape(t2), np.shape(t_brake))
        at = np.flatnonzero(np.broadcast_to(bad, shape))
        pick = lambda x: np.broadcast_to(x, shape).ravel()[at]  # noqa: E731
        r0_b, r1_b = pick(r0), pick(r1)
        brake = self.least_brake(r0_b, r1_b, pick(lo1), pick(hi1), pick(lo2), pick(hi2))
        use = np.isfinite(brake)
        b = np.where(use, brake, 0.0)
        t1_b, t2_b = self.solve_rows(2, 3, r0_b - self.M[0, 1] * b, r1_b - self.M[1, 1] * b)
        t1, t2, t_brake = (np.array(np.broadcast_to(x, shape), dtype=float).ravel() for x in (t1, t2, t_brake))
        t1[at], t2[at], t_brake[at] = np.where(use, t1_b, t1[at]), np.where(use, t2_b, t2[at]), np.where(use, b, t_brake[at])
        return t1.reshape(shape), t2.reshape(shape), t_brake.reshape(shape)

    def least_brake(self, r0, r1, lo1, hi1, lo2, hi2):
        """The brake torque b ≤ 0 closest to 0 for which the MG torques solving rows 0-1 of Ω̇ = M T
        (right-hand sides ``r0``, ``r1`` without the brake) are within [lo1, hi1] and [lo2, hi2];
        NaN where none is. The torques are affine in b: T = T(0) + c b."""
        M = self.M
        t1_0, t2_0 = self.solve_rows(2, 3, r0, r1)
        c1, c2 = self.solve_rows(2, 3, -M[0, 1], -M[1, 1])
        b_lo, b_hi = np.full(np.shape(t1_0), -np.inf), np.zeros(np.shape(t1_0))
        for t0, c, lo, hi in ((t1_0, c1, lo1, hi1), (t2_0, c2, lo2, hi2)):
            if abs(c) < 1e-15:
                ok = (t0 >= lo) & (t0 <= hi)
                b_hi = np.where(ok, b_hi, -np.inf)
                continue
            u, v = (lo - t0) / c, (hi - t0) / c
            b_lo, b_hi = np.maximum(b_lo, np.minimum(u, v)), np.minimum(b_hi, np.maximum(u, v))
        return np.where(b_lo <= b_hi, b_hi, np.nan)

    def stopping_torques(self, out: OutputMotion, engine_accel, mg1_torque):
        """Engine torque (friction and clutch) and MG2 torque that impose both accelerations (engine stopping)."""
        M = self.M
        return self.solve_rows(0, 3, engine_accel - M[0, 1] * out.torque_nm - M[0, 2] * mg1_torque,
                               out.accel_radps2 - M[1, 1] * out.torque_nm - M[1, 2] * mg1_torque)

    def stopping_torques_given_mg2(self, out: OutputMotion, engine_accel, mg2_torque):
        """:meth:`stopping_torques` with MG2's torque given: the engine torque and MG1's torque."""
        M = self.M
        return self.solve_rows(0, 2, engine_accel - M[0, 1] * out.torque_nm - M[0, 3] * mg2_torque,
                               out.accel_radps2 - M[1, 1] * out.torque_nm - M[1, 3] * mg2_torque)

    def mg1_with_brake(self, out: OutputMotion, engine_torque, mg2_torque, engine_start_radps, M=None):
        """:meth:`mg2_with_brake` with the machines' roles swapped: MG1's torque for the imposed output
        acceleration given MG2's, held at MG1's limit (at the brake rule's speed) with the friction brake
        taking the rest where it would regenerate beyond it while decelerating. Returns (T_MG1, T_brake)."""
        return self._machine_with_brake(0, out, engine_torque, mg2_torque, engine_start_radps, M)

    # ---- 4. the whole step
    def evaluate(self, out: OutputMotion, engine_start_radps, engine_end_radps, engine_torque, mg1_torque, mg2_torque,
                 brake_torque=0.0) -> StepState:
        """Every speed of the step (both ends; mid-step on the result) for the given torques."""
        w1_0, w2_0 = self.mg_speeds(engine_start_radps, out.start_radps)
        w1_1, w2_1 = self.mg_speeds(engine_end_radps, out.end_radps)
        return StepState(self, out, engine_start_radps, engine_end_radps, w1_0, w1_1, w2_0, w2_1,
                         engine_torque, mg1_torque, mg2_torque, brake_torque)

    def battery_margin(self, power_w, power_limits_w, scale_w=None):
        """Normalised margin of a battery power to its (min, max) limits (≥ 0: within)."""
        p_lo, p_hi = power_limits_w
        scale = np.maximum(p_hi - p_lo, 1e-9) if scale_w is None else scale_w
        return np.minimum(p_hi - power_w, power_w - p_lo) / scale

    @staticmethod
    def engine_accel_margin(engine_accel, limit_radps2):
        return (limit_radps2 - np.abs(engine_accel)) / limit_radps2


def step_models(powertrain, symbolic: bool = False) -> tuple[StepModel, ...]:
    """A :class:`StepModel` per mode of ``powertrain`` (numeric route; ``symbolic``: the simulation's)."""
    modes = powertrain.symbolic_modes if symbolic else powertrain.modes
    return tuple(StepModel(powertrain, m) for m in modes)


def kinetic_energy_j(inertias, engine_speed_radps, output_speed_radps, mg1_speed_radps, mg2_speed_radps):
    """½ Ωᵀ J Ω over the four nodes (engine, output, MG1, MG2)."""
    J = inertias
    return 0.5 * (J[0] * engine_speed_radps**2 + J[1] * output_speed_radps**2 + J[2] * mg1_speed_radps**2 + J[3] * mg2_speed_radps**2)
