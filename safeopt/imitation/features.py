"""State-action features ``phi`` (thesis eqs. 3.22, 3.26, 4.5).

A reward is linear in the features, ``R(s, a) = w . phi(s, a)``. safeopt stores features as a sparse
CSR matrix ``Phi`` of shape ``(S*A, k)`` whose row ``s*A + a`` is ``phi(s, a)``; users may also pass a
dense ``(S, A, k)`` array or a dense/sparse ``(S*A, k)`` matrix, which :func:`feature_matrix` validates
and converts.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from safeopt.errors import ModelError
from safeopt.mdp.model import MDP, check_count, first_nonfinite, require_mdp

__all__ = [
    "feature_matrix",
    "identity_features",
    "state_features",
    "coordinate_features",
    "random_features",
    "feature_expectations",
]


def feature_matrix(mdp: MDP, phi) -> sp.csr_matrix:
    """Validate ``phi`` for ``mdp`` and return it as a CSR matrix ``(S*A, k)``.

    Accepts an ``(S, A, k)`` array, an ``(S*A, k)`` dense array or any scipy.sparse ``(S*A, k)`` matrix.

    Raises
    ------
    ModelError
        On a wrong shape, no features (``k == 0``) or non-finite entries (naming the first one).
    """
    S, A = mdp.n_states, mdp.n_actions
    if sp.issparse(phi):
        Phi = sp.csr_matrix(phi, dtype=float)
    else:
        try:
            arr = np.asarray(phi, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ModelError(f"phi must be a numeric array; could not convert it ({exc}).") from exc
        if arr.ndim == 3:
            if arr.shape[:2] != (S, A):
                raise ModelError(f"phi of shape (S, A, k) must start with ({S}, {A}); got {arr.shape}.")
            arr = arr.reshape(S * A, arr.shape[2])
        if arr.ndim != 2:
            raise ModelError(f"phi must have shape (S, A, k) or (S*A, k); got an array of shape {arr.shape}.")
        Phi = sp.csr_matrix(arr)
        if not np.all(np.isfinite(arr)):
            r, i = np.argwhere(~np.isfinite(arr))[0]
            raise ModelError(
                f"phi has a non-finite entry at (s={r // A}, a={r % A}), feature {i}: {arr[r, i]}; "
                "features must be finite numbers (replace NaN by a value or drop the feature)."
            )
    if Phi.shape[0] != S * A:
        raise ModelError(
            f"phi must have S*A = {S * A} rows (row s*A + a is phi(s, a)); got shape {Phi.shape}."
        )
    if Phi.shape[1] == 0:
        raise ModelError("phi has no features (k = 0); pass at least one feature column.")
    bad_entry = first_nonfinite(Phi, A)
    if bad_entry is not None:
        s, a, col, val = bad_entry
        raise ModelError(
            f"phi has a non-finite entry at (s={s}, a={a}), feature {col}: {val}; features must be finite numbers."
        )
    Phi.sum_duplicates()
    return Phi


def identity_features(mdp: MDP) -> sp.csr_matrix:
    """One indicator feature per state-action pair: ``Phi = I`` of size ``S*A`` (distribution matching)."""
    require_mdp(mdp, "identity_features")
    return sp.identity(mdp.n_states * mdp.n_actions, format="csr")


def state_features(mdp: MDP, *, sign: float = 1.0) -> sp.csr_matrix:
    """One-hot state features ``phi_i(s, a) = sign * 1(s == i)``, shape ``(S*A, S)``.

    Use ``sign=-1`` for cost features (LPAL treats features as rewards to be matched or exceeded).
    """
    require_mdp(mdp, "state_features")
    if not (np.isfinite(float(sign)) and float(sign) != 0.0):
        raise ModelError(f"sign must be a finite nonzero number (1 for visit counts, -1 for costs); got {sign!r}.")
    S, A = mdp.n_states, mdp.n_actions
    rows = np.arange(S * A)
    return sp.csr_matrix((np.full(S * A, float(sign)), (rows, rows // A)), shape=(S * A, S))


def coordinate_features(n_rows: int, n_cols: int, n_actions: int) -> sp.csr_matrix:
    """Gridworld coordinate features ``(row / (n_rows - 1), col / (n_cols - 1), 1)``, shape ``(S*A, 3)``.

    States are numbered ``row * n_cols + col`` (row 0 at the top), as in
    :class:`safeopt.envs.gridworld.GridWorld`; the constant third feature lets a reward carry an offset.
    """
    n_rows, n_cols = check_count(n_rows, "n_rows"), check_count(n_cols, "n_cols")
    n_actions = check_count(n_actions, "n_actions")
    S = n_rows * n_cols
    r, c = np.divmod(np.arange(S), n_cols)
    F = np.column_stack([r / max(n_rows - 1, 1), c / max(n_cols - 1, 1), np.ones(S)])
    return sp.csr_matrix(np.repeat(F, n_actions, axis=0))


def random_features(rng: np.random.Generator, mdp: MDP, k: int, *, density: float = 1.0) -> sp.csr_matrix:
    """``k`` random features uniform on ``[0, 1]``, shape ``(S*A, k)`` (benchmarks and tests).

    With ``density < 1`` each entry is kept with that probability (a sparse matrix).
    """
    k = check_count(k, "k (the number of features)")
    if not isinstance(rng, np.random.Generator):
        raise ModelError("rng must be a numpy.random.Generator, e.g. numpy.random.default_rng(0).")
    if not (0.0 < float(density) <= 1.0):
        raise ModelError(f"density must lie in (0, 1]; got {density!r}.")
    n = mdp.n_states * mdp.n_actions
    F = rng.random((n, int(k)))
    if density < 1.0:
        F *= rng.random((n, int(k))) < density
    return sp.csr_matrix(F)


def feature_expectations(mdp: MDP, mu, phi) -> np.ndarray:
    """``Phi^T mu``: the feature expectations ``v = sum_{s,a} mu(s, a) phi(s, a)`` (eq. 3.28), shape ``(k,)``.

    ``mu`` is an ``(S, A)`` occupancy measure (discounted: normalised, eq. 3.9; SSP: visit counts).
    """
    from safeopt.imitation.empirical import check_occupancy  # empirical imports this module

    Phi = feature_matrix(mdp, phi)
    mu = check_occupancy(mdp, mu, name="mu", flow=False)
    return np.asarray(Phi.T @ mu.ravel()).ravel()
