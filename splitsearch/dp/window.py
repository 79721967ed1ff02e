"""A path effect that is physics after all: a window of steps that no sequence of operating points drives.

The single-step verdict (:mod:`splitsearch.dp.capability`) calls a blocked step a **path** effect when
the fine search delivers its demand only from states that no path reaches by then. That can still
be physics, over several steps: the HMMWV's GM two-mode at 30 kW on FTP75 cannot drive step 192 in
mode 2 (physical there), so every path is in mode 1 after it, and mode 1's MG2 is over its top speed
by step 217; unless some sequence shifts back into mode 2 in between, no input of any resolution
gets past step 217.

:func:`window_proof` settles that with a **viability sweep** backwards from the blocked step
k_b over the fine search's lattice:

* V_{k_b+1} is every state; V_k is the set of (mode, engine state) at step k from which some
  operating point of the fine search drives step k, within every limit the DP applies, to a state
  of V_{k+1}: the engine speeds every 5 rpm over the engine map's whole range (the DP's grid
  speeds among them), the engine's acceleration every DP grid step per step length (so that every
  engine-speed move of the DP is one of the sweep's), throttle every 1 % and at the DP's own
  throttles, the MG torques solved
  at their limits or scanned every 1 % of their peak; a synchronous shift at the step's end where
  the DP allows one (the joined MG within the DP's shift tolerance), the thesis's mode rule where
  the DP follows it; the engine-off state where the DP has it.
* It relaxes everything else: any SOC (battery power within the battery's limits anywhere in the
  SOC grid's range, the battery's energy unbounded), **any** state at the window's start, and an
  end speed between two lattice speeds continuing from either.
* The first k (going back from k_b) with V_k empty proves the block physical: from any state at
  step k, no sequence of operating points drives steps k..k_b. The sweep gives up after
  :data:`MAX_WINDOW_STEPS` steps (the block stays a path effect: not shown to be physics).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from splitsearch.dp.capability import SearchResolution, engine_pairs, search_locked, search_pairs, speed_lattice
from splitsearch.dp.problem import DPProblem
from splitsearch.dp.reachability import soc_window_power_bounds
from splitsearch.units import RPM_PER_RADPS

MAX_WINDOW_STEPS = 40  # steps the sweep goes back from the blocked step before it gives up
SPEED_TOL_RADPS = 1e-6  # an end speed this close to a lattice speed is that speed


@dataclass
class WindowProof:
    """The window [start_step, end_step] that no sequence of the sweep's operating points drives, from any state at its start."""

    start_step: int
    end_step: int
    viable_from: dict  # per mode ("1", "2"): the earliest step of the window with a viable state in that mode (None: none)
    resolution: dict  # the lattice: engine speed (rpm), engine acceleration (rpm/s), throttle, MG torque fraction
    elapsed_s: float

    def to_dict(self) -> dict:
        return asdict(self)

    def text(self) -> str:
        res = self.resolution
        return (f"physical over steps {self.start_step}-{self.end_step}: from any engine state, in any mode, at step {self.start_step} no "
                f"sequence of operating points within every limit drives the cycle past step {self.end_step} (viability sweep over the fine "
                f"search: engine speed every {res['engine_speed_rpm']:g} rpm, acceleration every {res['engine_accel_rpm_per_s']:g} rpm/s, "
                f"throttle every {res['throttle_step']:.0%} and at the DP's own, MG torques every {res['mg_torque_fraction']:.0%} of peak, at any SOC)")


def window_resolution(problem: DPProblem, res: SearchResolution) -> SearchResolution:
    """``res`` with the engine acceleration at most the DP's grid step per step length (rpm/s), so that every grid move is on the lattice."""
    w = problem.grids.engine_speed_radps
    grid_step = float(w[1] - w[0]) * RPM_PER_RADPS / problem.dt_s if w.size > 1 else res.engine_accel_rpm_per_s
    return replace(res, engine_accel_rpm_per_s=min(res.engine_accel_rpm_per_s, grid_step))


def _neighbours(lattice: np.ndarray, w: np.ndarray):
    """Lattice indices (lower, upper) around each speed ``w`` (both the same where ``w`` is a lattice speed)."""
    hi = np.clip(np.searchsorted(lattice, w - SPEED_TOL_RADPS), 0, lattice.size - 1)
    exact = np.abs(lattice[hi] - w) <= SPEED_TOL_RADPS
    lo = np.where(exact, hi, np.clip(hi - 1, 0, lattice.size - 1))
    return lo, hi


