"""The exact two-variable QP solver (safeopt.solvers.qp2): agreement with daqp and Clarabel, certificates,
infeasibility, units, and every bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp

from safeopt.errors import ModelError
from safeopt.solvers.qp2 import (
    QP2Solution,
    qp2_residuals,
    random_qp2_instances,
    solve_qp2,
    solve_qp2_batch,
)
from safeopt.solvers.status import Status, status_of_code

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
    assert np.array_equal(sol.status == Status.INFEASIBLE.code, infeasible)
    assert not np.any(sol.status == Status.NUMERICAL.code)
    ok = sol.status == Status.OPTIMAL.code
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
        assert r.found == (sol.status[k] == Status.OPTIMAL.code), k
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
        assert c.status == ("optimal", "infeasible", "numerical")[sol.status[k]] == status_of_code(sol.status[k])
        assert np.abs(c.a - sol.a[k]).max() <= 1e-12
        assert np.abs(c.multipliers - sol.multipliers[k]).max() <= 1e-9 * max(1.0, sol.multipliers[k].max())
        assert c.accepted() == bool(sol.accepted()[k])


def test_degenerate_geometry(engine):
    # three lines through the vertex (1, 1), a duplicated row and a parallel redundant row
    G = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [2.0, 0.0]])
    h = np.array([1.0, 1.0, 2.0, 1.0, 3.0])
    for W in (None, np.array([[2.0, 0.5], [0.5, 1.0]])):
        c = solve_qp2([3.0, 3.0], G, h, W=W)
        assert c.accepted() and np.allclose(c.a, [1.0, 1.0], atol=1e-12)
        b = solve_qp2_batch(np.array([[3.0, 3.0]]), G[None], h[None], W=W).solution(0)
        assert b.accepted() and np.allclose(b.a, c.a, atol=1e-12)
    # a0 already feasible: returned unchanged, no active row
    c = solve_qp2([0.2, -0.3], G, h)
    assert c.a.tolist() == [0.2, -0.3] and c.active == () and c.objective == 0.0
    # a single point of feasibility (x <= 1, x >= 1, y <= 0, y >= 0)
    G2 = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    c = solve_qp2([5.0, -4.0], G2, np.array([1.0, -1.0, 0.0, 0.0]))
    assert c.accepted() and np.allclose(c.a, [1.0, 0.0], atol=1e-12)


def test_infeasibility_is_detected_with_its_certificate(engine):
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


def test_bad_input_raises_model_errors(engine):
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
def _close_certificate(c, d, tol=1e-12) -> bool:
    """The same answer from two engines: status, active set and acceptance equal, a and multipliers close."""
    scale = max(1.0, float(np.abs(d.multipliers).max(initial=0.0)))
    return (c.status == d.status and c.active == d.active and c.accepted() == d.accepted()
            and np.abs(c.a - d.a).max() <= tol * max(1.0, float(np.abs(d.a).max()))
            and np.abs(c.multipliers - d.multipliers).max(initial=0.0) <= 1e-9 * scale)


def _same_certificate(c, d) -> bool:
    return (c.status == d.status and np.array_equal(c.a, d.a) and np.array_equal(c.multipliers, d.multipliers)
            and c.active == d.active and c.primal_residual == d.primal_residual and c.dual_residual == d.dual_residual
            and c.gap == d.gap and c.objective == d.objective
            and np.array_equal(c.farkas, d.farkas) and c.infeasibility == d.infeasibility)


def test_scalar_fast_path_gives_the_general_certificate(instances):
    """a0 strictly inside (the optimum of rows tightened by 0.05 |g_i|) and a0 on the boundary (the
    optimum itself): the daqp engine (which returns a feasible a0 at once) and the exact engine give the
    same certificate."""
    a0, G, h, W, infeasible, sol = instances
    f = np.flatnonzero(~infeasible)[:3000]
    tight = solve_qp2_batch(a0[f], G[f], h[f] - 0.05 * np.linalg.norm(G[f], axis=2), W=W[f])
    inside = [(tight.a[i], G[k], h[k], W[k]) for i, k in enumerate(f) if tight.status[i] == Status.OPTIMAL.code]
    boundary = [(sol.a[k], G[k], h[k], W[k]) for k in f[:1000]]
    assert len(inside) > 2000
    fast = [solve_qp2(x, g, hh, W=w) for x, g, hh, w in inside + boundary]
    general = [solve_qp2(x, g, hh, W=w, engine="exact") for x, g, hh, w in inside + boundary]
    assert all(_close_certificate(c, d) for c, d in zip(fast, general))
    for c, (x, *_rest) in zip(fast[: len(inside)], inside):  # strictly inside: a0 itself, nothing active
        assert c.accepted() and c.active == () and np.array_equal(c.a, x) and not c.multipliers.any()
        assert c.primal_residual == c.dual_residual == c.gap == c.objective == 0.0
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
    got = np.array([(c.primal_residual, c.dual_residual, c.gap) for c in cs])
    assert np.abs(got - np.stack([mv, st, co], axis=1)).max() <= 1e-15
    assert all(c.status == "optimal" and c.accepted() for c in cs)
    assert np.abs(A - sol.a[f]).max() <= 1e-12
    assert np.all(L >= 0.0)
    assert all(c.active == tuple(np.flatnonzero(sol.active[k])) for c, k in zip(cs, f))
    obj = np.einsum("ni,nij,nj->n", A - a0[f], W[f], A - a0[f])
    assert np.abs(np.array([c.objective for c in cs]) - obj).max() <= 1e-12 * max(1.0, obj.max())


def test_scalar_accepts_lists_identity_weight_and_zero_rows(engine):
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
        assert abs(c.primal_residual - mv[0]) <= 1e-15 and abs(c.gap - co[0]) <= 1e-15
        assert abs(c.dual_residual - st[0]) <= 1e-15
    # integers are numbers too
    c = solve_qp2([3, 3], [[1, 0], [0, 1]], [1, 1], W=[[2, 0], [0, 1]])
    assert c.accepted() and c.a.tolist() == [1.0, 1.0]


def test_scalar_certificate_is_a_frozen_qpcertificate(engine):
    import dataclasses

    c = solve_qp2([3.0, 3.0], [[1.0, 0.0], [0.0, 1.0]], [1.0, 1.0])
    assert type(c) is QP2Solution
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.status = Status.NUMERICAL
    d = dataclasses.replace(c, status="numerical")
    assert d.status == Status.NUMERICAL and not d.accepted() and c.accepted()
    assert c.certificate.accepted() and not d.certificate.accepted() and c.certificate.gap == c.gap
    assert c.active == (0, 1) and np.allclose(c.multipliers, [4.0, 4.0])


def test_scalar_bad_input_says_what_to_fix(engine):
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
    assert np.abs(np.array([c.primal_residual for c in cs]) - mv).max() <= 1e-15
    assert all(c.dual_residual == 0.0 and c.gap == 0.0 and c.objective == 0.0 for c in cs)


def test_vertex_far_out_between_nearly_parallel_rows(engine):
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
        b = solve_qp2_batch(a0[None], G[None], h[None], W=W, method=method).solution(0)
        assert b.accepted() and b.active == (0, 1) and np.abs(b.a - c.a).max() <= 1e-10 * np.abs(c.a).max()
    assert c.accepted() and c.active == (0, 1)
    r = qpsolvers.solve_problem(qpsolvers.Problem(2 * W, -2 * W @ a0, G, h), solver="daqp")
    assert r.found and np.abs(r.x - c.a).max() <= 1e-10 * np.abs(c.a).max()


# ----------------------------------------------------------------------------------------------------
# the scalar engines (daqp behind safeopt's certificate, and the exact solver on one instance)
# ----------------------------------------------------------------------------------------------------
@pytest.fixture(params=["daqp", "exact"])
def engine(request, monkeypatch):
    """Run a test on both engines of solve_qp2 (``solve_qp2`` in the test module takes the engine)."""
    import sys

    from safeopt.solvers import qp2

    module = sys.modules[__name__]
    monkeypatch.setattr(module, "solve_qp2", lambda *a, **k: qp2.solve_qp2(*a, engine=request.param, **k))
    return request.param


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


def test_both_engines_give_the_same_answer(instances):
    """All 10^4 instances (10% infeasible) and degenerate variants of 1500 of them: the daqp engine and the
    exact engine agree on the status and the answer; every optimal answer is certified; on the original
    instances both are the vectorised solver's answer."""
    from safeopt.solvers.qp2 import solve_qp2 as solve

    a0, G, h, W, infeasible, sol = instances
    cases = [(a0[k], G[k], h[k], W[k]) for k in range(N)]
    for k in range(0, N, 7)[:1500]:
        cases += _degenerate_variants(a0, G, h, W, sol, k)
    statuses = []
    for x, g, hh, w in cases:
        c, d = solve(x, g, hh, W=w), solve(x, g, hh, W=w, engine="exact")
        assert c.status == d.status and c.accepted() == d.accepted() == (c.status == "optimal")
        if c.status == "optimal":
            assert np.abs(c.a - d.a).max() <= 1e-9 * max(1.0, float(np.abs(d.a).max()))
        else:
            assert _same_certificate(c, d)
        statuses.append(c.status)
    assert statuses.count("infeasible") >= int(infeasible.sum()) and "optimal" in statuses
    got = [solve(a0[k], G[k], h[k], W=W[k]) for k in range(N)]
    assert np.array_equal(np.array([c.status for c in got]) == "infeasible", sol.status == Status.INFEASIBLE.code)
    assert np.abs(np.array([c.a for c in got]) - sol.a).max() <= 1e-12
    assert np.abs(np.array([c.multipliers for c in got]) - sol.multipliers).max() <= 1e-9 * max(
        1.0, float(sol.multipliers.max()))


