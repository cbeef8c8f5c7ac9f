"""safeopt: certified safe imitation learning.

The tabular layer (:mod:`safeopt.mdp`, :mod:`safeopt.imitation`, :mod:`safeopt.safety`) solves
occupancy-measure LPs with verified certificates; the driving layer (:mod:`safeopt.merge`) trains a
behavioural-cloning policy on NGSIM US-101 merges and compares safety filters closed-loop.
"""

from safeopt.errors import DataError, InfeasibleError, ModelError, SafeoptError, SolverError
from safeopt.mdp import MDP

__version__ = "0.1.0"

__all__ = ["MDP", "SafeoptError", "ModelError", "SolverError", "InfeasibleError", "DataError", "__version__"]
