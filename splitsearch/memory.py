"""The memory guard: a run's memory estimated from its grids before anything is allocated.

A screening launch grid or a DDP grid a few decimal places too fine asks for terabytes; numpy then
fails late with ``MemoryError`` or the machine swaps. :func:`check_memory` refuses such a run at
once, naming the estimate and the limit. The limit is ``DEFAULT_SHARE`` of the machine's memory,
or ``SPLITSEARCH_MEMORY_LIMIT_GB`` (the CLI's ``--memory-limit``).

The per-element figures are measured peaks (``tracemalloc`` on the HMMWV: 73 B per drivability
input at one launch sample; 24 B (MG1 torque grid) to 300 B (next_speed) per DDP transition
candidate) rounded up; the DDP's J, V and policy arrays are counted exactly.
"""

from __future__ import annotations

import os

from splitsearch.errors import MemoryLimitError

ENV = "SPLITSEARCH_MEMORY_LIMIT_GB"
DEFAULT_SHARE = 0.5
GB = 1e9
LAUNCH_BYTES_PER_INPUT = 100
DDP_BYTES_PER_CANDIDATE = 320
DDP_STEP_CACHE_ENTRIES = 16  # steps whose transitions the backward pass holds (splitsearch.dp.backward.StepCache)
DDP_CACHE_BYTES_PER_CANDIDATE = 100  # one held step: ~140 B per feasible transition, about 60 % of the candidates feasible, rounded up
PROCESS_BYTES = 0.3e9  # the interpreter, numpy, pandas, numba and the DP's compiled kernels: 208 MB after the imports, measured
GRID_BYTES_PER_POINT = 64  # a grid's values and what is derived from them (magnitudes, sort order, temporaries), float64/int64
SDP_BYTES_PER_CELL = 200  # per (P_d, v, engine power, SOC) of the SDP's tables: 117 B measured (Prius, 0.91 M cells, 314 MB peak), rounded up
ESTIMATE_BYTES_PER_OPTION = 64  # measured peak 25-36 B per (distinct step, option) of the estimator (HMMWV FTP75), rounded up


def machine_memory_bytes() -> int:
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # not a POSIX system: assume 8 GB
        return int(8 * GB)


def memory_limit_bytes() -> tuple[float, str]:
    """(limit in bytes, where it comes from)."""
    text = os.environ.get(ENV, "").strip()
    if text:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not value > 0 or value == float("inf"):
            raise MemoryLimitError(f"{ENV}={text!r}: must be a number of GB > 0")
        return value * GB, f"{ENV} / --memory-limit"
    total = machine_memory_bytes()
    return DEFAULT_SHARE * total, f"{DEFAULT_SHARE:.0%} of this machine's {total / GB:.1f} GB"


def check_memory(estimate_bytes: float, what: str) -> float:
    """Raise :class:`MemoryLimitError` when ``estimate_bytes`` exceeds the limit; return the estimate."""
    limit, source = memory_limit_bytes()
    if estimate_bytes > limit:
        raise MemoryLimitError(
            f"{what} would need about {estimate_bytes / GB:.3g} GB of memory, more than the limit of {limit / GB:.3g} GB "
            f"({source}); use coarser grids, or raise the limit with --memory-limit GB"
        )
    return estimate_bytes


def launch_bytes(n_engine_speeds: int, n_throttles: int, n_mg1_torques: int, workers: int = 1) -> float:
    """Drivability stage: the (engine speed × throttle × MG1 torque) arrays of one launch sample, per worker."""
    return float(n_engine_speeds) * n_throttles * n_mg1_torques * LAUNCH_BYTES_PER_INPUT * max(1, workers)


def ddp_bytes(n_steps: int, n_modes: int, n_states: int, n_soc: int, n_candidates: int, workers: int = 1, grid_points: int = 0) -> float:
    """DDP, per worker process: the process itself, J and V ((N + 1) × states × SOC, float64), the
    policy (N × states × SOC × 4, int16), one step's per-(state, SOC) results, one step's transition
    candidates, the steps held for reuse (Prius HWFET: 0.71 GB estimated, 0.68 GB peak RSS measured;
    HMMWV two-mode FTP75: 0.96 GB against 0.88-0.92 GB), and the grids themselves
    (``grid_points`` over every axis, the unused MG1 torque grid of ``next_speed`` included: a step
    of 1e-6 N·m asked for 600 M points); per worker."""
    cells = float(n_modes) * n_states * n_soc
    tables = 2 * (n_steps + 1) * cells * 8 + n_steps * cells * 4 * 2 + 8 * cells * 8
    held = float(min(n_steps, DDP_STEP_CACHE_ENTRIES)) * n_candidates * DDP_CACHE_BYTES_PER_CANDIDATE
    return (PROCESS_BYTES + tables + float(n_candidates) * DDP_BYTES_PER_CANDIDATE + held + float(grid_points) * GRID_BYTES_PER_POINT) * max(1, workers)


def estimate_bytes(n_distinct_steps: int, n_options: int, workers: int = 1) -> float:
    """Fuel estimator: the option table (distinct steps × options: fuel, current, feasibility) and its
    hulls, per worker."""
    return float(n_distinct_steps) * n_options * ESTIMATE_BYTES_PER_OPTION * max(1, workers)


def sdp_bytes(n_power_demands: int, n_speeds: int, n_engine_powers: int, n_soc: int) -> float:
    """The SDP controller (:mod:`splitsearch.sim.sdp`): the process and its cost, next-SOC and Q tables over
    (P_d, v, engine power, SOC)."""
    return PROCESS_BYTES + float(n_power_demands) * n_speeds * n_engine_powers * n_soc * SDP_BYTES_PER_CELL