def test_engines_agree_on_special_instances(engine):
    """Hand-made degenerate, infeasible and far-out instances through both engines (fixture), checked for the
    expected answers."""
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
    assert np.allclose(solve_qp2(*cases[0][:3]).a, [1.0, 1.0], atol=1e-12)
    assert np.allclose(solve_qp2(*cases[6][:3]).a, [1.0, 0.0], atol=1e-15)


def test_unknown_engine_is_a_model_error():
    with pytest.raises(ModelError, match="unknown engine 'numba'"):
        solve_qp2([0.0, 0.0], [[1.0, 0.0]], [1.0], engine="numba")


def test_a_numerically_singular_weight_is_a_model_error_on_every_path():
    """det(W) > 0 in floating point, but the Cholesky pivot w22 - (w21 / sqrt(w11))^2 rounds to <= 0."""
    import math

    w11, w21, w22 = 0.5056378869683275, -9.669447289429417, 184.91140259216874  # found by a search
    assert w11 * w22 - w21 * w21 > 0.0 and not w22 - (w21 / math.sqrt(w11)) ** 2 > 0.0
    W = np.array([[w11, w21], [w21, w22]])
    for G, h in ((np.array([[1.0, 0.0]]), np.array([-1.0])), (np.array([[1.0, 0.0], [-1.0, 0.0]]),
                                                              np.array([-1.0, -1.0]))):  # infeasible too
        for engine in ("daqp", "exact"):
            with pytest.raises(ModelError, match="numerically singular"):
                solve_qp2(np.zeros(2), G, h, W=W, engine=engine)
        with pytest.raises(ModelError, match="numerically singular"):
            solve_qp2_batch(np.zeros((1, 2)), G[None], h[None], W=W)


