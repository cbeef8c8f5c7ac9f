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
    QPCertificate,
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


def test_degenerate_geometry(scalar_path):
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


def test_infeasibility_is_detected_with_its_certificate(scalar_path):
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


def test_bad_input_raises_model_errors(scalar_path):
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


# ----------------------------------------------------------------------------------------------------
# the scalar path: its fast path, its certificate, its inputs
# ----------------------------------------------------------------------------------------------------
def _same_certificate(c, d) -> bool:
    return (c.status == d.status and np.array_equal(c.a, d.a) and np.array_equal(c.multipliers, d.multipliers)
            and c.active == d.active and c.max_violation == d.max_violation and c.stationarity == d.stationarity
            and c.complementarity == d.complementarity and c.objective == d.objective
            and np.array_equal(c.farkas, d.farkas) and c.infeasibility == d.infeasibility)


def test_scalar_fast_path_gives_the_general_certificate(instances, monkeypatch):
    """a0 strictly inside (the optimum of rows tightened by 0.05 |g_i|) and a0 on the boundary (the
    optimum itself): the early return and the general path give the same certificate, bit for bit."""
    from safeopt.merge.filters import qp_solver

    a0, G, h, W, infeasible, sol = instances
    f = np.flatnonzero(~infeasible)[:3000]
    tight = solve_qp2_batch(a0[f], G[f], h[f] - 0.05 * np.linalg.norm(G[f], axis=2), W=W[f])
    inside = [(tight.a[i], G[k], h[k], W[k]) for i, k in enumerate(f) if tight.status[i] == QP_OPTIMAL]
    boundary = [(sol.a[k], G[k], h[k], W[k]) for k in f[:1000]]
    assert len(inside) > 2000
    fast = [solve_qp2(x, g, hh, W=w) for x, g, hh, w in inside + boundary]
    monkeypatch.setattr(qp_solver, "_FAST_PATH", False)
    general = [solve_qp2(x, g, hh, W=w) for x, g, hh, w in inside + boundary]
    assert all(_same_certificate(c, d) for c, d in zip(fast, general))
    for c, (x, *_rest) in zip(fast[: len(inside)], inside):  # strictly inside: a0 itself, nothing active
        assert c.accepted() and c.active == () and np.array_equal(c.a, x) and not c.multipliers.any()
        assert c.max_violation == c.stationarity == c.complementarity == c.objective == 0.0
    assert all(c.accepted() for c in fast[len(inside):])


def test_scalar_certificate_is_qp2_residuals_of_its_answer(instances):
    """The scalar residuals (computed in floats) are those of qp2_residuals on the returned (a, lambda),
    and the scalar answer is the vectorised one on every feasible instance."""
    a0, G, h, W, infeasible, sol = instances
    f = np.flatnonzero(~infeasible)
    cs = [solve_qp2(a0[k], G[k], h[k], W=W[k]) for k in f]
    A = np.array([c.a for c in cs])
    L = np.array([c.multipliers for c in cs])
    mv, st, co = qp2_residuals(a0[f], G[f], h[f], W[f], A, L)
    got = np.array([(c.max_violation, c.stationarity, c.complementarity) for c in cs])
    assert np.abs(got - np.stack([mv, st, co], axis=1)).max() <= 1e-15
    assert all(c.status == "optimal" and c.accepted() for c in cs)
    assert np.abs(A - sol.a[f]).max() <= 1e-12
    assert np.all(L >= 0.0)
    assert all(c.active == tuple(np.flatnonzero(sol.active[k])) for c, k in zip(cs, f))
    obj = np.einsum("ni,nij,nj->n", A - a0[f], W[f], A - a0[f])
    assert np.abs(np.array([c.objective for c in cs]) - obj).max() <= 1e-12 * max(1.0, obj.max())


def test_scalar_accepts_lists_identity_weight_and_zero_rows(scalar_path):
    rng = np.random.default_rng(7)
    a0, G, h, W, infeasible = random_qp2_instances(rng, 300, infeasible_share=0.0)
    # a zero row 0 <= 5 must not enter the length scale R (h_i / |g_i| is taken over non-zero rows only)
    h[:, -1] = 5.0
    ref = solve_qp2_batch(a0, G, h)  # W = identity
    for k in range(300):
        c = solve_qp2(a0[k].tolist(), [tuple(r) for r in G[k].tolist()], list(h[k]))
        assert _same_certificate(c, solve_qp2(a0[k], G[k], h[k], W=None))
        assert c.accepted() and np.abs(c.a - ref.a[k]).max() <= 1e-12
        mv, st, co = qp2_residuals(a0[k][None], G[k][None], h[k][None], np.eye(2)[None], c.a[None],
                                   c.multipliers[None])
        assert abs(c.max_violation - mv[0]) <= 1e-15 and abs(c.complementarity - co[0]) <= 1e-15
        assert abs(c.stationarity - st[0]) <= 1e-15
    # integers are numbers too
    c = solve_qp2([3, 3], [[1, 0], [0, 1]], [1, 1], W=[[2, 0], [0, 1]])
    assert c.accepted() and c.a.tolist() == [1.0, 1.0]


