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
        A :class:`safeopt.solvers.status.Status` (safeopt's one status vocabulary) saying what went wrong.
    reason:
        The backend's own word (for example Clarabel's ``"InsufficientProgress"``), or safeopt's reason.

    A ``status`` given as a word that is not a :class:`~safeopt.solvers.status.Status` value is kept as
    ``reason`` and the status becomes ``NUMERICAL``.
    """

    def __init__(self, message: str, *, solver: str = "", status="numerical", reason: str = "") -> None:
        from safeopt.solvers.status import Status  # imported here: errors is the bottom layer

        super().__init__(message)
        self.solver = solver
        try:
            self.status = Status(status)
        except ValueError:
            self.status, reason = Status.NUMERICAL, reason or str(status)
        self.reason = reason


class InfeasibleError(SolverError):
    """The program is infeasible (or unbounded); the message states why and what to change."""


class DataError(SafeoptError, ValueError):
    """A data file is missing, malformed, in the wrong units, or fails its checksum."""