# ----------------------------------------------------------------------------------------------------
# the certificate: one residual function, compiled or not
# ----------------------------------------------------------------------------------------------------
def test_compiled_and_plain_residuals_are_the_same(instances):
    """The residual loop compiled by numba and the same source run as plain Python give the same
    residuals bit for bit, on the QP and on a soft QP (slacks on the first rows)."""
    a0, G, h, W, infeasible, sol = instances
    k = np.arange(0, N, 13)
    args = (a0[k], G[k], h[k], W[k], sol.a[k], sol.multipliers[k])
    for extra in ({}, {"slack": np.abs(np.sin(np.arange(k.size * 3))).reshape(-1, 3), "rho": 2.5}):
        fast = qp2_residuals(*args, **extra)
        plain = qp2_residuals(*args, compiled=False, **extra)
        assert all(np.array_equal(x, y) for x, y in zip(fast, plain))
    ok = sol.status[k] == Status.OPTIMAL.code
    assert max(float(x[ok].max()) for x in qp2_residuals(*args)) <= 1e-12


def test_plain_residuals_when_numba_is_missing(monkeypatch, instances):
    """numba not importable: the certificate runs as plain Python (the same source), with a warning that
    says so, and gives the compiled residuals bit for bit."""
    import sys

    from safeopt.solvers.qp2 import jit

    a0, G, h, W, infeasible, sol = instances
    want = qp2_residuals(a0[:50], G[:50], h[:50], W[:50], sol.a[:50], sol.multipliers[:50])
    jit.compiled.cache_clear()
    monkeypatch.setitem(sys.modules, "numba", None)
    with pytest.warns(UserWarning, match="numba is not importable"):
        got = qp2_residuals(a0[:50], G[:50], h[:50], W[:50], sol.a[:50], sol.multipliers[:50])
    monkeypatch.undo()
    jit.compiled.cache_clear()
    assert all(np.array_equal(x, y) for x, y in zip(want, got))


