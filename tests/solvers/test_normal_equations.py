"""The normal equations of the interior-point method: assembly map, dense rows, every factorisation."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import safeopt.solvers.normal_equations as ne
from safeopt.errors import SolverError
from safeopt.solvers.normal_equations import FACTOR_BACKENDS, NormalEquations


def _matrix(rng, m=60, n=150, n_dense=3, density=0.05):
    sparse = sp.random(m, n, density=density, random_state=np.random.RandomState(int(rng.integers(1 << 30))))
    sparse = (sparse + sp.eye(m, n)).tocsr()  # full row rank
    dense = rng.normal(size=(n_dense, n))
    return sp.vstack([sparse, sp.csr_matrix(dense)]).tocsr()


@pytest.mark.parametrize("backend", FACTOR_BACKENDS)
@pytest.mark.parametrize("n_dense", [0, 3])
def test_solve_matches_a_dense_solve(backend, n_dense):
    rng = np.random.default_rng(0)
    A = _matrix(rng, n_dense=n_dense)
    ne_ = NormalEquations(A, n_dense, backend=backend)
    for scale in (1.0, 1e3):  # D spread over orders of magnitude, as near the end of an IPM
        D = scale * np.exp(rng.normal(size=A.shape[1]))
        M = (A @ sp.diags(D) @ A.T).toarray()
        rhs = rng.normal(size=A.shape[0])
        x = ne_.factor(D).solve(rhs)
        assert ne_.backend == backend
        assert np.abs(M @ x - rhs).max() <= 1e-8 * np.abs(rhs).max() * np.linalg.cond(M) ** 0.5
        assert np.allclose(ne_.matrix(D).toarray(), M, rtol=1e-12, atol=1e-12 * np.abs(M).max())


def test_the_assembly_map_and_the_direct_product_agree(monkeypatch):
    rng = np.random.default_rng(1)
    A = _matrix(rng, n_dense=0)
    D = np.exp(rng.normal(size=A.shape[1]))
    mapped = NormalEquations(A)
    monkeypatch.setattr(ne, "_MAP_GROWTH", -10**9)  # forces the direct products
    direct = NormalEquations(A)
    assert direct._map is None and mapped._map is not None
    assert np.array_equal(mapped._rows, direct._rows) and np.array_equal(mapped._cols, direct._cols)
    assert np.allclose(mapped.matrix(D).toarray(), direct.matrix(D).toarray(), rtol=1e-13)


def test_an_empty_row_keeps_its_diagonal_and_the_regularisation_makes_it_solvable():
    A = sp.csr_matrix(np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 1.0, 1.0]]))
    ne_ = NormalEquations(A).factor(np.ones(3), reg=1e-8)
    x = ne_.solve(np.array([1.0, 0.0, 1.0]))
    assert np.all(np.isfinite(x)) and x[1] == pytest.approx(0.0)


def test_unknown_backend_and_solve_before_factor_are_errors():
    A = sp.identity(3, format="csr")
    with pytest.raises(SolverError, match="unknown factorisation backend"):
        NormalEquations(A, backend="mumps")
    with pytest.raises(SolverError, match="before factor"):
        NormalEquations(A).solve(np.ones(3))


def test_a_failing_backend_falls_back_to_the_next(monkeypatch):
    rng = np.random.default_rng(2)
    A = _matrix(rng, n_dense=2)
    ne_ = NormalEquations(A, 2)
    first = ne_.backend

    def broken(self, name, vals, reg):
        if name == first:
            raise ArithmeticError("not positive definite")
        return original(self, name, vals, reg)

    original = NormalEquations._factor_with
    monkeypatch.setattr(NormalEquations, "_factor_with", broken)
    D = np.exp(rng.normal(size=A.shape[1]))
    x = ne_.factor(D).solve(np.ones(A.shape[0]))
    assert ne_.backend != first
    M = (A @ sp.diags(D) @ A.T).toarray()
    assert np.abs(M @ x - 1.0).max() <= 1e-8 * np.linalg.cond(M)


def test_an_lp_whose_every_row_is_dense_is_still_solved():
    """The IPM keeps rows with > 1000 entries out of the factor, unless no sparse row is left."""
    from safeopt.solvers import LinearProgram
    from safeopt.solvers.ipm_backend import solve_standard_lp

    c = np.random.default_rng(3).uniform(1.0, 2.0, size=2000)
    sol = solve_standard_lp(LinearProgram(c, A_eq=np.ones((1, 2000)), b_eq=[1.0]))  # min c.x on the simplex
    assert sol.objective == pytest.approx(c.min(), rel=1e-7)


def test_ipm_threads_are_pinned_and_bad_counts_are_errors(monkeypatch):
    from threadpoolctl import threadpool_info

    from safeopt.solvers import LinearProgram
    from safeopt.solvers import ipm_backend as ipm

    lp = LinearProgram(c=[1.0, 2.0, 0.0], A_eq=[[1.0, 1.0, 1.0]], b_eq=[1.0])
    seen = []
    real = ipm._solve

    def spy(*args, **kw):
        seen.append({d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"})
        return real(*args, **kw)

    monkeypatch.setattr(ipm, "_solve", spy)
    a = ipm.solve_standard_lp(lp)
    monkeypatch.setenv(ipm.THREADS_ENV, "2")
    b = ipm.solve_standard_lp(lp)
    assert seen[0] == {1} and np.allclose(a.x, b.x)
    for bad in ("0", "two"):
        monkeypatch.setenv(ipm.THREADS_ENV, bad)
        with pytest.raises(SolverError, match="SAFEOPT_IPM_THREADS must be an integer >= 1"):
            ipm.solve_standard_lp(lp)
    monkeypatch.delenv(ipm.THREADS_ENV)
    with pytest.raises(SolverError, match="threads must be an integer >= 1"):
        ipm.solve_standard_lp(lp, threads=0)