def test_scalar_certificate_is_a_frozen_qpcertificate(scalar_path):
    import dataclasses

    c = solve_qp2([3.0, 3.0], [[1.0, 0.0], [0.0, 1.0]], [1.0, 1.0])
    assert type(c) is QPCertificate
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.status = "failed"
    d = dataclasses.replace(c, status="failed")
    assert d.status == "failed" and not d.accepted() and c.accepted()
    assert c.active == (0, 1) and np.allclose(c.multipliers, [4.0, 4.0])


def test_scalar_bad_input_says_what_to_fix(scalar_path):
    G, h = [[1.0, 0.0]], [1.0]
    for a0, GG, hh, W in (
        ([0.0, 0.0], [[1.0, 0.0, 2.0]], h, None),  # G (m, 3)
        ([0.0, 0.0], G, [[1.0]], None),  # h (m, 1)
        ([0.0, 0.0], G, [1.0, 2.0], None),  # m mismatch
        ([0.0, 0.0], G, h, [1.0, 0.0, 0.0, 1.0]),  # W (4,)
        ([0.0, 0.0], [[1.0, 0.0], [1.0]], [1.0, 1.0], None),  # ragged
        ([0.0, 0.0], G, ["x"], None),  # not a number
        ([[0.0, 0.0]], G, h, None),  # a0 (1, 2)
    ):
        with pytest.raises(ModelError, match="expects a0"):
            solve_qp2(a0, GG, hh, W=W)
    for a0, GG, hh, W in (
        ([0.0, np.inf], G, h, None),
        ([0.0, 0.0], G, [np.nan], None),
        ([0.0, 0.0], [[np.nan, 0.0]], h, None),
        ([0.0, 0.0], [[0.0, 0.0]], [np.inf], None),  # a zero row with an infinite bound
        ([0.0, 0.0], G, h, [[1.0, 0.0], [0.0, np.nan]]),
    ):
        with pytest.raises(ModelError, match="must be finite"):
            solve_qp2(a0, GG, hh, W=W)


def test_infeasibility_is_the_smallest_uniform_relaxation(instances):
    """``infeasibility`` (the best Farkas triple) equals the LP min_z max_i (u_i z - beta_i) over the unit
    rows of the Cholesky variables z = L^T (a - a0), solved by HiGHS."""
    from scipy.optimize import linprog

    a0, G, h, W, infeasible, sol = instances
    for k in np.flatnonzero(infeasible)[:60]:
        L = np.linalg.cholesky(W[k])
        C = np.linalg.solve(L, G[k].T).T  # rows c_i = L^{-1} g_i
        nc = np.linalg.norm(C, axis=1)
        U, beta = C / nc[:, None], (h[k] - G[k] @ a0[k]) / nc
        r = linprog([0.0, 0.0, 1.0], A_ub=np.c_[U, -np.ones(len(beta))], b_ub=beta,
                    bounds=[(None, None)] * 3, method="highs")
        assert r.status == 0
        assert sol.infeasibility[k] == pytest.approx(r.fun, abs=1e-9)
        c = solve_qp2(a0[k], G[k], h[k], W=W[k])
        assert c.status == "infeasible" and c.infeasibility == sol.infeasibility[k]
        assert np.array_equal(c.farkas, sol.farkas[k])


def test_scalar_infeasible_certificate_is_the_vectorised_one(instances):
    """Every infeasible instance: the scalar Farkas search (Python floats) returns the vectorised
    solver's Farkas vector and relaxation bit for bit, and the residuals of a0 with zero multipliers."""
    a0, G, h, W, infeasible, sol = instances
    f = np.flatnonzero(infeasible)
    cs = [solve_qp2(a0[k], G[k], h[k], W=W[k]) for k in f]
    assert all(c.status == "infeasible" and not c.accepted() for c in cs)
    assert np.array_equal(np.array([c.farkas for c in cs]), sol.farkas[f])
    assert np.array_equal(np.array([c.infeasibility for c in cs]), sol.infeasibility[f])
    assert all(_farkas_ok(G[k], h[k], c.farkas) for c, k in zip(cs, f))
    assert np.array_equal(np.array([c.a for c in cs]), a0[f])
    mv, st, co = qp2_residuals(a0[f], G[f], h[f], W[f], a0[f], np.zeros((f.size, G.shape[1])))
    assert np.abs(np.array([c.max_violation for c in cs]) - mv).max() <= 1e-15
    assert all(c.stationarity == 0.0 and c.complementarity == 0.0 and c.objective == 0.0 for c in cs)


