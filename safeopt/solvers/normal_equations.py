"""The normal matrix ``A D A'`` of an interior-point method: assembly, factorisation and solves.

An interior-point iteration on ``A x = b, x >= 0`` solves ``(A D A' + reg I) dy = r`` for a positive
diagonal ``D`` that changes every iteration while the sparsity pattern does not. This module does the
three parts of that solve once and well:

* **Assembly by a fixed map.** Every entry of the lower triangle of ``A_s D A_s'`` is a linear function
  of ``D``: ``M_ik = sum_j A_ij A_kj D_j``. The map ``B`` (``nnz(tril M) x n``, entries ``A_ij A_kj``) is
  built once, so each iteration's values are one sparse product ``B @ D`` (no sparse-times-sparse
  product, no pattern recomputation). When ``B`` would be much larger than ``M`` (columns with many
  entries), the product is formed directly instead.
* **Dense rows by a Schur complement.** Rows with many entries (the imitation LP's feature rows) would
  couple every state in the factor. They are kept out of it: with ``A = [A_s; A_d]`` (``k`` dense rows
  last) the normal matrix is ``[[M_ss, M_sd], [M_sd', M_dd]]``; only ``M_ss`` is factored, and the
  ``k x k`` Schur complement ``M_dd - M_sd' M_ss^{-1} M_sd`` is formed densely from ``k`` extra solves.
* **A supernodal Cholesky factor** (CHOLMOD, through cvxopt) with its symbolic analysis (fill-reducing
  ordering) done once and reused; where cvxopt is not installed, QDLDL (same reuse) and then SuperLU.
  On a 200 x 200 gridworld's flow matrix (``4 x 10^4`` rows) a numeric CHOLMOD factor takes about
  0.05 s against 0.36 s for QDLDL.

A failed factorisation (a pivot that is not positive) is retried with a larger regularisation and then
with the next backend; if every backend fails, :class:`~safeopt.errors.SolverError` is raised. The
solve is not refined here: the caller refines against the unregularised matrix (the IPM does one step).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from safeopt.errors import SolverError
from safeopt.solvers.status import Status

__all__ = ["NormalEquations", "FACTOR_BACKENDS"]

#: Factorisation backends, in the order they are tried.
FACTOR_BACKENDS = ("cholmod", "qdldl", "superlu")

# The map B is used while nnz(B) <= this many times nnz(tril M) (plus a constant); beyond, direct products.
_MAP_GROWTH = 40


def _cholmod():
    try:
        import cvxopt
        import cvxopt.cholmod
    except ImportError:  # pragma: no cover - cvxopt is a dependency; the fallbacks are tested directly
        return None
    return cvxopt


def _lower_pattern(As: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, columns and keys ``col * m + row`` (increasing: CCS order) of ``tril(|A_s| |A_s|' + I)``,
    a superset of the pattern of ``tril(A_s D A_s')`` for every ``D`` (no cancellation can hide an entry)
    with the whole diagonal (where the regularisation goes)."""
    m = As.shape[0]
    absA = abs(As)
    pattern = sp.tril(absA @ absA.T + sp.identity(m), format="csc")
    pattern.sort_indices()
    rows = pattern.indices.astype(np.int64)
    cols = np.repeat(np.arange(m, dtype=np.int64), np.diff(pattern.indptr))
    return rows, cols, cols * m + rows