def test_import_compiles_nothing():
    """``import safeopt`` and the solver package import no numba, nor does a call whose a0 is feasible; the
    first computed certificate does (fresh interpreter)."""
    import subprocess
    import sys

    code = ("import sys, safeopt, safeopt.solvers.qp2 as Q; print('numba' in sys.modules); "
            "c = Q.solve_qp2([0.5, 0.5], [[1.0, 0.0], [0.0, 1.0]], [1.0, 1.0]); "
            "print('numba' in sys.modules, c.accepted()); "
            "c = Q.solve_qp2_batch([[3.0, 3.0]], [[[1.0, 0.0], [0.0, 1.0]]], [[1.0, 1.0]]); "
            "print('numba' in sys.modules, bool(c.accepted()[0]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split("\n")[:3] == ["False", "False True", "True True"]


def test_soft_residuals_follow_their_formula():
    """One soft row with slack s: the violation counts h + s, and the slack's stationarity |2 rho s - lambda|."""
    a0, a = np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]])
    G, h = np.array([[[1.0, 0.0], [0.0, 1.0]]]), np.array([[0.5, 3.0]])
    # x = 1 <= 0.5 + s with s = 0.5; stationarity 2 (a - a0) + lambda g_0 = 0 -> lambda = -2: take 2 rho s = 2
    mv, st, co = qp2_residuals(a0, G, h, np.eye(2), a, np.array([[-2.0, 0.0]]), slack=np.array([[0.5]]), rho=2.0)
    assert mv[0] == 0.0 and st[0] == pytest.approx((4.0 + 2.0) / 2.0)  # |2 rho s - lambda| = 4, plus neg = 2
    mv, st, co = qp2_residuals(a0, G, h, np.eye(2), a, np.array([[0.0, 0.0]]), slack=np.array([[0.25]]), rho=2.0)
    assert mv[0] == pytest.approx(0.25 / 3.0) and st[0] == pytest.approx(2.0 / 2.0)  # R = max(1, 3 / 1)


# ----------------------------------------------------------------------------------------------------
# units, wedges and conditioning
# ----------------------------------------------------------------------------------------------------
def _scaled(a0, G, h, W, rng, kind: str, kmax: int):
    """The instances with rows, W or units scaled by 10^k, k integer in [-kmax, kmax]; returns the data and
    the unit factor u (the solution of the scaled instance is u times the original one)."""
    n, m = h.shape
    u = np.ones(n)
    if kind == "rows":
        f = 10.0 ** rng.integers(-kmax, kmax + 1, (n, m)).astype(float)
        return a0, G * f[..., None], h * f, W, u
    if kind == "W":
        return a0, G, h, W * 10.0 ** rng.integers(-kmax, kmax + 1, n).astype(float)[:, None, None], u
    u = 10.0 ** rng.integers(-kmax, kmax + 1, n).astype(float)
    return a0 * u[:, None], G, h * u[:, None], W, u


@pytest.mark.parametrize("kind", ["rows", "W", "units"])
def test_answers_do_not_depend_on_units(instances, kind):
    """Rows, W or units scaled by 10^k (k up to 150, random per instance and row): every instance keeps its
    status, its certificate passes or fails as before, and its answer is the rescaled original one."""
    a0, G, h, W, infeasible, sol = instances
    rng = np.random.default_rng({"rows": 1, "W": 2, "units": 3}[kind])
    A0, GG, H, WW, u = _scaled(a0, G, h, W, rng, kind, 150)
    s = solve_qp2_batch(A0, GG, H, W=WW)
    assert np.array_equal(s.status, sol.status)
    assert np.array_equal(s.accepted(), sol.accepted())
    ok = sol.status == Status.OPTIMAL.code
    err = np.abs(s.a[ok] / u[ok, None] - sol.a[ok]).max(axis=1) / np.maximum(1.0, np.abs(sol.a[ok]).max(axis=1))
    assert err.max() <= 1e-12
    for k in range(0, N, 97):
        c = solve_qp2(A0[k], GG[k], H[k], W=WW[k])
        assert c.status == s.solution(k).status and c.accepted() == bool(sol.accepted()[k])
        assert np.abs(c.a / u[k] - sol.a[k]).max() <= 1e-12 * max(1.0, float(np.abs(sol.a[k]).max()))