def _ends(problem: DPProblem, k: int, lattice: np.ndarray, v_on, v_off):
    """Per mode the states at the end of step k (before a shift) from which V_{k+1} is reached:
    the state itself, or the other mode's after a synchronous shift, or the rule's mode."""
    n = problem.n_modes
    if problem.rule_modes is not None:
        r = int(problem.rule_modes[k + 1])
        return [v_on[r].copy() for _ in range(n)], [bool(v_off[r]) for _ in range(n)]
    end_on, end_off = [v_on[m].copy() for m in range(n)], [bool(v_off[m]) for m in range(n)]
    if problem.join_mg is not None and n == 2:
        w_out = problem.powertrain.output_speed_radps(problem.speeds_mps[k + 1])
        tol = problem.shift_tolerance_radps
        for m in range(2):
            sync_on = np.abs(problem.modes[m].joined_mg_speed(problem.join_mg, lattice, w_out)) <= tol
            sync_off = abs(float(problem.modes[m].joined_mg_speed(problem.join_mg, 0.0, w_out))) <= tol
            end_on[m] |= sync_on & v_on[1 - m]
            end_off[m] = end_off[m] or (sync_off and bool(v_off[1 - m]))
    return end_on, end_off


def viable_states(problem: DPProblem, k: int, lattice: np.ndarray, pairs, v_on, v_off, res: SearchResolution, p_bounds):
    """(V_k on the lattice per mode, V_k's engine-off state per mode) from V_{k+1} (module docstring).
    Only the pairs whose end is viable are searched."""
    n = problem.n_modes
    end_on, end_off = _ends(problem, k, lattice, v_on, v_off)
    new_on, new_off = [np.zeros(lattice.size, bool) for _ in range(n)], [False] * n
    modes = [int(problem.rule_modes[k])] if problem.rule_modes is not None else range(n)
    for m in modes:
        for kind, w0, w1 in pairs:
            if kind == "on" or kind == "crank":
                lo, hi = _neighbours(lattice, w1)
                sel = np.flatnonzero(end_on[m][lo] | end_on[m][hi])
            else:  # stopping: ends off
                sel = np.arange(w0.size) if end_off[m] else np.zeros(0, int)
            if not sel.size:
                continue
            c = search_pairs(problem, m, kind, w0[sel], w1[sel], p_bounds, res, k)
            ok = c.surplus_nm >= 0.0
            if kind == "crank":
                new_off[m] = new_off[m] or bool(ok.any())
            else:
                lo0, hi0 = _neighbours(lattice, w0[sel][ok])
                new_on[m][lo0] = True
                new_on[m][hi0] = True
        if problem.grids.engine_off and end_off[m] and not new_off[m]:
            new_off[m] = bool((search_locked(problem, m, p_bounds, res, k).surplus_nm >= 0.0).any())
    return new_on, new_off


def window_proof(problem: DPProblem, blocked_step: int, res: SearchResolution | None = None,
                 max_steps: int = MAX_WINDOW_STEPS) -> WindowProof | None:
    """The shortest window ending at ``blocked_step`` that no sequence drives from any state at its
    start (module docstring), or None where the sweep finds a viable state at every step of the
    last ``max_steps`` (the block is then not shown to be physics)."""
    start = time.perf_counter()
    res = window_resolution(problem, res or SearchResolution())
    g, n = problem.grids, problem.n_modes
    lattice = speed_lattice(problem, res)
    pairs = engine_pairs(problem, res)
    p_bounds = soc_window_power_bounds(problem)
    v_on, v_off = [np.ones(lattice.size, bool) for _ in range(n)], [bool(g.engine_off)] * n
    viable_from = {str(m + 1): None for m in range(n)}
    for k in range(blocked_step, max(-1, blocked_step - max_steps), -1):
        v_on, v_off = viable_states(problem, k, lattice, pairs, v_on, v_off, res, p_bounds)
        alive = [bool(v_on[m].any() or v_off[m]) for m in range(n)]
        for m in range(n):
            if alive[m]:
                viable_from[str(m + 1)] = k
        if not any(alive):
            return WindowProof(start_step=k, end_step=blocked_step, viable_from=viable_from,
                               resolution={key: round(v, 9) for key, v in asdict(res).items()},
                               elapsed_s=round(time.perf_counter() - start, 2))
    return None