def _lower_pattern_map(As: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, sp.csr_matrix] | None:
    """Rows, columns (CCS order: by column, then row) of ``tril(A_s A_s')`` with its full diagonal, and
    the map ``B`` with ``values = B @ D``; ``None`` when ``B`` would be too large (module docstring).

    The pattern is :func:`_lower_pattern`'s; each product ``A_ij A_kj`` of a column ``j`` is placed by a
    binary search of its key in it.
    """
    m, n = As.shape
    Ac = As.tocsc()
    Ac.sort_indices()
    deg = np.diff(Ac.indptr)
    n_pairs = int((deg * (deg + 1) // 2).sum())
    if n_pairs > _MAP_GROWTH * max(As.nnz, 1) + 10**6:
        return None
    rows, cols, keys = _lower_pattern(As)
    start, ri, vals = Ac.indptr[:-1], Ac.indices.astype(np.int64), Ac.data
    I_parts, K_parts, J_parts, V_parts = [], [], [], []
    dmax = int(deg.max(initial=0))
    for p in range(dmax):
        for q in range(p, dmax):
            j = np.flatnonzero(deg > q)
            ip, iq = start[j] + p, start[j] + q
            # rows sorted within a column: ri[iq] >= ri[ip], so (ri[iq], ri[ip]) is in the lower triangle
            I_parts.append(ri[iq])
            K_parts.append(ri[ip])
            J_parts.append(j)
            V_parts.append(vals[iq] * vals[ip])
    if not I_parts:
        return rows, cols, sp.csr_matrix((keys.size, n))
    pos = np.searchsorted(keys, np.concatenate(K_parts) * m + np.concatenate(I_parts))
    B = sp.csr_matrix((np.concatenate(V_parts), (pos, np.concatenate(J_parts))), shape=(keys.size, n))
    return rows, cols, B


class NormalEquations:
    """Factor and solve ``A D A' + reg I`` for a fixed ``A`` and varying positive ``D``.

    Parameters
    ----------
    A:
        ``(m, n)`` sparse constraint matrix whose last ``n_dense`` rows are dense (module docstring).
    n_dense:
        Number of trailing rows handled by the Schur complement.
    backend:
        ``"auto"`` (CHOLMOD, then QDLDL, then SuperLU) or one of :data:`FACTOR_BACKENDS` to force it
        (the later ones remain fallbacks).
    """

    def __init__(self, A: sp.spmatrix, n_dense: int = 0, *, backend: str = "auto") -> None:
        if backend != "auto" and backend not in FACTOR_BACKENDS:
            raise SolverError(f"unknown factorisation backend {backend!r}; use 'auto' or one of "
                              f"{', '.join(FACTOR_BACKENDS)}.", solver="normal equations", status=Status.UNSUPPORTED,
                              reason="bad option")
        A = sp.csr_matrix(A)
        m = A.shape[0]
        self.k = int(n_dense)
        self.ms = m - self.k
        self.As = A[: self.ms].tocsr()
        self.AsT = self.As.T.tocsr()
        self.Ad = A[self.ms :].toarray() if self.k else np.zeros((0, A.shape[1]))
        self._AdT = np.ascontiguousarray(self.Ad.T)
        mapped = _lower_pattern_map(self.As)
        if mapped is None:  # the same pattern, filled from a direct product every time
            self._map = None
            self._rows, self._cols, self._keys = _lower_pattern(self.As)
        else:
            self._rows, self._cols, self._map = mapped
        self._diag_pos = np.flatnonzero(self._rows == self._cols)
        order = ["cholmod", "qdldl", "superlu"] if backend == "auto" else \
            [backend] + [b for b in FACTOR_BACKENDS if b != backend]
        self._backends = [b for b in order if b != "cholmod" or _cholmod() is not None]
        self.backend = self._backends[0]
        self._symbolic = None  # CHOLMOD: (spmatrix, symbolic factor); QDLDL: its Solver
        self._factor = None
        self._DY = None  # CHOLMOD: Dg^{-1} L^{-1} P M_sd
        self._Msd = None
        self._schur = None

    # -- products with A (the dense rows as a dense block: half the time of one CSR product) -------------
    def dot(self, x: np.ndarray) -> np.ndarray:
        """``A x`` ``(m,)``."""
        if not self.k:
            return self.As @ x
        return np.concatenate([self.As @ x, self.Ad @ x])

    def tdot(self, y: np.ndarray) -> np.ndarray:
        """``A' y`` ``(n,)``."""
        if not self.k:
            return self.AsT @ y
        return self.AsT @ y[: self.ms] + self._AdT @ y[self.ms :]

    # -- assembly -------------------------------------------------------------------------------------
    def lower_values(self, D: np.ndarray) -> np.ndarray:
        """Values of ``tril(A_s D A_s')`` in the pattern's (CCS) order."""
        if self._map is not None:
            return self._map @ D
        full = (self.As @ sp.diags(D) @ self.AsT).tocoo()
        low = full.row >= full.col
        out = np.zeros(self._keys.size)
        out[np.searchsorted(self._keys, full.col[low].astype(np.int64) * self.ms + full.row[low])] = full.data[low]
        return out

    def matrix(self, D: np.ndarray) -> sp.csc_matrix:
        """The full symmetric ``A D A'`` (sparse; for tests and the fallbacks)."""
        low = sp.csc_matrix((self.lower_values(D), (self._rows, self._cols)), shape=(self.ms, self.ms))
        Mss = (low + low.T - sp.diags(low.diagonal())).tocsc()
        if not self.k:
            return Mss
        Msd, Mdd = self._dense_blocks(D)
        return sp.bmat([[Mss, sp.csc_matrix(Msd)], [sp.csc_matrix(Msd.T), sp.csc_matrix(Mdd)]], format="csc")

    def _dense_blocks(self, D):
        DAdT = D[:, None] * self.Ad.T
        return np.asarray(self.As @ DAdT), self.Ad @ DAdT

    # -- factorisation ---------------------------------------------------------------------------------
    def factor(self, D: np.ndarray, reg: float = 0.0) -> NormalEquations:
        """Factor ``A D A' + reg_eff I`` with ``reg_eff = max(reg, 1e-14 * max diag)``; returns ``self``.

        Raises :class:`~safeopt.errors.SolverError` if no backend can factor it.
        """
        D = np.asarray(D, dtype=float)
        vals = self.lower_values(D)
        dmax = float(np.max(vals[self._diag_pos], initial=0.0))
        base = max(reg, 1e-14 * dmax, 1e-300)
        while self._backends:
            name = self._backends[0]
            r = base
            for _ in range(5):
                try:
                    self._factor_with(name, vals, r)
                    break
                except (ArithmeticError, RuntimeError, ValueError, np.linalg.LinAlgError):
                    r = max(r * 1e3, 1e-12 * dmax)
            else:
                self._backends.pop(0)  # this backend cannot factor it: try the next one from now on
                self._symbolic = None
                continue
            self.backend = name
            break
        else:
            raise SolverError("the normal matrix A D A' could not be factored by any backend "
                              f"({', '.join(FACTOR_BACKENDS)}); try backend='clarabel'.",
                              solver="normal equations", status=Status.NUMERICAL, reason="factorisation failed")
        if self.k:
            Msd, Mdd = self._dense_blocks(D)
            if self._factor[0] == "cholmod":
                # M_ss = P' L Dg L' P: S = M_dd - Y' Dg^{-1} Y with Y = L^{-1} P M_sd (forward solves only)
                Y = self._half_solve(Msd)
                DY = self._cholmod_sys(Y, 6)
                S = Mdd - Y.T @ DY
                self._DY = DY
            else:
                X = self._solve_sparse(Msd)
                S = Mdd - Msd.T @ X
                self._DY = None
            S = 0.5 * (S + S.T)
            S[np.diag_indices_from(S)] += max(base, 1e-14 * float(np.max(np.abs(np.diag(S)), initial=0.0)))
            self._Msd = Msd
            try:
                self._schur = ("chol", np.linalg.cholesky(S))
            except np.linalg.LinAlgError:
                self._schur = ("pinv", np.linalg.pinv(S, hermitian=True))
        return self

    def _factor_with(self, name: str, vals: np.ndarray, reg: float) -> None:
        vals = vals.copy()
        vals[self._diag_pos] += reg
        if name == "cholmod":
            cvxopt = _cholmod()
            if self._symbolic is None or self._symbolic[0] != "cholmod":
                C = cvxopt.spmatrix(vals, self._rows, self._cols, (self.ms, self.ms))
                self._symbolic = ("cholmod", C, cvxopt.cholmod.symbolic(C))
            _, C, F = self._symbolic
            C.V = cvxopt.matrix(vals)
            cvxopt.cholmod.numeric(C, F)
            self._factor = ("cholmod", F)
        elif name == "qdldl":
            import qdldl

            upper = sp.csc_matrix((vals, (self._cols, self._rows)), shape=(self.ms, self.ms))
            if self._symbolic is None or self._symbolic[0] != "qdldl":
                self._symbolic = ("qdldl", qdldl.Solver(upper))
            else:
                self._symbolic[1].update(upper)
            self._factor = ("qdldl", self._symbolic[1])
        else:
            low = sp.csc_matrix((vals, (self._rows, self._cols)), shape=(self.ms, self.ms))
            M = (low + low.T - sp.diags(low.diagonal())).tocsc()
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                lu = spla.splu(M, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True},
                               diag_pivot_thresh=0.0)
            self._factor = ("superlu", lu)

    # -- solves ----------------------------------------------------------------------------------------
    def _cholmod_sys(self, rhs: np.ndarray, *systems: int) -> np.ndarray:
        """Apply CHOLMOD's partial solves ``systems`` in turn (7: ``x = P b``, 4: ``L x = b``, 6: ``Dg x = b``,
        5: ``L' x = b``, 8: ``x = P' b``)."""
        cvxopt = _cholmod()
        Bm = cvxopt.matrix(np.asfortranarray(rhs.reshape(self.ms, -1)))
        for system in systems:
            cvxopt.cholmod.solve(self._factor[1], Bm, sys=system)
        out = np.array(Bm)
        return out.ravel() if rhs.ndim == 1 else out

    def _half_solve(self, rhs: np.ndarray) -> np.ndarray:
        return self._cholmod_sys(rhs, 7, 4)

    def _solve_sparse(self, rhs: np.ndarray) -> np.ndarray:
        kind, F = self._factor
        rhs = np.asarray(rhs, dtype=float)
        if kind == "cholmod":
            cvxopt = _cholmod()
            Bm = cvxopt.matrix(np.asfortranarray(rhs.reshape(self.ms, -1)))
            cvxopt.cholmod.solve(F, Bm)
            out = np.array(Bm)
            return out.ravel() if rhs.ndim == 1 else out
        if kind == "qdldl":
            if rhs.ndim == 1:
                return F.solve(rhs)
            return np.column_stack([F.solve(rhs[:, i]) for i in range(rhs.shape[1])])
        return F.solve(rhs)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``(A D A' + reg I)^{-1} rhs`` for the last :meth:`factor`; ``rhs`` ``(m,)``."""
        if self._factor is None:
            raise SolverError("NormalEquations.solve called before factor().", solver="normal equations",
                              status=Status.NUMERICAL, reason="not factored")
        rhs = np.asarray(rhs, dtype=float)
        if not self.k:
            return self._solve_sparse(rhs)
        f, g = rhs[: self.ms], rhs[self.ms :]
        # block elimination: v = S^{-1} (g - M_sd' M_ss^{-1} f), u = M_ss^{-1} (f - M_sd v); with CHOLMOD's
        # M_ss = P' L Dg L' P and w = L^{-1} P f: M_sd' M_ss^{-1} f = DY' w and
        # u = P' L'^{-1} (Dg^{-1} w - DY v), one forward and one backward pass in all
        if self._DY is not None:
            w = self._half_solve(f)
            r = g - self._DY.T @ w
        else:
            r = g - self._Msd.T @ self._solve_sparse(f)
        kind, S = self._schur
        if kind == "chol":
            v = np.linalg.solve(S.T, np.linalg.solve(S, r))
        else:
            v = S @ r
        if self._DY is not None:
            u = self._cholmod_sys(self._cholmod_sys(w, 6) - self._DY @ v, 5, 8)
        else:
            u = self._solve_sparse(f - self._Msd @ v)
        return np.concatenate([u, v])
