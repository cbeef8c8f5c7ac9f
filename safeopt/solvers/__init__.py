"""LP backends behind one interface, and certified conic (exponential-cone) programs; every solution
carries a :class:`Certificate` safeopt computed itself, with a :class:`Status` from one vocabulary.

>>> from safeopt.solvers import LinearProgram, solve_lp
>>> sol = solve_lp(LinearProgram(c=[1.0, 2.0], A_eq=[[1.0, 1.0]], b_eq=[1.0]))
>>> round(sol.objective, 6), sol.certificate.gap < 1e-7, sol.status
(1.0, True, <Status.OPTIMAL: 'optimal'>)
"""

from safeopt.solvers.api import (
    AUTO_IPM_MIN_VARIABLES,
    BACKENDS,
    DEFAULT_BACKEND,
    available_backends,
    choose_backend,
    solve_lp,
)
from safeopt.solvers.certification import DEFAULT_TOL, Certificate, certify, check_tol, verified_solution
from safeopt.solvers.conic import ConicProgram, ConicSolution, certify_conic, solve_conic
from safeopt.solvers.lp import LinearProgram, LPSolution
from safeopt.solvers.scaling import rhs_scale
from safeopt.solvers.status import Status

__all__ = [
    "AUTO_IPM_MIN_VARIABLES",
    "BACKENDS",
    "DEFAULT_BACKEND",
    "DEFAULT_TOL",
    "Certificate",
    "ConicProgram",
    "ConicSolution",
    "LPSolution",
    "LinearProgram",
    "Status",
    "available_backends",
    "certify",
    "certify_conic",
    "check_tol",
    "choose_backend",
    "rhs_scale",
    "solve_conic",
    "solve_lp",
    "verified_solution",
]