def test_the_edges_of_scale():
    """A row of norm 1e-170 (was reported infeasible), rows of 1e155 (were optimal with NaN residuals), a
    1e-6 violation under W = 1e-14 I (was missed) and W = 1e-171 I (was refused as not positive definite)."""
    G, h = np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([1.0, 1.0])
    ref = solve_qp2_batch(np.array([[3.0, 2.0]]), G[None], h[None]).solution(0)
    for factor in (1e-170, 1e155):
        c = solve_qp2_batch(np.array([[3.0, 2.0]]), (G * factor)[None], (h * factor)[None]).solution(0)
        assert c.status == "optimal" and c.accepted() and np.allclose(c.a, ref.a, rtol=1e-14)
        assert np.isfinite([c.primal_residual, c.dual_residual, c.gap]).all()
    a0 = np.array([[1.0 + 1e-6, 0.0]])
    for w in (1e-14, 1e-171):
        c = solve_qp2_batch(a0, G[None], h[None], W=w * np.eye(2)).solution(0)
        assert c.status == "optimal" and c.accepted() and c.a[0] == pytest.approx(1.0, abs=1e-15)
        assert c.active == (0,)


def _wedge_instances(rng, n: int):
    """n wedges: two nearly antiparallel rows (1/sin(angle) around 1.3e5) through the vertex (-1/32, 5/64),
    cond(W) = 80, and a0 chosen so that the vertex is the optimum (positive multipliers on both rows)."""
    v = np.array([-1.0 / 32.0, 5.0 / 64.0])
    out = []
    for _ in range(n):
        th, d = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(0.5, 2.0) / 1.3e5
        G = np.array([[np.cos(th), np.sin(th)], [-np.cos(th + d), -np.sin(th + d)]]) * rng.uniform(0.3, 3.0, (2, 1))
        Q = np.linalg.qr(rng.normal(size=(2, 2)))[0]
        W = Q @ np.diag([1.0, 80.0]) @ Q.T
        W = 0.5 * (W + W.T)
        a0 = v + np.linalg.solve(2.0 * W, G.T @ rng.uniform(0.1, 2.0, 2))
        out.append((a0, G, G @ v, W))
    return v, out


def test_a_wedge_of_nearly_antiparallel_rows_is_solved(engine):
    """The vertex of a wedge lies on its own rows only to about eps |z| / sin(angle): the feasibility
    tolerance grows with 1/sin(angle), so the wedge is solved and certified (it was "failed" on every path).
    The optimum of a wedge is determined only to about 1/sin(angle) times the rounding of its rows: a
    point within 1e-6 of the vertex whose certificate passes is the answer to that accuracy."""
    v, cases = _wedge_instances(np.random.default_rng(13), 300)
    for a0, G, h, W in cases:
        c = solve_qp2(a0, G, h, W=W)
        assert c.status == "optimal" and c.accepted() and np.abs(c.a - v).max() <= 1e-6
        b = solve_qp2_batch(a0[None], G[None], h[None], W=W, method="enumerate").solution(0)
        assert b.accepted() and np.abs(b.a - v).max() <= 1e-6


