"""The exact two-variable QP solver: agreement with daqp and Clarabel, certificates, infeasibility."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp

from safeopt.errors import ModelError
from safeopt.merge.filters.qp_solver import (
    QP_FAILED,
    QP_INFEASIBLE,
    QP_OPTIMAL,
    qp2_residuals,
    random_qp2_instances,
    solve_qp2,
    solve_qp2_batch,
)

N = 10_000


@pytest.fixture(scope="module")
def instances():
    rng = np.random.default_rng(20261214)
    a0, G, h, W, infeasible = random_qp2_instances(rng, N, infeasible_share=0.1)
    return a0, G, h, W, infeasible, solve_qp2_batch(a0, G, h, W=W)


def _farkas_ok(G, h, y) -> bool:
    scale = max(1.0, float(np.abs(G).max()), float(np.abs(h).max()))
    return bool(np.all(y >= 0.0) and np.abs(G.T @ y).max() <= 1e-9 * scale * y.sum() and h @ y < 0.0)


def test_status_matches_construction_and_every_optimum_is_certified(instances):
    a0, G, h, W, infeasible, sol = instances
    assert np.array_equal(sol.status == QP_INFEASIBLE, infeasible)
    assert not np.any(sol.status == QP_FAILED)
    ok = sol.status == QP_OPTIMAL
    assert np.all(sol.accepted()[ok]) and not np.any(sol.accepted()[~ok])
    assert np.all(sol.multipliers >= 0.0)
    # the certificate recomputed from (a, lambda) alone
    mv, st, co = qp2_residuals(a0[ok], G[ok], h[ok], W[ok], sol.a[ok], sol.multipliers[ok])
    assert mv.max() <= 1e-12 and st.max() <= 1e-12 and co.max() <= 1e-12
    # multipliers vanish off the active set
    assert np.all(sol.multipliers[~sol.active] == 0.0)
    # infeasible instances carry a valid Farkas certificate and a positive relaxation
    for k in np.flatnonzero(~ok)[:300]:
        assert _farkas_ok(G[k], h[k], sol.farkas[k]) and sol.infeasibility[k] > 0.0


def test_agrees_with_daqp_through_qpsolvers(instances):
    a0, G, h, W, infeasible, sol = instances
    worst = 0.0
    for k in range(N):
        r = qpsolvers.solve_problem(qpsolvers.Problem(2 * W[k], -2 * W[k] @ a0[k], G[k], h[k]), solver="daqp")
        assert r.found == (sol.status[k] == QP_OPTIMAL), k
        if r.found:
            worst = max(worst, float(np.abs(r.x - sol.a[k]).max()))
    assert worst <= 1e-8


def test_agrees_with_clarabel_through_qpsolvers(instances):
    """All feasible instances as one block-diagonal QP (one Clarabel call); a sample of the
    infeasible ones one by one (Clarabel must find them infeasible too)."""
    a0, G, h, W, infeasible, sol = instances
    f = np.flatnonzero(~infeasible)
    P = sp.block_diag([2 * W[k] for k in f], format="csc")
    q = np.einsum("nij,nj->ni", -2 * W[f], a0[f]).ravel()
    Gs = sp.block_diag([G[k] for k in f], format="csc")
    tight = dict(tol_gap_abs=1e-14, tol_gap_rel=1e-14, tol_feas=1e-14, tol_ktratio=1e-12, max_iter=300)
    r = qpsolvers.solve_problem(qpsolvers.Problem(P, q, Gs, h[f].ravel()), solver="clarabel", **tight)
    assert r.found
    assert np.abs(r.x.reshape(-1, 2) - sol.a[f]).max() <= 1e-8
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # clarabel warns about its infeasible status
        for k in np.flatnonzero(infeasible)[:100]:
            rk = qpsolvers.solve_problem(qpsolvers.Problem(2 * W[k], -2 * W[k] @ a0[k], G[k], h[k]),
                                         solver="clarabel")
            assert not rk.found


def test_scalar_and_enumeration_agree_with_the_vectorised_solver(instances):
    a0, G, h, W, infeasible, sol = instances
    enum = solve_qp2_batch(a0, G, h, W=W, method="enumerate")
    assert np.array_equal(enum.status, sol.status)
    assert np.abs(enum.a - sol.a).max() <= 1e-12
    for k in range(0, N, 7):
        c = solve_qp2(a0[k], G[k], h[k], W=W[k])
        assert c.status == ("optimal", "infeasible", "failed")[sol.status[k]]
        assert np.abs(c.a - sol.a[k]).max() <= 1e-12
        assert np.abs(c.multipliers - sol.multipliers[k]).max() <= 1e-9 * max(1.0, sol.multipliers[k].max())
        assert c.accepted() == bool(sol.accepted()[k])


def test_degenerate_geometry():
    # three lines through the vertex (1, 1), a duplicated row and a parallel redundant row
    G = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [2.0, 0.0]])
    h = np.array([1.0, 1.0, 2.0, 1.0, 3.0])
    for W in (None, np.array([[2.0, 0.5], [0.5, 1.0]])):
        c = solve_qp2([3.0, 3.0], G, h, W=W)
        assert c.accepted() and np.allclose(c.a, [1.0, 1.0], atol=1e-12)
        b = solve_qp2_batch(np.array([[3.0, 3.0]]), G[None], h[None], W=W).certificate(0)
        assert b.accepted() and np.allclose(b.a, c.a, atol=1e-12)
    # a0 already feasible: returned unchanged, no active row
    c = solve_qp2([0.2, -0.3], G, h)
    assert c.a.tolist() == [0.2, -0.3] and c.active == () and c.objective == 0.0
    # a single point of feasibility (x <= 1, x >= 1, y <= 0, y >= 0)
    G2 = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    c = solve_qp2([5.0, -4.0], G2, np.array([1.0, -1.0, 0.0, 0.0]))
    assert c.accepted() and np.allclose(c.a, [1.0, 0.0], atol=1e-12)


def test_infeasibility_is_detected_with_its_certificate():
    # x <= 0.5 and x >= 0.7: the smallest uniform relaxation is 0.1
    c = solve_qp2([1.0, 2.0], [[1.0, 0.0], [-1.0, 0.0]], [0.5, -0.7])
    assert c.status == "infeasible" and not c.accepted()
    assert c.infeasibility == pytest.approx(0.1, abs=1e-12)
    assert _farkas_ok(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.5, -0.7]), c.farkas)
    # a triangle pointing outwards: x >= 1, y >= 1, x + y <= 1
    G = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]])
    h = np.array([-1.0, -1.0, 1.0])
    c = solve_qp2([0.0, 0.0], G, h)
    assert c.status == "infeasible" and _farkas_ok(G, h, c.farkas)
    # a zero row with a negative right-hand side (0 <= -1)
    c = solve_qp2([0.0, 0.0], [[0.0, 0.0], [1.0, 0.0]], [-1.0, 1.0])
    assert c.status == "infeasible" and c.farkas.tolist() == [1.0, 0.0]
    # no row at all: a0 is optimal
    c = solve_qp2([1.0, 2.0], np.zeros((0, 2)), np.zeros(0))
    assert c.accepted() and c.a.tolist() == [1.0, 2.0]


def test_bad_input_raises_model_errors():
    G, h = np.array([[1.0, 0.0]]), np.array([1.0])
    with pytest.raises(ModelError, match="must be finite"):
        solve_qp2([np.nan, 0.0], G, h)
    with pytest.raises(ModelError, match="must be finite"):
        solve_qp2([0.0, 0.0], [[np.inf, 0.0]], h)
    with pytest.raises(ModelError, match="NaN or inf"):
        solve_qp2_batch(np.zeros((1, 2)), G[None], np.array([[np.nan]]))
    with pytest.raises(ModelError, match="positive definite"):
        solve_qp2([0.0, 0.0], G, h, W=[[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(ModelError, match="positive definite"):
        solve_qp2_batch(np.zeros((1, 2)), G[None], h[None], W=-np.eye(2))
    with pytest.raises(ModelError, match="symmetric"):
        solve_qp2([0.0, 0.0], G, h, W=[[1.0, 0.1], [0.0, 1.0]])
    with pytest.raises(ModelError, match="symmetric"):
        solve_qp2_batch(np.zeros((1, 2)), G[None], h[None], W=np.array([[1.0, 0.1], [0.0, 1.0]]))
    with pytest.raises(ModelError, match="W must be finite"):
        solve_qp2_batch(np.zeros((1, 2)), G[None], h[None], W=np.full((2, 2), np.nan))
    with pytest.raises(ModelError, match="expects a0"):
        solve_qp2([0.0, 0.0, 1.0], G, h)
    with pytest.raises(ModelError, match=r"a0 must have shape \(n, 2\)"):
        solve_qp2_batch(np.zeros(2), G[None], h[None])
    with pytest.raises(ModelError, match=r"G must have shape"):
        solve_qp2_batch(np.zeros((1, 2)), G, h[None])
    with pytest.raises(ModelError, match=r"h must have shape"):
        solve_qp2_batch(np.zeros((1, 2)), G[None], h)
    with pytest.raises(ModelError, match=r"W must have shape"):
        solve_qp2_batch(np.zeros((1, 2)), G[None], h[None], W=np.eye(3))
    with pytest.raises(ModelError, match="unknown method"):
        solve_qp2_batch(np.zeros((1, 2)), G[None], h[None], method="simplex")


def test_empty_batch_and_chunking():
    rng = np.random.default_rng(3)
    a0, G, h, W, _ = random_qp2_instances(rng, 500)
    whole = solve_qp2_batch(a0, G, h, W=W)
    parts = solve_qp2_batch(a0, G, h, W=W, chunk=64)
    assert np.array_equal(whole.a, parts.a) and np.array_equal(whole.status, parts.status)
    empty = solve_qp2_batch(np.zeros((0, 2)), np.zeros((0, 3, 2)), np.zeros((0, 3)))
    assert empty.n == 0 and empty.multipliers.shape == (0, 3)
