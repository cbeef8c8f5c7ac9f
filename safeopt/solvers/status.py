"""safeopt's one status vocabulary: :class:`Status`, for every LP, QP and conic solve.

Each backend module keeps a ``STATUS_MAP`` from its native codes to :class:`Status` (in the style of
cvxpy's per-solver maps); the backend's own word is kept beside it as ``reason`` (in a
:class:`~safeopt.solvers.certification.Certificate` or a :class:`~safeopt.errors.SolverError`), never as a
second vocabulary.

A :class:`Status` is a ``str`` (``Status.OPTIMAL == "optimal"``), so it prints, compares and goes into
JSON as its word. Vectorised code (the batch QP solver) stores :attr:`Status.code` in ``int8`` arrays;
:func:`status_of_code` turns one back.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

__all__ = ["Status", "status_of_code"]


class Status(str, Enum):
    """What a solve established (the same word for LP, QP and conic programs).

    ``OPTIMAL``: an optimum, accepted by safeopt's certificate; ``INFEASIBLE``: the backend proved no
    feasible point (a Farkas certificate, for the QP); ``UNBOUNDED``: the objective is unbounded (the dual
    is infeasible); ``MAX_ITER``: the iteration limit was hit; ``NUMERICAL``: no verdict (a numerical
    failure, a stall, a crash, a non-finite iterate); ``CERTIFICATE_FAILED``: the backend said optimal
    but safeopt's recomputed residuals exceed the tolerance; ``UNSUPPORTED``: the backend cannot take
    this program or option (not installed, unknown name, infinite lower bounds for ``"ipm"``).
    """

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    NUMERICAL = "numerical"
    UNBOUNDED = "unbounded"
    MAX_ITER = "max_iter"
    CERTIFICATE_FAILED = "certificate_failed"
    UNSUPPORTED = "unsupported"

    def __str__(self) -> str:
        return self.value

    @property
    def code(self) -> int:
        """The ``int8`` code of this status in vectorised arrays (its position in :class:`Status`)."""
        return _CODES[self]


_ORDER = tuple(Status)
_CODES = {s: i for i, s in enumerate(_ORDER)}


def status_of_code(code) -> Status:
    """The :class:`Status` stored as ``code`` (:attr:`Status.code`) in a vectorised array."""
    return _ORDER[int(np.asarray(code))]
