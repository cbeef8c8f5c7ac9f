"""Safety on tabular MDPs (thesis 4.2-4.3): reach probabilities, unsafe sets, the artificial-reward safe
policy, the switching policy, per-policy safety certificates and the safety-constrained imitation LP.

>>> import numpy as np
>>> from safeopt.envs.gridworld import GridWorld
>>> from safeopt.safety import reach_probability, unsafe_states
>>> g = GridWorld(5, 5)
>>> mdp = g.to_mdp(g.random_reward(np.random.default_rng(0)))
>>> r = reach_probability(mdp, g.forbidden_mask, mode="min")
>>> bool(r.bound < 1e-10)
True
>>> unsafe_states(mdp, g.forbidden_mask, 0.05, definition="reach").states.tolist()
[3, 4, 9]
"""

from safeopt.safety.artificial import DEFAULT_ALPHA, SafePolicy, artificial_reward, safe_policy
from safeopt.safety.forbidden import check_delta, state_mask
from safeopt.safety.reach import ReachResult, avoid_forever_states, end_component_states, reach_probability
from safeopt.safety.report import SafetyReport, safety_report
from safeopt.safety.safe_lp import SafeImitationResult, safe_imitation_lp, safety_row
from safeopt.safety.switching import (
    ImprovementCheck,
    certified_switching_policy,
    improvement_condition,
    switching_policy,
)
from safeopt.safety.unsafe import UnsafeSet, one_step_probability, unsafe_states

__all__ = [
    "DEFAULT_ALPHA",
    "ImprovementCheck",
    "ReachResult",
    "SafeImitationResult",
    "SafePolicy",
    "SafetyReport",
    "UnsafeSet",
    "artificial_reward",
    "avoid_forever_states",
    "certified_switching_policy",
    "safety_report",
    "check_delta",
    "end_component_states",
    "improvement_condition",
    "one_step_probability",
    "reach_probability",
    "safe_imitation_lp",
    "safe_policy",
    "safety_row",
    "state_mask",
    "switching_policy",
    "unsafe_states",
]
