"""The LP layer: reference problems on every backend, certificates, and honest failures."""

import numpy as np
import pytest
import scipy.sparse as sp

from safeopt import InfeasibleError, ModelError, SolverError
from safeopt.solvers import BACKENDS, LinearProgram, available_backends, certify, solve_lp
from safeopt.solvers.backend_answer import BackendAnswer
from safeopt.solvers.status import Status

ALL = available_backends()
#: backends that take any LP and prove infeasibility; "ipm" needs finite lower bounds and cannot
GENERAL = [b for b in ALL if b != "ipm"]


def check_kkt(lp, sol, tol=1e-7):
    """Optimality conditions checked directly, not only objective values."""
    x = sol.x
    assert np.max(np.abs(lp.A_eq @ x - lp.b_eq), initial=0) <= tol * (1 + np.abs(lp.b_eq).max(initial=0))
    assert np.max(lp.A_ub @ x - lp.b_ub, initial=0) <= tol * (1 + np.abs(lp.b_ub).max(initial=0))
    assert np.all(x >= lp.lb - tol) and np.all(x <= lp.ub + tol)
    assert np.all(sol.y_ub >= -tol)
    r = lp.c + lp.A_eq.T @ sol.y_eq + lp.A_ub.T @ sol.y_ub
    np.testing.assert_allclose(r, sol.reduced_costs, atol=1e-12)
    # complementary slackness: y_ub > 0 only on active rows; r > 0 only at lower bounds
    slack = lp.b_ub - lp.A_ub @ x
    assert np.all(np.abs(sol.y_ub * slack) <= 1e-6)
    at_lb = np.where(np.isfinite(lp.lb), x - lp.lb, np.inf)
    assert np.all(np.abs(np.maximum(r, 0) * np.minimum(at_lb, 1e6)) <= 1e-6)


def reference_problems():
    rng = np.random.default_rng(7)
    yield "box", LinearProgram(c=[1.0, 2.0, -1.0], A_eq=[[1.0, 1.0, 1.0]], b_eq=[1.0], A_ub=[[0, 0, 1.0]],
                               b_ub=[0.5], ub=[np.inf, np.inf, 0.7]), 0.0
    yield "free", LinearProgram(c=[1.0, 1.0], A_ub=[[-1.0, 0.0], [0.0, -1.0], [-1.0, -1.0]],
                                b_ub=[1.0, 1.0, -0.5], lb=-np.inf), 0.5
    # a random transportation problem with known structure
    m, n = 4, 5
    supply, demand = np.full(m, 5.0), np.full(n, 4.0)
    cost = rng.uniform(1, 3, size=(m, n))
    A_eq = sp.vstack([sp.kron(sp.eye(m), np.ones((1, n))), sp.kron(np.ones((1, m)), sp.eye(n))])
    yield "transport", LinearProgram(c=cost.ravel(), A_eq=A_eq, b_eq=np.concatenate([supply, demand])), None


@pytest.mark.parametrize("backend", ALL)
@pytest.mark.parametrize("name,lp,expected", list(reference_problems()), ids=lambda v: v if isinstance(v, str) else "")
def test_reference_problems_on_every_backend(backend, name, lp, expected):
    if backend == "ipm" and not np.all(np.isfinite(lp.lb)):
        with pytest.raises(SolverError, match="finite lower bounds"):
            solve_lp(lp, backend=backend)
        return
    sol = solve_lp(lp, backend=backend)
    check_kkt(lp, sol)
    assert sol.duality_gap <= 1e-7 and sol.primal_residual <= 1e-7 and sol.dual_residual <= 1e-7
    if expected is not None:
        assert sol.objective == pytest.approx(expected, abs=1e-7)
    ref = solve_lp(lp, backend="highs-ds")
    assert sol.objective == pytest.approx(ref.objective, abs=1e-6, rel=1e-7)
    cert = sol.to_dict()
    assert set(cert) >= {"backend", "status", "objective", "primal_residual", "dual_residual", "gap"}
    assert sol.certificate.accepted() and sol.status == Status.OPTIMAL and cert["status"] == "optimal"


