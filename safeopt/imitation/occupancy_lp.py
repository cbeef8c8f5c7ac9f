"""What the imitation LPs share: the scaled flow polytope, the certified solve, and policy extraction.

Scaling. The flow right-hand side is ``(1 - gamma) d0`` (discounted) or ``d0`` (SSP); on an ``N x N``
gridworld its entries are ``~1 / N^2``, far below the solvers' absolute tolerances. Every imitation LP is
positively homogeneous in ``(d0, mu_hat)``: multiplying both by ``scale`` multiplies the optimal ``mu``
and objective by ``scale`` and leaves the duals unchanged. safeopt therefore solves with
``scale = 1 / rhs_scale(b_eq)`` (:func:`safeopt.solvers.rhs_scale`: the largest right-hand side becomes 1)
and divides the answer back; the certificates stored in results are those of the scaled LP.

Policy extraction follows eq. 3.13 (``rule="marginal"``). States whose total occupancy is at most
``1e-9`` times the largest are treated as unvisited and get, in an SSP, the proper policy of
:func:`safeopt.mdp.properness.proper_policy` (so the extracted policy terminates from every state), and
the uniform policy when discounted. The extracted policy is then evaluated exactly: its occupancy is
compared with the LP's ``mu`` (Theorem 3.1.2) and its expected episode length is reported; an SSP
policy that is improper raises :class:`~safeopt.errors.SolverError`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from safeopt.errors import InfeasibleError, ModelError, SolverError
from safeopt.imitation.results import PolicyEvaluation, evaluate_policy
from safeopt.mdp.model import MDP
from safeopt.mdp.occupancy import FlowPolytope, flow_constraints, policy_from_occupancy
from safeopt.solvers import LinearProgram, LPSolution, rhs_scale, solve_lp
from safeopt.solvers.status import Status

__all__ = [
    "ScaledFlow",
    "scaled_flow",
    "certified_solve",
    "check_tolerances",
    "extract_policy",
    "optimal_face",
    "restrict",
    "solve_on_face",
    "TIE_BREAKS",
]

#: Tie-break rules among optimal solutions (see :func:`safeopt.imitation.l1.imitate_l1`).
TIE_BREAKS = ("shortest", "closest", "none")


class ScaledFlow:
    """The flow polytope of ``mdp`` with its right-hand side multiplied by ``scale``."""

    def __init__(self, mdp: MDP) -> None:
        self.flow: FlowPolytope = flow_constraints(mdp)
        self.scale = 1.0 / rhs_scale(self.flow.b_eq)
        self.A_eq = self.flow.A_eq
        self.b_eq = self.flow.b_eq * self.scale
        self.pairs = self.flow.pairs
        self.n = self.flow.n_variables

    def to_full(self, x_scaled) -> np.ndarray:
        """``(S, A)`` measure in the original units from a scaled LP vector."""
        return self.flow.to_full(np.maximum(np.asarray(x_scaled) / self.scale, 0.0))


def scaled_flow(mdp: MDP) -> ScaledFlow:
    """:class:`ScaledFlow` of ``mdp`` (see the module docstring)."""
    return ScaledFlow(mdp)


def certified_solve(lp: LinearProgram, *, backend: str, tol: float, what: str, hint: str, mdp: MDP | None = None,
                    **options) -> LPSolution:
    """:func:`safeopt.solvers.solve_lp` of ``lp`` (any backend, ``"auto"`` included), with the verdict judged.

    Infeasibility is reported with ``what`` (the LP's name) and ``hint`` (what to change). ``mdp``: pass it
    when ``lp`` is feasible whenever the flow polytope of ``mdp`` is nonempty (true of every imitation
    LP). A backend's "infeasible" verdict is then checked on the graph (:func:`judge_on_graph`).
    """
    verdict = None if mdp is None else (lambda lp_, exc: judge_on_graph(lp_, exc, what=what, mdp=mdp))
    return solve_lp(lp, backend=backend, tol=tol, what=what, hint=hint, verdict=verdict, **options)


def judge_on_graph(lp: LinearProgram, exc: InfeasibleError, *, what: str, mdp: MDP) -> SolverError:
    """The error to raise for a backend's infeasible/unbounded verdict ``exc`` on an LP that is feasible
    whenever the flow polytope of ``mdp`` is nonempty (:func:`~safeopt.mdp.properness.doomed_start_states`):
    if the polytope is provably nonempty, and for an "unbounded" verdict also ``lp`` provably bounded
    (``c >= 0``, ``lb >= 0``), the verdict is a numerical failure and a :class:`SolverError` says so;
    otherwise :class:`InfeasibleError` names the states of ``d0`` from which no policy terminates."""
    from safeopt.mdp.properness import _list, doomed_start_states

    doomed = doomed_start_states(mdp)
    if doomed.size:
        return InfeasibleError(
            f"{exc} The flow polytope is empty (proved on the graph): from state(s) {_list(doomed)}, "
            "where d0 has mass, no policy terminates with probability 1 "
            "(safeopt.mdp.properness.almost_sure_termination). Move d0 off them or add transitions towards a "
            "terminal state.", solver=exc.solver, status=exc.status, reason=exc.reason)
    unbounded = exc.status == Status.UNBOUNDED
    if unbounded and not (np.all(lp.c >= 0) and np.all(lp.lb >= 0)):
        return exc
    proof = ("a proper policy exists from every state of d0's support, so the flow polytope is nonempty and "
             "this LP is feasible" + ("; its objective is >= 0, so it is bounded" if unbounded else ""))
    return SolverError(
        f"{what}: {exc.solver} reported the LP {'unbounded' if unbounded else 'infeasible'} (status "
        f"{exc.reason}), which is false: {proof} (checked on the transition graph). This is a numerical "
        "failure of the backend, usually from badly scaled input (mu_hat or features many orders of magnitude "
        "from the occupancy scale of d0, see safeopt.imitation.empirical.flow_scale). Rescale the input or try another "
        "backend.", solver=exc.solver, status=Status.NUMERICAL, reason=exc.reason)


def check_tolerances(tol, face_tol, tie_tol) -> tuple[float, float, float]:
    """The imitation LPs' ``(tol, face_tol, tie_tol)`` as floats; :class:`ModelError` unless ``tol`` and
    ``tie_tol`` are finite and ``> 0`` and ``face_tol`` finite and ``>= 0``."""
    from safeopt.solvers.certification import check_tol

    return check_tol(tol), check_tol(face_tol, "face_tol", allow_zero=True), check_tol(tie_tol, "tie_tol")


def default_tie_break(mdp: MDP, tie_break: str | None) -> str:
    """``"shortest"`` for an SSP, ``"closest"`` when discounted (where ``sum(mu) = 1`` is constant)."""
    if tie_break is None:
        return "shortest" if mdp.is_episodic else "closest"
    if tie_break not in TIE_BREAKS:
        raise ModelError(f"tie_break must be one of {', '.join(TIE_BREAKS)} or None; got {tie_break!r}.")
    if tie_break == "shortest" and not mdp.is_episodic:
        raise ModelError(
            "tie_break='shortest' minimises the expected episode length, which is constant (sum(mu) = 1) "
            "in a discounted MDP; use 'closest' or 'none'."
        )
    return tie_break


def face_slack(optimum_scaled: float, rhs_scaled: np.ndarray, face_tol: float) -> float:
    """Allowed excess over the first LP's optimum when the tie-break LP searches its optimal face
    (scaled units): ``face_tol * (1 + optimum + mean |rhs|)``, a few orders above solver accuracy."""
    return float(face_tol * (1.0 + abs(optimum_scaled) + float(np.mean(np.abs(rhs_scaled)))))


def optimal_face(lp: LinearProgram, sol: LPSolution, *,
                 floor: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What complementary slackness pins on the whole optimal face of ``lp``.

    For ANY optimal dual ``(y, r)``, every optimal ``x`` has ``(x_j - lb_j) r_j = 0`` where ``r_j > 0``,
    ``(ub_j - x_j) r_j = 0`` where ``r_j < 0`` and ``(b_ub - A_ub x)_i y_ub_i = 0``; with those variables
    fixed and those rows made equalities, every feasible point is optimal (its objective equals the dual
    objective). A variable (row) counts as pinned when its dual clearly dominates its distance to the
    bound (``|dual| > max(floor, distance)``, the interior-point indicator); ambiguous ones stay free,
    which only enlarges the set searched. ``floor`` (default ``1e-9``): raise it above the dual's own error
    (for a vertex with nearly optimal duals, a multiple of their dual infeasibility) so that actions tied
    at the optimum are not pinned by that error.

    Returns ``(fixed, x_fixed, tight)``: a boolean ``(n,)`` mask, the ``(n,)`` bound values (where fixed)
    and a boolean ``(m_ub,)`` mask of the inequality rows that hold with equality on the face.
    """
    x, r = sol.x, sol.reduced_costs
    to_lb = np.isfinite(lp.lb) & (r > np.maximum(floor, x - lp.lb))
    to_ub = np.isfinite(lp.ub) & (-r > np.maximum(floor, lp.ub - x)) & ~to_lb
    x_fixed = np.zeros(lp.n)
    x_fixed[to_lb] = lp.lb[to_lb]
    x_fixed[to_ub] = lp.ub[to_ub]
    tight = sol.y_ub > np.maximum(floor, lp.b_ub - lp.A_ub @ x) if lp.m_ub else np.zeros(0, dtype=bool)
    return to_lb | to_ub, x_fixed, tight


def restrict(lp: LinearProgram, fixed: np.ndarray, x_fixed: np.ndarray, c=None, tight=None) -> LinearProgram:
    """``lp`` (or its constraints with objective ``c``) over the free variables, the fixed ones moved to
    the right-hand sides and the ``tight`` inequality rows turned into equalities."""
    free = ~fixed
    c = lp.c if c is None else np.asarray(c, dtype=float)
    xf = np.where(fixed, x_fixed, 0.0)
    tight = np.zeros(lp.m_ub, dtype=bool) if tight is None else tight
    A_eq = sp.vstack([lp.A_eq, lp.A_ub[tight]], format="csr")[:, free]
    b_eq = np.concatenate([lp.b_eq, lp.b_ub[tight]]) - sp.vstack([lp.A_eq, lp.A_ub[tight]]) @ xf
    kw = {}
    if A_eq.shape[0]:
        kw.update(A_eq=A_eq, b_eq=b_eq)
    if (~tight).any():
        kw.update(A_ub=lp.A_ub[~tight][:, free], b_ub=lp.b_ub[~tight] - lp.A_ub[~tight] @ xf)
    return LinearProgram(c[free], lb=lp.lb[free], ub=lp.ub[free], **kw)


def solve_on_face(
    lp: LinearProgram,
    optimum: float,
    fixed: np.ndarray,
    x_fixed: np.ndarray,
    c2: np.ndarray,
    *,
    tight: np.ndarray | None = None,
    slack: float,
    backend: str,
    tol: float,
    what: str,
    hint: str,
    mdp: MDP | None = None,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    **options,
) -> tuple[np.ndarray, LPSolution]:
    """The tie-break LP: minimise ``c2 . x`` over the optimal face of ``lp``; returns ``(x, solution)``.

    ``lp.c`` is the first objective (in ``lp``'s variables) and ``optimum`` its optimal value. The face
    is given by the pinned variables ``fixed``/``x_fixed`` and ``tight`` rows (:func:`optimal_face`),
    which yields a well-conditioned LP in fewer variables; the row ``lp.c . x <= optimum + slack`` is
    added to it as a guard against a wrongly pinned variable (on the face it is nearly inactive, so
    unlike the bare slab it does not make the LP thin). Only if that LP fails is the slab
    ``lp.c . x <= optimum + slack`` solved over all variables; ``mdp`` is passed to its
    :func:`certified_solve` (the slab holds the first LP's optimum, so an "infeasible" verdict is judged).

    On the ``"ipm"`` backend the face LP stops at ``tol / 10`` (the method's default stops at
    ``min(tol / 10, 1e-6)``; ``tol`` is the tie-break's ``tie_tol``, 1e-4 by default) and its point is then
    polished onto the constraints (:func:`safeopt.solvers.ipm_backend.solve`, ``polish``), so the returned
    ``x`` is primal feasible to round-off and optimal for ``c2`` to about ``tol / 10``. ``start = (x, y_eq)``:
    an optional warm start for it, in ``lp``'s variables ``(n,)`` and equality rows ``(m_eq,)`` (a point of the
    face, such as the first LP's, and a guess of the tie-break's duals on those rows; the other rows start
    at 0). Other backends ignore both.
    """
    cap = optimum + slack
    face = restrict(lp, fixed, x_fixed, c2, tight)
    # the cap row keeps the first objective within slack even if a variable was pinned wrongly; on the
    # face it is (nearly) inactive, so unlike the bare slab it does not make the LP thin
    xf = np.where(fixed, x_fixed, 0.0)
    cap_row = sp.csr_matrix(lp.c[~fixed][None, :])
    A_ub = cap_row if face.m_ub == 0 else sp.vstack([face.A_ub, cap_row], format="csr")
    b_ub = np.append(face.b_ub, cap - float(lp.c @ xf))
    face = LinearProgram(face.c, A_eq=face.A_eq if face.m_eq else None, b_eq=face.b_eq if face.m_eq else None,
                         A_ub=A_ub, b_ub=b_ub, lb=face.lb, ub=face.ub)
    early = dict(inner_tol=tol / 10.0, polish=True)
    on_face, on_slab = dict(early), dict(early)
    if start is not None:
        x0, y0 = start
        on_face["start"] = (x0[~fixed], np.concatenate([y0, np.zeros(face.m_eq - y0.size)]), np.zeros(face.m_ub))
        on_slab["start"] = (x0, y0, np.zeros(lp.m_ub + 1))
    try:  # no mdp: may fall back
        sol = certified_solve(face, backend=backend, tol=tol, what=what, hint=hint, ipm_options=on_face, **options)
    except SolverError:
        sol = None
    if sol is not None:
        x = xf.copy()
        x[~fixed] = sol.x
        if float(lp.c @ x) <= cap * (1 + 1e-9) + 1e-12:
            return x, sol
    row = sp.csr_matrix(lp.c[None, :]) if lp.m_ub == 0 else sp.vstack([lp.A_ub, lp.c[None, :]], format="csr")
    slab = LinearProgram(c2, A_eq=lp.A_eq if lp.m_eq else None, b_eq=lp.b_eq if lp.m_eq else None,
                         A_ub=row, b_ub=np.append(lp.b_ub, cap), lb=lp.lb, ub=lp.ub)
    sol = certified_solve(slab, backend=backend, tol=tol, what=what, hint=hint, mdp=mdp, ipm_options=on_slab,
                          **options)
    return sol.x, sol


def extract_policy(mdp: MDP, mu: np.ndarray) -> tuple[np.ndarray, PolicyEvaluation, float]:
    """The marginal policy of ``mu`` (eq. 3.13), its exact evaluation and ``||occupancy - mu||_1``.

    Raises
    ------
    SolverError
        If the extracted SSP policy is improper (see the module docstring).
    """
    totals = mu.sum(axis=1)
    atol = 1e-9 * float(np.max(totals, initial=0.0))
    fill = None
    if mdp.is_episodic:
        from safeopt.mdp.properness import proper_policy

        fill = proper_policy(mdp)
    pi = policy_from_occupancy(mdp, mu, rule="marginal", atol=atol, fill=fill)
    try:
        ev = evaluate_policy(mdp, pi)
    except ModelError as exc:
        raise SolverError(
            f"the policy extracted from the LP's occupancy measure is improper ({exc}); the LP solution is "
            "not the occupancy of a proper policy. Use tie_break='shortest' or another backend.",
            solver="extraction", status=Status.NUMERICAL, reason="improper policy",
        ) from exc
    return pi, ev, float(np.abs(ev.mu - mu).sum())
