"""Markov chain of the driver's power demand given the vehicle speed (thesis section 6.2, Eq. 6.5).

From the training cycles (WVUCITY, WVUSUB, WVUINTER and UDDSHDV by default, shipped with the
package) and the vehicle at hand, the wheel power demand of each 1 s step is

    P_d(k) = ½ m_eff (v_{k+1}² − v_k²) / Δt + F_road(v̄_k) v̄_k,   v̄_k = (v_k + v_{k+1}) / 2,

with m_eff the vehicle's mass plus the wheels' rotating inertia. The pairs (P_d, v) are
quantised to the nearest grid points (P_d^i, v^l) and the transition probabilities estimated by
maximum likelihood, p̂_{il,j} = m_{il,j} / m_{il} (Eq. 6.5), m_{il,j} counting the steps with
P_d^i → P_d^j at speed v^l.

Rows never visited (m_{il} = 0) are filled by smoothing from their visited neighbours: a
Gaussian-weighted average (width ``smoothing_cells`` grid cells in (P_d, v)) of the neighbours'
rows, each shifted by the P_d-index offset so that what is borrowed is the distribution of the
*change* of demand, the mass falling off the grid collected at its edges. Every row sums to 1.
The same relation gives the next speed for a demand (:func:`next_speed_mps`), so the chain and
the SDP's vehicle model agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splitsearch.errors import ConfigError
from splitsearch.powertrain import cycles

TRAINING_CYCLES = ("WVUCITY", "WVUSUB", "WVUINTER", "UDDSHDV")


def effective_mass_kg(powertrain) -> float:
    """Mass plus the wheels' rotating inertia referred to the road, m + I_w / R_tire²."""
    v = powertrain.vehicle
    return powertrain.mass_kg + v.wheel_inertia_kgm2 / v.wheel_radius_m**2


def step_power_demand_w(powertrain, speed_mps, dt_s: float = 1.0) -> np.ndarray:
    """P_d of each step of a speed trace (module docstring); one value per step (len − 1)."""
    v = np.asarray(speed_mps, dtype=float)
    v0, v1 = v[:-1], v[1:]
    v_mid = 0.5 * (v0 + v1)
    m = effective_mass_kg(powertrain)
    return 0.5 * m * (v1**2 - v0**2) / dt_s + np.asarray(powertrain.road_load_force_n(v_mid)) * v_mid


def next_speed_mps(powertrain, speed_mps, power_demand_w, dt_s: float = 1.0, iterations: int = 4):
    """The speed after a step at demand P_d from speed v: the inverse of :func:`step_power_demand_w`
    (fixed-point on the road load at the mid-step speed), never below 0."""
    v0 = np.asarray(speed_mps, dtype=float)
    p = np.asarray(power_demand_w, dtype=float)
    m = effective_mass_kg(powertrain)
    v1 = v0.copy() * np.ones_like(p)
    for _ in range(iterations):
        v_mid = 0.5 * (v0 + v1)
        road = np.asarray(powertrain.road_load_force_n(v_mid)) * v_mid
        v1 = np.sqrt(np.maximum(v0**2 + 2.0 * dt_s * (p - road) / m, 0.0))
    return v1


def quantise(values, axis) -> np.ndarray:
    """Index of the nearest grid point (values beyond the grid go to its ends)."""
    axis = np.asarray(axis, dtype=float)
    j = np.clip(np.searchsorted(axis, values), 1, len(axis) - 1)
    left = np.asarray(values) - axis[j - 1] < axis[j] - np.asarray(values)
    return np.where(left, j - 1, j)


@dataclass
class MarkovChain:
    """P[l, i, j] = Pr(P_d^j next | P_d^i now, speed v^l), every row summing to 1 (Eq. 6.5)."""

    speed_mps: np.ndarray
    power_demand_w: np.ndarray
    counts: np.ndarray  # m_{il,j}, shape (n_v, n_pd, n_pd)
    probabilities: np.ndarray  # same shape, smoothed
    visited: np.ndarray  # (n_v, n_pd) bool: m_il > 0
    cycles: tuple = ()

    @property
    def n_observations(self) -> int:
        return int(self.counts.sum())


def transition_counts(speed_idx, power_idx, n_v: int, n_pd: int) -> np.ndarray:
    """m_{il,j}: transitions P_d^i → P_d^j while at speed v^l (l the speed at the first step)."""
    counts = np.zeros((n_v, n_pd, n_pd))
    np.add.at(counts, (speed_idx[:-1], power_idx[:-1], power_idx[1:]), 1.0)
    return counts


def smooth_unvisited(counts: np.ndarray, smoothing_cells: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (6.5) for visited rows; unvisited rows from their neighbours (module docstring)."""
    n_v, n_pd, _ = counts.shape
    totals = counts.sum(axis=2)
    visited = totals > 0
    if not visited.any():
        raise ConfigError("Markov chain: the training cycles visit no (power demand, speed) state")
    probs = np.zeros_like(counts)
    probs[visited] = counts[visited] / totals[visited][:, None]
    vl, vi = np.nonzero(visited)
    for l, i in zip(*np.nonzero(~visited)):
        d2 = (vl - l) ** 2 + (vi - i) ** 2
        weights = np.exp(-0.5 * d2 / smoothing_cells**2)
        weights = np.where(d2 <= d2.min() + 4 * smoothing_cells**2, weights, 0.0)  # the nearest visited ring
        row = np.zeros(n_pd)
        for w, ln, in_ in zip(weights, vl, vi):
            if w <= 0:
                continue
            shift = i - in_
            target = np.clip(np.arange(n_pd) + shift, 0, n_pd - 1)
            np.add.at(row, target, w * probs[ln, in_])
        probs[l, i] = row / row.sum()
    return probs, visited


def estimate(powertrain, speed_grid_mps, power_grid_w, cycle_names=TRAINING_CYCLES, dt_s: float = 1.0,
             smoothing_cells: float = 1.5) -> MarkovChain:
    """The chain for this vehicle from the named cycles (each resampled at ``dt_s``)."""
    speed_grid = np.asarray(speed_grid_mps, dtype=float)
    power_grid = np.asarray(power_grid_w, dtype=float)
    counts = np.zeros((len(speed_grid), len(power_grid), len(power_grid)))
    for name in cycle_names:
        trace = cycles.load(name)
        times = trace.time_s[0] + dt_s * np.arange(int(np.floor(trace.duration_s / dt_s + 1e-9)) + 1)
        v = trace.speed_at(times)
        p = step_power_demand_w(powertrain, v, dt_s)
        counts += transition_counts(quantise(v[:-1], speed_grid), quantise(p, power_grid), len(speed_grid), len(power_grid))
    probs, visited = smooth_unvisited(counts, smoothing_cells)
    return MarkovChain(speed_grid, power_grid, counts, probs, visited, tuple(cycle_names))


def training_demand_w(powertrain, cycle_names=TRAINING_CYCLES, dt_s: float = 1.0) -> np.ndarray:
    """Every step's P_d over the training cycles (to size the default power-demand grid)."""
    out = []
    for name in cycle_names:
        trace = cycles.load(name)
        times = trace.time_s[0] + dt_s * np.arange(int(np.floor(trace.duration_s / dt_s + 1e-9)) + 1)
        out.append(step_power_demand_w(powertrain, trace.speed_at(times), dt_s))
    return np.concatenate(out)
