"""safeopt: certified safe imitation learning.

The tabular layer (:mod:`safeopt.mdp`, :mod:`safeopt.imitation`, :mod:`safeopt.safety`) solves
occupancy-measure LPs with verified certificates; the driving layer (:mod:`safeopt.merge`) trains a
behavioural-cloning policy on NGSIM US-101 merges and compares safety filters closed-loop. The most
used names are re-exported here; everything else lives in its subpackage.
"""

from safeopt.envs import GridWorld, GridWorldEnv
from safeopt.errors import DataError, InfeasibleError, ModelError, SafeoptError, SolverError
from safeopt.imitation import (
    Trajectory,
    distribution_matching,
    empirical_occupancy,
    imitate_l1,
    lpal,
    max_margin,
    maxent_irl,
    sample_trajectories,
)
from safeopt.mdp import (
    MDP,
    flow_constraints,
    occupancy,
    policy_evaluation,
    policy_from_occupancy,
    policy_iteration,
    solve_dual_lp,
    solve_primal_lp,
    value_iteration,
)
from safeopt.safety import (
    SafetyReport,
    reach_probability,
    safe_imitation_lp,
    safe_policy,
    safety_report,
    switching_policy,
    unsafe_states,
)
from safeopt.solvers import LinearProgram, solve_lp

__version__ = "0.1.0"

__all__ = [
    "MDP",
    "DataError",
    "GridWorld",
    "GridWorldEnv",
    "InfeasibleError",
    "LinearProgram",
    "ModelError",
    "SafeoptError",
    "SafetyReport",
    "SolverError",
    "Trajectory",
    "__version__",
    "safety_report",
    "distribution_matching",
    "empirical_occupancy",
    "flow_constraints",
    "imitate_l1",
    "lpal",
    "max_margin",
    "maxent_irl",
    "occupancy",
    "policy_evaluation",
    "policy_from_occupancy",
    "policy_iteration",
    "reach_probability",
    "safe_imitation_lp",
    "safe_policy",
    "sample_trajectories",
    "solve_dual_lp",
    "solve_lp",
    "solve_primal_lp",
    "switching_policy",
    "unsafe_states",
    "value_iteration",
]
