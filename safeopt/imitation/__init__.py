"""Imitation by occupancy matching (thesis chapters 3-4): demonstrations, empirical occupancy, the l1
minimax LP and distribution matching, LPAL, max-margin, MaxEnt IRL (gradient and exact conic), tabular
GAIL and tabular behavioural cloning.

Data flows one way: ``MDP -> demonstrations -> empirical occupancy -> imitation LP -> policy``.
"""

from safeopt.imitation.bc_tabular import behavioral_cloning_tabular
from safeopt.imitation.causal_entropy import GAILResult, MCEResult, causal_entropy, js_divergence
from safeopt.imitation.empirical import (
    check_occupancy,
    demonstration_occupancy,
    empirical_feature_expectations,
    empirical_occupancy,
)
from safeopt.imitation.features import (
    coordinate_features,
    feature_expectations,
    feature_matrix,
    identity_features,
    random_features,
    state_features,
)
from safeopt.imitation.gail import gail_tabular
from safeopt.imitation.l1 import distribution_matching, imitate_l1, inner_maximiser
from safeopt.imitation.lpal import lpal
from safeopt.imitation.max_margin import max_margin, project_onto_hull
from safeopt.imitation.maxent import maxent_irl
from safeopt.imitation.mce_convex import mce_irl_convex
from safeopt.imitation.results import (
    ImitationResult,
    L1Result,
    LPALResult,
    MaxEntResult,
    MaxMarginResult,
    TabularBCResult,
    evaluate_policy,
    policy_value,
)
from safeopt.imitation.soft import SoftSolution, soft_occupancy, soft_policy, soft_value_iteration
from safeopt.imitation.trajectories import Trajectory, check_trajectories, sample_trajectories

__all__ = [
    "TabularBCResult",
    "GAILResult",
    "MCEResult",
    "SoftSolution",
    "ImitationResult",
    "L1Result",
    "LPALResult",
    "MaxEntResult",
    "MaxMarginResult",
    "Trajectory",
    "behavioral_cloning_tabular",
    "causal_entropy",
    "check_occupancy",
    "check_trajectories",
    "coordinate_features",
    "demonstration_occupancy",
    "distribution_matching",
    "empirical_feature_expectations",
    "empirical_occupancy",
    "evaluate_policy",
    "feature_expectations",
    "feature_matrix",
    "gail_tabular",
    "identity_features",
    "imitate_l1",
    "inner_maximiser",
    "js_divergence",
    "lpal",
    "max_margin",
    "maxent_irl",
    "mce_irl_convex",
    "policy_value",
    "project_onto_hull",
    "random_features",
    "sample_trajectories",
    "soft_occupancy",
    "soft_policy",
    "soft_value_iteration",
    "state_features",
]
