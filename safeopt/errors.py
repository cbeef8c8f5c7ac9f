"""The one exception hierarchy of safeopt.

Every error that a user can trigger is one of these. Solver and library exceptions are caught at the
boundary and re-raised as a :class:`SolverError` (or :class:`InfeasibleError`), so no backend detail
leaks into user code::

    SafeoptError
    ├── ModelError        an invalid MDP, policy, feature matrix or parameter
    ├── SolverError       a solver did not reach a verified optimum (carries solver and status)
    │   └── InfeasibleError   the program has no feasible point (or is unbounded), with the reason
    └── DataError         a data file is missing, malformed or fails its checksum
"""

from __future__ import annotations

__all__ = ["SafeoptError", "ModelError", "SolverError", "InfeasibleError", "DataError"]


class SafeoptError(Exception):
    """Base class of every exception raised by safeopt."""


class ModelError(SafeoptError, ValueError):
    """An invalid model or argument: wrong shape, NaN, non-stochastic rows, bad parameter."""


class SolverError(SafeoptError, RuntimeError):
    """A solver did not return a verified optimal solution.

    Attributes
    ----------
    solver:
        Name of the backend (for example ``"clarabel"``).
    status:
        The backend's own status word, or safeopt's reason when its certificate check failed.
    """

    def __init__(self, message: str, *, solver: str = "", status: str = "") -> None:
        super().__init__(message)
        self.solver = solver
        self.status = status


class InfeasibleError(SolverError):
    """The program is infeasible (or unbounded); the message states why and what to change."""


class DataError(SafeoptError, ValueError):
    """A data file is missing, malformed, in the wrong units, or fails its checksum."""