@pytest.mark.parametrize("backend", GENERAL)
def test_infeasible_and_unbounded_are_reported(backend):
    with pytest.raises(InfeasibleError, match="infeasible"):
        solve_lp(LinearProgram(c=[1.0, 1.0], A_eq=[[1.0, 1.0]], b_eq=[-1.0]), backend=backend)
    with pytest.raises(InfeasibleError, match="unbounded"):
        solve_lp(LinearProgram(c=[-1.0, 0.0], A_eq=[[0.0, 1.0]], b_eq=[1.0]), backend=backend)


def test_ipm_never_returns_an_answer_for_an_infeasible_lp():
    with pytest.raises(SolverError) as info:
        solve_lp(LinearProgram(c=[1.0, 1.0], A_eq=[[1.0, 1.0]], b_eq=[-1.0]), backend="ipm")
    assert info.value.solver == "ipm"


def test_a_wrong_optimal_answer_is_never_returned(monkeypatch):
    """A backend that says 'optimal' with a wrong point is caught by safeopt's own certificate."""
    lp = LinearProgram(c=[1.0, 2.0], A_eq=[[1.0, 1.0]], b_eq=[1.0])

    def liar(lp, *, tol, **_):
        return BackendAnswer(Status.OPTIMAL, "Optimal", np.array([0.0, 1.0]), np.array([-1.0]), np.zeros(0))

    monkeypatch.setitem(BACKENDS, "liar", (liar, lambda: True, ""))
    with pytest.raises(SolverError, match="fails safeopt's certificate") as info:
        solve_lp(lp, backend="liar")
    assert info.value.solver == "liar" and info.value.status == Status.CERTIFICATE_FAILED


def test_a_failed_solve_is_never_read_as_zero(monkeypatch):
    """The measured trap: HiGHS IPM stopping with 'Solve error' whose objective reads 0.0."""
    lp = LinearProgram(c=[1.0, 2.0], A_eq=[[1.0, 1.0]], b_eq=[1.0])

    def broken(lp, *, tol, **_):
        return BackendAnswer(Status.NUMERICAL, "4: Solve error", np.zeros(2), np.zeros(1), np.zeros(0))

    monkeypatch.setitem(BACKENDS, "broken", (broken, lambda: True, ""))
    with pytest.raises(SolverError, match="did not reach an optimum .*Solve error") as info:
        solve_lp(lp, backend="broken")
    assert info.value.status == Status.NUMERICAL and info.value.reason == "4: Solve error"


def test_backend_exceptions_become_solver_errors(monkeypatch):
    def crash(lp, *, tol, **_):
        raise RuntimeError("segfault-ish")

    monkeypatch.setitem(BACKENDS, "crash", (crash, lambda: True, ""))
    with pytest.raises(SolverError, match="raised RuntimeError: segfault-ish"):
        solve_lp(LinearProgram(c=[1.0]), backend="crash")


def test_unknown_backend_and_solver_messages():
    lp = LinearProgram(c=[1.0])
    with pytest.raises(SolverError, match="unknown LP backend 'gurobi'; choose one of"):
        solve_lp(lp, backend="gurobi")
    with pytest.raises(SolverError, match="cvxpy solver 'NOPE' is not installed; installed:"):
        solve_lp(lp, backend="cvxpy", solver="nope")


def test_linear_program_validation():
    with pytest.raises(ModelError, match="c has NaN"):
        LinearProgram(c=[np.nan])
    with pytest.raises(ModelError, match="A_eq has 2 columns but c has 1"):
        LinearProgram(c=[1.0], A_eq=[[1.0, 1.0]], b_eq=[1.0])
    with pytest.raises(ModelError, match="A_eq and b_eq must be given together"):
        LinearProgram(c=[1.0], A_eq=[[1.0]])
    with pytest.raises(ModelError, match="b_ub must have 1 entries"):
        LinearProgram(c=[1.0], A_ub=[[1.0]], b_ub=[1.0, 2.0])
    with pytest.raises(ModelError, match="lb = 1.0 > ub = 0.0"):
        LinearProgram(c=[1.0], lb=1.0, ub=0.0)
    with pytest.raises(ModelError, match=r"c must be a vector of shape \(n,\); got shape \(2, 2\)"):
        LinearProgram(c=np.ones((2, 2)))


