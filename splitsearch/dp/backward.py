"""The backward pass (thesis Eqs. 5.7-5.8) with a level-set feasibility function beside the cost-to-go.

The mechanical part of a transition does not depend on SOC (:mod:`splitsearch.dp.transitions`);
the battery (Eqs. 2.12-2.13) is broadcast over the SOC grid by one compiled kernel
(:mod:`splitsearch.dp.kernel`). The next state's cost-to-go is interpolated linearly in ω_e and SOC.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splitsearch.dp.kernel import FEASIBLE_TOL, battery_columns, best_transitions, soc_steps
from splitsearch.dp.problem import DPProblem, Grids
from splitsearch.dp.prune import grouped_step, prune_groups
from splitsearch.dp.transitions import StepTransitions, TransitionKind, all_transitions, backward_transitions
from splitsearch.errors import ConfigError
from splitsearch.memory import DDP_STEP_CACHE_ENTRIES
from splitsearch.jit import njit_cached

BIG = 1e9  # cost-to-go of a state with no transition at all (g); finite so that interpolation stays finite
DEAD_VIOLATION = 1e3  # V of a state with no transition (SOC units): any weight on it above 1e-3 is infeasible
VIOLATION_COST_G = 1e5  # J beyond the feasible set rises by this per unit violation (0.003 SOC: 300 g)


@dataclass
class Backward:
    """Cost-to-go J[k] and the level-set violation V[k] over (state, SOC), and the policy.

    Feasibility is carried by V (Elbert, Ebbesen & Guzzella's level-set DP): V_N is the terminal
    constraint's violation, V_k = min over inputs of max(SOC-bound violation, V_{k+1} at the next
    state), in SOC units; a state is feasible where V_k ≤ 0. Because V is continuous and is
    interpolated linearly like J, the feasibility boundary moves by the real SOC change of a step,
    not by whole grid cells: with a large cost marking infeasible states (the usual way) the
    feasible set shrinks by up to a grid cell per step wherever the SOC moves less than a cell.
    """

    cost_to_go: np.ndarray  # (N + 1, n_states, n_soc)
    violation: np.ndarray  # (N + 1, n_states, n_soc): ≤ FEASIBLE_TOL where the cycle can be finished
    policy: np.ndarray  # (N, n_modes·n_states, n_soc, 4): kind, throttle, MG1, next mode; -2 where infeasible
    blocked_step: int | None = None  # the first step evaluated that no input can drive, else the latest step no state can finish from
    blocked_cause: str | None = None
    stats: dict = field(default_factory=dict)  # work done: transitions and (transition, SOC) pairs evaluated, steps evaluated

    def feasible(self, k: int) -> np.ndarray:
        """States (mode·state, SOC) at step k from which the rest of the cycle can be driven."""
        return self.violation[k] <= FEASIBLE_TOL


def terminal_cost(grids: Grids, mode: str, soc_final: float, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """(J_N, V_N) over (state, SOC): Eq. (5.11)'s α (SOC_N − SOC_f)² with no terminal constraint
    (``penalty``), SOC_N within one SOC grid step of SOC_f as a constraint (``hard``, V_N =
    |SOC_N − SOC_f| − step), or neither (``free``)."""
    soc = grids.soc
    zeros = np.zeros_like(soc)
    if mode == "penalty":
        J, V = weight * (soc - soc_final) ** 2, zeros
    elif mode == "hard":
        step = soc[1] - soc[0]
        V = np.abs(soc - soc_final) - step * (1 + 1e-9)
        J = VIOLATION_COST_G * np.maximum(V, 0.0)  # the extension of J beyond the band, as at every step
    elif mode == "free":
        J, V = zeros, zeros
    else:
        raise ConfigError(f"terminal {mode!r}: allowed: penalty, hard, free")
    return np.tile(J, (grids.n_states, 1)), np.tile(V, (grids.n_states, 1))


def soc_step(problem: DPProblem, tr: StepTransitions, soc: np.ndarray):
    """Next SOC (F × S) by Eqs. (2.12)-(2.13) — the physical root I = (V_oc − sqrt(V_oc² − 4PR)) / 2R —
    and the battery-feasibility mask (power limits at the current SOC, next SOC within the grid's range)."""
    soc = np.atleast_1d(np.asarray(soc, dtype=float))
    g = problem.grids.soc
    cols = battery_columns(problem.powertrain.battery, soc)
    nxt, ok = soc_steps(np.ascontiguousarray(tr.battery_power_w, dtype=float), soc, cols, problem.dt_per_capacity)
    return nxt, ok & (nxt >= g[0] - FEASIBLE_TOL) & (nxt <= g[-1] + FEASIBLE_TOL)


def speed_weights(problem: DPProblem, tr: StepTransitions):
    """Rows of J_{k+1} on either side of each transition's next engine speed and the linear weight
    on the upper one; an engine-off destination is its own row; rows are offset by the destination mode.
    Under ``mg1_control = next_speed`` an engine-on destination is a grid speed, its index the
    transition's ``mg1_idx``: its own row (weight 0), the top speed as weight 1 on the last cell —
    what the interpolation gives, read off the index instead of computed from the speed."""
    g = problem.grids
    w = g.engine_speed_radps
    off = ~TransitionKind.ends_on(tr.kind)
    base = 0 if tr.dest_mode is None else tr.dest_mode.astype(np.int64) * g.n_states
    if g.mg1_control == "next_speed":
        i0 = np.minimum(tr.mg1_idx.astype(np.int64), len(w) - 2)
        f = np.where(off, 0.0, (tr.mg1_idx == len(w) - 1).astype(float))
    else:
        a = np.clip((tr.dest_speed - w[0]) / (w[1] - w[0]), 0.0, len(w) - 1.0)
        a = np.where(np.abs(a - np.round(a)) <= 1e-9, np.round(a), a)  # a grid speed (cranking) is exactly its row
        i0 = np.minimum(np.floor(a).astype(np.int64), len(w) - 2)
        f = np.where(off, 0.0, a - i0)
    i1 = np.where(off, g.n_on, i0 + 1) + base
    i0 = np.where(off, g.n_on, i0) + base
    return np.ascontiguousarray(i0, dtype=np.int64), np.ascontiguousarray(i1, dtype=np.int64), np.ascontiguousarray(f, dtype=float)


def kernel_inputs(problem: DPProblem, tr: StepTransitions, src=None) -> tuple:
    """What :func:`best_of_step` hands the kernel for ``tr``: (i0, i1, f) of :func:`speed_weights`,
    the source rows, fuel and battery power, as contiguous arrays."""
    i0, i1, f = speed_weights(problem, tr)
    src = np.ascontiguousarray(tr.src if src is None else src, dtype=np.int64)
    return i0, i1, f, src, np.ascontiguousarray(tr.fuel_g, dtype=float), np.ascontiguousarray(tr.battery_power_w, dtype=float)


def pruning_groups(problem: DPProblem, inputs: tuple, n_states: int) -> tuple:
    """:func:`splitsearch.dp.prune.prune_groups` for kernel inputs (SOC- and J-independent: once per
    evaluated step)."""
    i0, i1, f, src, fuel, power = inputs
    g = problem.grids
    return prune_groups(src, fuel, power, i0, i1, f, g.soc, problem.battery_cols, problem.dt_per_capacity, n_states, n_states)


def best_of_step(problem: DPProblem, tr: StepTransitions, J_next: np.ndarray, V_next: np.ndarray, n_states: int, soc=None, src=None,
                 prune: bool = True, stats: dict | None = None):
    """Eq. (5.8) for one step: per (source state, current SOC) the cost, the first feasible
    transition that attains it (−1: none), its next SOC and the violation V. On the grid SOCs with
    ``prune`` (the backward pass) by :func:`splitsearch.dp.prune.grouped_step`, which skips the pairs
    that provably change no result; otherwise (``prune=False``, or SOCs off the grid: the forward
    pass) by the unpruned kernel :func:`splitsearch.dp.kernel.best_transitions`; bit-identical either
    way. ``stats``: adds the pairs evaluated to its ``"pairs"`` entry."""
    g = problem.grids
    on_grid = soc is None  # the backward pass: the current SOCs are the grid's
    if on_grid:
        soc, cols = g.soc, problem.battery_cols
    else:
        soc = np.atleast_1d(np.asarray(soc, dtype=float))
        cols = battery_columns(problem.powertrain.battery, soc)
    groups = None
    if tr.prepared is not None and src is None:
        inputs, groups = tr.prepared
    else:
        inputs = kernel_inputs(problem, tr, src)
    i0, i1, f, src, fuel, power = inputs
    J_next, V_next = np.ascontiguousarray(J_next), np.ascontiguousarray(V_next)
    if prune and on_grid and len(soc) >= 3:
        if groups is None:
            groups = pruning_groups(problem, inputs, n_states)
        counted = np.zeros(1, dtype=np.int64)
        out = grouped_step(groups, src, fuel, power, i0, i1, f, soc, cols, problem.dt_per_capacity, J_next, V_next, n_states,
                           BIG, DEAD_VIOLATION, VIOLATION_COST_G, counted)
        if stats is not None:
            stats["pairs"] = stats.get("pairs", 0) + int(counted[0])
        return out
    if stats is not None:
        stats["pairs"] = stats.get("pairs", 0) + src.size * len(soc)
    return best_transitions(src, fuel, power, i0, i1, f, soc, cols, problem.dt_per_capacity, g.soc, J_next, V_next, n_states,
                            BIG, DEAD_VIOLATION, VIOLATION_COST_G, True)


@njit_cached()
def policy_of_rows(best_row, kind, throttle_idx, mg1_idx, dest_mode, out):
    """``out[s, j]`` = (kind, throttle, MG1 index, next mode) of transition ``best_row[s, j]`` as int16,
    −2 where there is none (−1)."""
    n_states, n_soc = best_row.shape
    for s in range(n_states):
        for j in range(n_soc):
            r = best_row[s, j]
            if r < 0:
                out[s, j, 0] = out[s, j, 1] = out[s, j, 2] = out[s, j, 3] = -2
            else:
                out[s, j, 0], out[s, j, 1], out[s, j, 2], out[s, j, 3] = kind[r], throttle_idx[r], mg1_idx[r], dest_mode[r]


class StepCache:
    """The SOC-independent transitions of a step depend only on the cycle speeds at its two ends
    (and the thesis's mode rule there): steps that repeat them (FTP75: 335 of 1874 steps stand
    still, 996 distinct steps in all) reuse one evaluation. At most ``limit`` entries are held; when
    one more would not fit, the entry whose next use lies furthest back in the pass is dropped
    (Belady's rule: the order of use is known in advance, so no other rule keeps more hits; FTP75:
    1,392 evaluations for 1,874 steps with 16 entries, 1,371 with 32, 996 with room for all, against
    1,705 when the first 32 repeating steps held their places; HWFET: 605 of 765 with 16). An entry of
    the HMMWV two-mode holds about 84 k transitions, 7 MB with the kernel's inputs, so 16 entries keep
    the solve under 1 GB. ``evaluations`` counts the steps evaluated."""

    def __init__(self, problem: DPProblem, limit: int = DDP_STEP_CACHE_ENTRIES):
        v, rule = problem.speeds_mps, problem.rule_modes
        self.problem, self.limit, self.entries = problem, limit, {}
        self.n_states = problem.grids.n_states * problem.n_modes
        self.keys = [(v[k], v[k + 1]) + ((int(rule[k]), int(rule[k + 1])) if rule is not None else ()) for k in range(problem.n_steps)]
        self.next_use = [None] * problem.n_steps  # the next step (going backwards) with the same key
        last = {}
        for k, key in enumerate(self.keys):
            self.next_use[k] = last.get(key)
            last[key] = k
        self.evaluations = 0

    def transitions(self, k: int) -> StepTransitions:
        key = self.keys[k]
        held = self.entries.pop(key, None)
        if held is None:
            if self.problem.grids.mg1_control == "next_speed":  # the same rows and inputs, assembled compiled
                tr, inputs = backward_transitions(self.problem, k)
            else:
                tr = all_transitions(self.problem, k, detail=False)
                inputs = kernel_inputs(self.problem, tr)  # once per evaluation, not per step
            tr.prepared = (inputs, pruning_groups(self.problem, inputs, self.n_states))
            self.evaluations += 1
        else:
            tr = held[0]
        if self.next_use[k] is not None:
            self.entries[key] = (tr, self.next_use[k])
            if len(self.entries) > self.limit:
                furthest = min(self.entries, key=lambda kk: self.entries[kk][1])
                del self.entries[furthest]
        return tr


def backward_pass(problem: DPProblem, terminal: str = "penalty", soc_final: float = 0.55, weight: float = 1e6, progress=None) -> Backward:
    """Eqs. (5.7)-(5.8) backwards from J_N, with the level-set violation V carrying feasibility
    (see :class:`Backward`); ties go to the first transition in a fixed order."""
    g = problem.grids
    n, n_soc = problem.n_steps, len(g.soc)
    n_states = g.n_states * problem.n_modes  # (mode, engine-speed state) pairs
    J = np.empty((n + 1, n_states, n_soc))
    V = np.empty((n + 1, n_states, n_soc))
    J_N, V_N = terminal_cost(g, terminal, soc_final, weight)
    J[n], V[n] = np.tile(J_N, (problem.n_modes, 1)), np.tile(V_N, (problem.n_modes, 1))
    policy = np.full((n, n_states, n_soc, 4), -2, dtype=np.int16)
    locally_dead = []
    cache = StepCache(problem)
    stats = {"transitions": 0, "pairs": 0}
    for k in range(n - 1, -1, -1):
        if not (V[k + 1] <= FEASIBLE_TOL).any():
            # no state at step k + 1 can finish the cycle, so none before it can: the cycle cannot be
            # followed, and the earlier steps are all dead (their J and V would only say so again)
            # (the first step no input sequence gets past is the forward reachability pass's to find,
            # splitsearch.dp.reachability: scanning the earlier steps for one with no input at all
            # here cost a transition evaluation per step, 15 s of an 18 s pass, and found nothing it does not)
            J[: k + 1], V[: k + 1] = BIG, DEAD_VIOLATION
            break
        tr = cache.transitions(k)
        if tr.src.size == 0:
            J[k], V[k] = BIG, DEAD_VIOLATION
            locally_dead.append(k)
        else:
            stats["transitions"] += tr.src.size
            J[k], best_row, _, V[k] = best_of_step(problem, tr, J[k + 1], V[k + 1], n_states, stats=stats)
            policy_of_rows(best_row, tr.kind, tr.throttle_idx, tr.mg1_idx, tr.dest_mode, policy[k])
        if progress and k % 50 == 0:
            progress((n - k) / n)
    dead = [k for k in range(n) if not (V[k] <= FEASIBLE_TOL).any()]
    # the first evaluated step that no input can drive at all; else the latest step no state can finish from
    blocked = min(locally_dead) if locally_dead else (max(dead) if dead else None)
    cause = None if blocked is None else ("no feasible input" if locally_dead else "no reachable continuation")
    stats["steps_evaluated"] = cache.evaluations
    return Backward(J, V, policy, blocked, cause, stats)

