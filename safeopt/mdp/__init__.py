"""The tabular MDP core: model, planning, occupancy measures and the primal/dual LPs."""

from safeopt.mdp.model import MDP

__all__ = ["MDP"]