def test_ill_conditioned_weights_are_certified():
    """cond(W) in 1e7-1e9: stationarity is exact only to about eps cond(W); the acceptance tolerance grows
    with the conditioning, so correct answers are no longer rejected (14% were), and enumeration confirms them."""
    from safeopt.solvers.qp2 import COND_FACTOR, acceptance_tolerance, conditioning

    rng = np.random.default_rng(17)
    n = 4000
    a0, G, h, _, _ = random_qp2_instances(rng, n, infeasible_share=0.0)
    kappa = 10.0 ** rng.uniform(7.0, 9.0, n)
    Q = np.linalg.qr(rng.normal(size=(n, 2, 2)))[0]
    W = np.einsum("nij,nj,nkj->nik", Q, np.stack([np.ones(n), kappa], axis=1), Q)
    W = 0.5 * (W + W.transpose(0, 2, 1))
    assert np.allclose(conditioning(W), kappa, rtol=1e-6)
    s = solve_qp2_batch(a0, G, h, W=W)
    assert np.all(s.status == Status.OPTIMAL.code) and np.all(s.accepted())
    assert np.any(s.dual_residual > 1e-9)  # the answers the fixed tolerance used to reject
    assert np.all(s.dual_residual <= acceptance_tolerance(1e-9, kappa) / 4.0)
    assert float(acceptance_tolerance(1e-9, 80.0)) == 1e-9 and COND_FACTOR * np.finfo(float).eps * 1e9 > 1e-6
    enum = solve_qp2_batch(a0, G, h, W=W, method="enumerate")  # the reference: every candidate
    assert np.all(enum.accepted()) and np.abs(enum.a - s.a).max() <= 1e-9 * max(1.0, float(np.abs(s.a).max()))


# ----------------------------------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------------------------------
def test_complex_input_is_refused():
    G, h = np.array([[1.0, 0.0]]), np.array([1.0])
    with pytest.raises(ModelError, match="a0 must be real, got complex"):
        solve_qp2_batch(np.array([[1.0 + 1e-3j, 0.0]]), G[None], h[None])
    with pytest.raises(ModelError, match="G must be real, got complex"):
        solve_qp2([0.0, 0.0], G * (1.0 + 1j), h)
    with pytest.raises(ModelError, match="W must be real, got complex"):
        solve_qp2_batch(np.zeros((1, 2)), G[None], h[None], W=np.eye(2) * 1j)
    with pytest.raises(ModelError, match="lam must be real, got complex"):
        qp2_residuals(np.zeros((1, 2)), G[None], h[None], np.eye(2), np.zeros((1, 2)), np.array([[1j]]))


def test_an_empty_g_of_the_wrong_width_is_refused():
    with pytest.raises(ModelError, match=r"expects a0 \(2,\), G \(m, 2\)"):
        solve_qp2([0.0, 0.0], np.zeros((0, 3)), np.zeros(0))
    with pytest.raises(ModelError, match=r"G must have shape \(n, m, 2\)"):
        solve_qp2_batch(np.zeros((1, 2)), np.zeros((1, 0, 3)), np.zeros((1, 0)))
    c = solve_qp2([1.0, 2.0], np.zeros((0, 2)), np.zeros(0))  # the right width: a0 is optimal
    assert c.accepted() and c.a.tolist() == [1.0, 2.0]


@pytest.mark.parametrize("chunk", [0, -1, 2.5, True, "64"])
def test_chunk_must_be_a_positive_integer(chunk):
    G, h = np.array([[[1.0, 0.0]]]), np.array([[1.0]])
    with pytest.raises(ModelError, match=r"chunk must be a positive integer \(instances per block\), got"):
        solve_qp2_batch(np.zeros((1, 2)), G, h, chunk=chunk)


def test_residuals_validate_their_input():
    a0, G, h, a, lam = np.zeros((1, 2)), np.array([[[1.0, 0.0]]]), np.array([[1.0]]), np.zeros((1, 2)), np.zeros((1, 1))
    for rho in (-1.0, np.nan, np.inf):
        with pytest.raises(ModelError, match="rho must be a finite number >= 0"):
            qp2_residuals(a0, G, h, np.eye(2), a, lam, slack=np.zeros((1, 1)), rho=rho)
    with pytest.raises(ModelError, match="a0 contains NaN or inf"):
        qp2_residuals(np.array([[np.nan, 0.0]]), G, h, np.eye(2), a, lam)
    with pytest.raises(ModelError, match=r"lam must have shape \(1, 1\)"):
        qp2_residuals(a0, G, h, np.eye(2), a, np.zeros((1, 2)))
    with pytest.raises(ModelError, match=r"slack must have shape \(n, q\)"):
        qp2_residuals(a0, G, h, np.eye(2), a, lam, slack=np.zeros((1, 2)))
    with pytest.raises(ModelError, match=r"G must have shape \(n, m, 2\)"):
        qp2_residuals(a0, G[0], h, np.eye(2), a, lam)
