"""The all-rows-at-once smoothing equals the per-track one, row by row (the metrics use it)."""

from __future__ import annotations

import numpy as np

from safeopt.merge.kinematics import (
    smoothed_derivative,
    smoothed_derivative_rows,
    smoothed_velocity,
    smoothed_velocity_rows,
)


def test_rows_equal_the_per_track_smoothing():
    rng = np.random.default_rng(5)
    n, W = 40, 60
    lengths = np.r_[1, 2, 3, 4, 5, 11, 12, 21, 22, W, rng.integers(1, W + 1, n - 10)]
    pos = np.cumsum(rng.normal(1.0, 0.3, (n, W)), axis=1)
    pos[np.arange(W)[None, :] >= lengths[:, None]] = np.nan  # a rollout's rows end in NaN
    pos[-1, 30] = np.nan  # a NaN inside ends the track for the derivatives
    lengths[-1] = W
    vel = smoothed_velocity_rows(pos, lengths)
    for deriv in (1, 2, 3):
        rows = smoothed_derivative_rows(pos, lengths, deriv)
        for i, k in enumerate(lengths):
            np.testing.assert_allclose(rows[i, :k], smoothed_derivative(pos[i, :k], deriv), rtol=0, atol=1e-12)
            assert np.isnan(rows[i, k:]).all()
    for i, k in enumerate(lengths[:-1]):
        np.testing.assert_allclose(vel[i, :k], smoothed_velocity(pos[i, :k]), rtol=0, atol=1e-12)
        assert (vel[i, k:] == 0).all()
    assert np.isnan(vel[0, 0])  # a single frame has no velocity
