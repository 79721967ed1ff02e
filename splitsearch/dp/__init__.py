"""Deterministic dynamic programming benchmark (thesis section 5.1, Eqs. 5.9-5.12), one module per concern:

- :mod:`~splitsearch.dp.problem` — grids (Table 5.2), the prepared problem, the thesis's mode rule;
- :mod:`~splitsearch.dp.transitions` — the SOC-independent transitions of a step (the step model of
  :mod:`splitsearch.powertrain.step`, checked against Eq. 5.12), engine on/off kinds, synchronous shifts;
- :mod:`~splitsearch.dp.kernel` — the numba-compiled SOC loop (battery Eqs. 2.12-2.13, Eq. 5.8);
- :mod:`~splitsearch.dp.backward` — the backward pass with level-set feasibility;
- :mod:`~splitsearch.dp.forward` — the forward pass (the optimal trajectory);
- :mod:`~splitsearch.dp.audit` — the trajectory's energy balance, Coulomb count and margins;
- :mod:`~splitsearch.dp.diagnosis` — which constraint blocks an infeasible step;
- :mod:`~splitsearch.dp.rule_based` — Table 2.1's rules through the DP's own model (optimality check);
- :mod:`~splitsearch.dp.benchmark` — :func:`solve`, charge sustaining, :class:`DDPResult`.

May import :mod:`splitsearch.sim` (the rule-based controller), :mod:`splitsearch.powertrain`,
:mod:`splitsearch.design` and the base modules (errors, config, units, plotting); never the study layer or the CLI.
"""

from splitsearch.dp.audit import audit_trajectory
from splitsearch.dp.backward import BIG, DEAD_VIOLATION, VIOLATION_COST_G, Backward, backward_pass, terminal_cost
from splitsearch.dp.benchmark import CHARGE_METHODS, TABLE_COLUMNS, DDPBenchmark, DDPResult, solve
from splitsearch.dp.diagnosis import CONSTRAINT_NAMES, diagnose_step
from splitsearch.dp.forward import DPResult, forward_pass
from splitsearch.dp.problem import DPProblem, Grids, thesis_mode_rule
from splitsearch.dp.rule_based import rule_based_trajectory
from splitsearch.dp.transitions import StepTransitions, TransitionKind, all_transitions, stage_transitions

__all__ = [
    "BIG", "CHARGE_METHODS", "TABLE_COLUMNS", "CONSTRAINT_NAMES", "DEAD_VIOLATION", "VIOLATION_COST_G", "Backward", "DDPBenchmark", "DDPResult",
    "DPProblem", "DPResult", "Grids", "StepTransitions", "TransitionKind", "all_transitions", "audit_trajectory", "backward_pass",
    "diagnose_step", "forward_pass", "rule_based_trajectory", "solve", "stage_transitions", "terminal_cost", "thesis_mode_rule",
]