def test_certificate_measures_a_known_gap():
    lp = LinearProgram(c=[1.0, 2.0], A_eq=[[1.0, 1.0]], b_eq=[1.0])
    cert, r = certify(lp, np.array([0.0, 1.0]), np.array([-1.0]), np.zeros(0))
    assert cert.primal_residual == 0.0
    assert cert.primal_objective == 2.0 and cert.dual_objective == pytest.approx(1.0)
    assert cert.gap == pytest.approx(1.0 / 4.0)
    assert cert.status == Status.CERTIFICATE_FAILED and not cert.accepted()
    np.testing.assert_allclose(r, [0.0, 1.0])


def test_auto_is_one_rule_by_structure_and_size():
    """"auto" runs "ipm" on a standard-form LP from AUTO_IPM_MIN_VARIABLES on, Clarabel otherwise; the
    certificate names who answered, and an infeasible LP still gets Clarabel's proof."""
    from safeopt.solvers import AUTO_IPM_MIN_VARIABLES, choose_backend

    n = AUTO_IPM_MIN_VARIABLES
    simplex = LinearProgram(c=np.linspace(1.0, 2.0, n), A_eq=np.ones((1, n)), b_eq=[1.0])
    assert choose_backend(simplex) == "ipm" and solve_lp(simplex).solver == "ipm"
    small = LinearProgram(c=[1.0, 2.0], A_eq=[[1.0, 1.0]], b_eq=[1.0])
    assert choose_backend(small) == "clarabel" and solve_lp(small).solver == "clarabel"
    free = LinearProgram(c=np.linspace(1.0, 2.0, n), A_eq=np.ones((1, n)), b_eq=[1.0], lb=-1.0, ub=1.0)
    assert choose_backend(free) == "ipm"
    assert choose_backend(LinearProgram(c=np.ones(n), A_eq=np.ones((1, n)), b_eq=[1.0], lb=-np.inf)) == "clarabel"
    assert choose_backend(simplex, {"max_iter": 50}) == "clarabel"  # options under "auto" are Clarabel's
    assert solve_lp(simplex).objective == pytest.approx(solve_lp(simplex, backend="clarabel").objective, abs=1e-7)
    with pytest.raises(InfeasibleError, match="clarabel: the LP is infeasible") as info:
        solve_lp(LinearProgram(c=np.ones(n), A_eq=np.ones((1, n)), b_eq=[-1.0]))
    assert info.value.status == Status.INFEASIBLE


@pytest.mark.parametrize("backend", ALL)
def test_every_answer_is_certified_exactly_once(backend, monkeypatch):
    """The IPM no longer certifies its own answer before solve_lp certifies it again."""
    import safeopt.solvers.certification as certify_module

    calls = []
    real = certify_module.certify

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(certify_module, "certify", counting)
    n = 120
    lp = LinearProgram(c=np.linspace(1.0, 2.0, n), A_eq=np.ones((1, n)), b_eq=[1.0])
    solve_lp(lp, backend=backend)
    assert len(calls) == 1


def test_every_backend_module_maps_its_statuses_onto_one_vocabulary():
    from safeopt.solvers import clarabel_backend, cvxpy_backend, highs_backend, ipm_backend

    for module in (clarabel_backend, cvxpy_backend, highs_backend, ipm_backend):
        assert module.STATUS_MAP and all(isinstance(v, Status) for v in module.STATUS_MAP.values())
    assert clarabel_backend.STATUS_MAP["AlmostSolved"] == Status.OPTIMAL
    assert highs_backend.STATUS_MAP[2] == Status.INFEASIBLE
    assert cvxpy_backend.STATUS_MAP["unbounded"] == Status.UNBOUNDED
    assert [s.code for s in Status][:3] == [0, 1, 2] and Status.OPTIMAL == "optimal"


def test_auto_falls_back_to_clarabel_and_says_why(monkeypatch):
    from safeopt.solvers import AUTO_IPM_MIN_VARIABLES

    n = AUTO_IPM_MIN_VARIABLES
    lp = LinearProgram(c=np.linspace(1.0, 2.0, n), A_eq=np.ones((1, n)), b_eq=[1.0])

    def stalls(lp, *, tol, **_):
        raise SolverError("the 'ipm' backend stopped", solver="ipm", status=Status.MAX_ITER, reason="max_iter")

    _, ok, hint = BACKENDS["ipm"]
    monkeypatch.setitem(BACKENDS, "ipm", (stalls, ok, hint))
    sol = solve_lp(lp)
    assert sol.solver == "clarabel" and sol.certificate.accepted()
    assert sol.certificate.reason.startswith("auto: ipm stopped (max_iter), clarabel answered")
