"""The exact solver of the two-variable QP ``min (a - a0)^T W (a - a0) s.t. G a <= h`` (the merge filter's QP).

- :func:`solve_qp2_batch`: n instances at once, vectorised (what the filters call);
- :func:`solve_qp2`: one instance (daqp behind safeopt's certificate, or the exact solver);
- :func:`qp2_residuals`: the certificate, recomputed from (a, lambda) alone;
- :class:`QPBatchSolution`, :class:`QP2Solution`: answers that carry their certificate (statuses of
  :class:`~safeopt.solvers.status.Status`).

Theory and tolerances: docs/qp_filter.md, sections 6 and 7.
"""

from safeopt.solvers.qp2.batch import conditioning, solve_qp2_batch
from safeopt.solvers.qp2.instances import random_qp2_instances
from safeopt.solvers.qp2.residuals import qp2_residuals
from safeopt.solvers.qp2.scalar import ENGINES, solve_qp2
from safeopt.solvers.qp2.solution import (
    ACCEPT_TOL,
    COND_FACTOR,
    QP2Solution,
    QPBatchSolution,
    acceptance_tolerance,
)

__all__ = [
    "ACCEPT_TOL",
    "COND_FACTOR",
    "ENGINES",
    "QP2Solution",
    "QPBatchSolution",
    "acceptance_tolerance",
    "conditioning",
    "qp2_residuals",
    "random_qp2_instances",
    "solve_qp2",
    "solve_qp2_batch",
]