def test_vertex_far_out_between_nearly_parallel_rows(scalar_path):
    """Two nearly antiparallel rows (a strip 0.06 degrees from parallel) at |a| ~ 1e7: the vertex is on
    its own rows only to ~5e-6 in z (rounding of eps |z| / sin(angle)), above the old |beta|-scaled
    selection tolerance, so the vectorised solver used to report "failed". The tolerance now grows
    with |z|; both solvers certify the same vertex, which daqp confirms."""
    def x(*hexes):
        return np.array([float.fromhex(v) for v in hexes])

    a0 = x("-0x1.1ab32d4e440dap+27", "-0x1.2994aeeaad8bep+24")
    G = x("0x1.4b649b52bb747p-10", "-0x1.7e0ad11d79064p-11", "-0x1.23059e87d0a8ap-9", "0x1.4d5421ec657cap-10",
          "0x1.b9e108dc8b393p-8", "-0x1.578f9a84c9607p-7").reshape(3, 2)
    h = x("0x1.3b218b2ba40b4p+13", "-0x1.141b8743cf7c0p+14", "0x1.898dab4b5e372p+16")
    W = x("0x1.c6061864afd06p-2", "0x1.a26f9ce1e38f1p-1", "0x1.a26f9ce1e38f1p-1", "0x1.23843f1f67641p+1").reshape(2, 2)
    c = solve_qp2(a0, G, h, W=W)
    for method in ("active-set", "enumerate"):
        b = solve_qp2_batch(a0[None], G[None], h[None], W=W, method=method).certificate(0)
        assert b.accepted() and b.active == (0, 1) and np.array_equal(b.a, c.a)
    assert c.accepted() and c.active == (0, 1)
    r = qpsolvers.solve_problem(qpsolvers.Problem(2 * W, -2 * W @ a0, G, h), solver="daqp")
    assert r.found and np.abs(r.x - c.a).max() <= 1e-10 * np.abs(c.a).max()


# ----------------------------------------------------------------------------------------------------
# the compiled kernel (numba) and the pure-Python fallback: one algorithm, the same certificate bit for bit
# ----------------------------------------------------------------------------------------------------
@pytest.fixture(params=["compiled", "python"])
def scalar_path(request, monkeypatch):
    """Run a test on the compiled kernel and on the pure-Python path of solve_qp2."""
    from safeopt.merge.filters import qp_solver

    if request.param == "compiled":
        pytest.importorskip("numba")
        monkeypatch.setattr(qp_solver, "_USE_NUMBA", True)
    else:
        monkeypatch.setattr(qp_solver, "_USE_NUMBA", False)
    return request.param


def _counting_kernel(monkeypatch):
    """Wrap the compiled kernel in a call counter (so a test knows which path solve_qp2 took)."""
    from safeopt.merge.filters import qp_solver

    kernel = qp_solver._KERNEL or qp_solver._load_kernel()
    calls = []

    def counted(*args):
        calls.append(1)
        return kernel(*args)

    monkeypatch.setattr(qp_solver, "_KERNEL", counted)
    return calls


def _degenerate_variants(a0, G, h, W, sol, k):
    """Degenerate versions of instance k: a0 on the optimum (boundary), row 0 duplicated and scaled x2, and
    (two active rows) the sum of the active rows, a third line through the optimal vertex."""
    out = [(sol.a[k], G[k], h[k], W[k])]
    out.append((a0[k], np.vstack([G[k], G[k][:1], 2.0 * G[k][:1]]), np.r_[h[k], h[k][:1], 2.0 * h[k][:1]], W[k]))
    act = np.flatnonzero(sol.active[k])
    if act.size == 2:
        i, j = act
        out.append((a0[k], np.vstack([G[k], G[k][i] + G[k][j]]), np.r_[h[k], h[k][i] + h[k][j]], W[k]))
    return out


def test_compiled_and_python_paths_give_the_same_certificate(instances, monkeypatch):
    """All 10^4 instances (10% infeasible), with and without the a0-feasible early return, and degenerate
    variants of 1500 of them: the compiled kernel and the Python path return the same certificate bit for
    bit (status, a, multipliers, active set, the three residuals, objective, Farkas vector, relaxation)."""
    pytest.importorskip("numba")
    from safeopt.merge.filters import qp_solver

    a0, G, h, W, infeasible, sol = instances
    calls = _counting_kernel(monkeypatch)
    monkeypatch.setattr(qp_solver, "_USE_NUMBA", True)
    cases = [(a0[k], G[k], h[k], W[k]) for k in range(N)]
    for k in range(0, N, 7)[:1500]:
        cases += _degenerate_variants(a0, G, h, W, sol, k)
    python_farkas = []
    infeasible_scalar = qp_solver._infeasible_scalar

    def counted_infeasible_scalar(*args):
        python_farkas.append(1)
        return infeasible_scalar(*args)

    monkeypatch.setattr(qp_solver, "_infeasible_scalar", counted_infeasible_scalar)
    statuses = []
    for fast in (True, False):
        monkeypatch.setattr(qp_solver, "_FAST_PATH", fast)
        n0, f0 = len(calls), 0
        for x, g, hh, w in cases:
            p0 = len(python_farkas)
            c = solve_qp2(x, g, hh, W=w)
            f0 += len(python_farkas) - p0
            d = qp_solver._solve_qp2_python(x, g, hh, w)
            assert _same_certificate(c, d), (x, g, hh, w)
            statuses.append(c.status)
        assert len(calls) - n0 == len(cases)  # every case went through the kernel
        assert f0 == 0  # and every infeasible one through the compiled Farkas search
    assert statuses.count("infeasible") >= 2 * int(infeasible.sum()) and "optimal" in statuses
    # and the compiled answers are those of the vectorised solver on the original instances
    got = [solve_qp2(a0[k], G[k], h[k], W=W[k]) for k in range(N)]
    assert np.array_equal(np.array([c.status for c in got]) == "infeasible", sol.status == QP_INFEASIBLE)
    assert np.abs(np.array([c.a for c in got]) - sol.a).max() <= 1e-12
    assert np.abs(np.array([c.multipliers for c in got]) - sol.multipliers).max() <= 1e-9 * max(
        1.0, float(sol.multipliers.max()))


def test_compiled_and_python_paths_agree_on_special_instances(scalar_path):
    """Hand-made degenerate, infeasible and far-out instances through both paths (fixture), checked for the
    expected answers; with the other path's certificate compared bit for bit."""
    from safeopt.merge.filters import qp_solver

    G = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [2.0, 0.0]])
    h = np.array([1.0, 1.0, 2.0, 1.0, 3.0])
    cases = [
        ([3.0, 3.0], G, h, None),
        ([3.0, 3.0], G, h, np.array([[2.0, 0.5], [0.5, 1.0]])),
        ([5.0, -4.0], np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), np.array([1.0, -1.0, 0.0, 0.0]),
         None),
        ([1.0, 2.0], np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.5, -0.7]), None),  # infeasible strip
        ([0.0, 0.0], np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([-1.0, 1.0]), None),  # zero row 0 <= -1
        ([0.0, 0.0], np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([5.0, -1.0]), None),  # zero row 0 <= 5
        ([2.0, 0.0], np.array([[1e-100, 0.0], [1.0, 0.0]]), np.array([1e-100, 2.0]), None),  # tiny row norm
    ]
    want = ["optimal", "optimal", "optimal", "infeasible", "infeasible", "optimal", "optimal"]
    for (x, g, hh, w), status in zip(cases, want):
        c = solve_qp2(x, g, hh, W=w)
        assert c.status == status
        assert c.accepted() == (status == "optimal")
        other = qp_solver._solve_qp2_python if scalar_path == "compiled" else None
        if other is not None:
            assert _same_certificate(c, other(np.asarray(x, float), g, hh, w))
    assert np.allclose(solve_qp2(*cases[0][:3]).a, [1.0, 1.0], atol=1e-12)
    assert solve_qp2(*cases[6][:3]).a.tolist() == [1.0, 0.0]


def test_python_fallback_is_used_when_switched_off_or_numba_is_missing(monkeypatch):
    import sys

    from safeopt.merge.filters import qp_solver

    pytest.importorskip("numba")
    calls = _counting_kernel(monkeypatch)
    x, g, hh = [3.0, 3.0], [[1.0, 0.0], [0.0, 1.0]], [1.0, 1.0]
    monkeypatch.setattr(qp_solver, "_USE_NUMBA", True)
    c = solve_qp2(x, g, hh)
    assert len(calls) == 1 and c.accepted() and c.a.tolist() == [1.0, 1.0]
    monkeypatch.setattr(qp_solver, "_USE_NUMBA", False)  # the switch
    d = solve_qp2(x, g, hh)
    assert len(calls) == 1 and _same_certificate(c, d)
    # numba (here: the kernel module) not importable: the first call falls back for good
    monkeypatch.setattr(qp_solver, "_USE_NUMBA", True)
    monkeypatch.setattr(qp_solver, "_KERNEL", None)
    monkeypatch.setitem(sys.modules, "safeopt.merge.filters.qp_kernel", None)
    e = solve_qp2(x, g, hh)
    assert qp_solver._USE_NUMBA is False and qp_solver._KERNEL is None and _same_certificate(c, e)


def test_import_compiles_nothing_and_the_environment_switch():
    """``import safeopt`` and the solver module import neither numba nor the kernel; SAFEOPT_NO_NUMBA=1
    keeps solve_qp2 on the Python path (fresh interpreters)."""
    import os
    import subprocess
    import sys

    code = ("import sys, importlib.util, safeopt, safeopt.merge.filters.qp_solver as Q; "
            "print('numba' in sys.modules, 'safeopt.merge.filters.qp_kernel' in sys.modules); "
            "c = Q.solve_qp2([3.0, 3.0], [[1.0, 0.0], [0.0, 1.0]], [1.0, 1.0]); "
            "print(Q._USE_NUMBA, Q._KERNEL is not None, c.accepted()); "
            "print(importlib.util.find_spec('numba') is not None)")
    env = {k: v for k, v in os.environ.items() if k != "SAFEOPT_NO_NUMBA"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    lines = out.split("\n")
    assert lines[0] == "False False"  # nothing of numba at import
    if lines[2] == "True":  # numba installed: the first call took the kernel
        assert lines[1] == "True True True"
    else:
        assert lines[1] == "False False True"
    env["SAFEOPT_NO_NUMBA"] = "1"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split("\n")[:2] == ["False False", "False False True"]


def test_kernel_hypot_is_cpythons_and_constants_agree():
    """The kernel's hypot is CPython's math.hypot bit for bit (normal, subnormal, huge, zero, inf, NaN), and its
    selection tolerances are the solver's."""
    import math

    pytest.importorskip("numba")
    from safeopt.merge.filters import qp_kernel, qp_solver

    assert (qp_kernel._SEL_FEAS, qp_kernel._SEL_DUAL, qp_kernel._DET_EPS) == (
        qp_solver._SEL_FEAS, qp_solver._SEL_DUAL, qp_solver._DET_EPS)
    rng = np.random.default_rng(11)
    xs, ys = [], []
    for scale in (1.0, 1e-3, 1e6, 1e-310, 1e-160, 1e300):
        xs += (rng.normal(0.0, 1.0, 500) * rng.uniform(0.2, 5.0, 500) * scale).tolist()
        ys += (rng.normal(0.0, 1.0, 500) * scale).tolist()
    xs += [0.0, 0.0, 3.0, -0.0, math.inf, math.nan, math.inf, 1.0, 5e-324, 1.7e308]
    ys += [0.0, 4.0, 0.0, -2.0, math.nan, 1.0, -math.inf, math.nan, 5e-324, 1.7e308]
    for x, y in zip(xs, ys):
        p, q = math.hypot(x, y), qp_kernel.py_hypot(x, y)
        assert p == q or (math.isnan(p) and math.isnan(q)), (x, y)


def test_a_numerically_singular_weight_is_a_model_error_on_every_scalar_path(monkeypatch):
    """det(W) > 0 in floating point, but the Cholesky pivot w22 - (w21 / sqrt(w11))^2 rounds to <= 0."""
    import math

    import safeopt.merge.filters.qp_solver as qs

    w11, w21, w22 = 0.5056378869683275, -9.669447289429417, 184.91140259216874  # found by a search
    assert w11 * w22 - w21 * w21 > 0.0 and not w22 - (w21 / math.sqrt(w11)) ** 2 > 0.0
    W = np.array([[w11, w21], [w21, w22]])
    for use_numba in (True, False):
        monkeypatch.setattr(qs, "_USE_NUMBA", use_numba)
        for G, h in ((np.array([[1.0, 0.0]]), np.array([-1.0])), (np.array([[1.0, 0.0], [-1.0, 0.0]]),
                                                                    np.array([-1.0, -1.0]))):  # infeasible too
            with pytest.raises(ModelError, match="numerically singular"):
                qs.solve_qp2(np.zeros(2), G, h, W=W)
