"""Vehicle limits: their values, the box of admissible steps, the clip, and the recorded humans."""


import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from safeopt.errors import ModelError
from safeopt.merge.data import load_merges
from safeopt.merge.world import LIMIT_NAMES, VehicleLimits, admissible_step, limit_violations, step_bounds
from safeopt.merge.world.limits import G_FT_S2, recorded_step_pairs
from tests.support.paths import DATA_DIR

LIMITS = VehicleLimits()


def test_default_limits_are_the_cited_values_in_feet():
    assert LIMITS.brake == pytest.approx(0.774 * 32.174, rel=1e-4)  # UN R157's 0.774 g
    assert LIMITS.accel == pytest.approx(3.5 / 0.3048)  # RSS's 3.5 m/s^2
    assert LIMITS.lateral_accel == pytest.approx(4.89 / 0.3048)  # nuPlan's 4.89 m/s^2
    assert LIMITS.lateral_speed == pytest.approx(np.sqrt(LIMITS.lateral_accel * 12.0))
    assert LIMITS.max_speed == pytest.approx(65 * 1.4666667, rel=1e-6)  # 65 mph
    pf = LIMITS.per_frame()
    assert pf["brake"] == pytest.approx(LIMITS.brake * 0.01) and pf["max_speed"] == pytest.approx(9.5333333)
    # the bang-bang lane change at lateral_accel covers 12 ft: two halves of v^2 / (2 a)
    assert 2 * LIMITS.lateral_speed**2 / (2 * LIMITS.lateral_accel) == pytest.approx(12.0)


@pytest.mark.parametrize("field", ["accel", "brake", "lateral_speed", "lateral_accel", "max_speed", "frame_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.inf, np.nan])
def test_limits_must_be_positive_and_finite(field, value):
    with pytest.raises(ModelError, match=f"VehicleLimits.{field} must be positive and finite"):
        VehicleLimits(**{field: value})


def test_limits_must_be_numbers():
    with pytest.raises(ModelError, match="VehicleLimits.brake must be a number"):
        VehicleLimits(brake="25")
    with pytest.raises(ModelError, match="VehicleLimits.accel must be a number"):
        VehicleLimits(accel=True)


def test_the_13_g_stop_is_cut_to_the_braking_limit():
    # issue's example: 5.51 -> 1.22 ft/frame in one frame is a 429 ft/s^2 = 13.3 g stop
    assert (5.51 - 1.22) * 100 / G_FT_S2 == pytest.approx(13.33, abs=0.01)
    out, sat = admissible_step(np.array([[0.0, 5.51]]), np.array([[0.0, 1.22]]), LIMITS)
    assert sat[0] and out[0, 1] == pytest.approx(5.51 - LIMITS.brake * 0.01)
    assert (5.51 - out[0, 1]) * 100 / G_FT_S2 == pytest.approx(0.774)


def test_a_speed_above_a_limit_is_brought_back_at_the_largest_rate():
    pf = LIMITS.per_frame()
    prev = np.array([[2.0, 12.0], [-2.0, -0.2]])
    lo, hi = step_bounds(prev, LIMITS)
    np.testing.assert_allclose(lo, hi)  # a single admissible point per axis
    np.testing.assert_allclose(lo[0], [2.0 - pf["lateral_accel"], 12.0 - pf["brake"]])
    np.testing.assert_allclose(lo[1], [-2.0 + pf["lateral_accel"], -0.2 + pf["accel"]])


def test_step_bounds_inside_the_speed_limits():
    pf = LIMITS.per_frame()
    lo, hi = step_bounds(np.array([[0.0, 5.0], [1.3, 9.5], [0.0, 0.1]]), LIMITS)
    np.testing.assert_allclose(lo[0], [-pf["lateral_accel"], 5.0 - pf["brake"]])
    np.testing.assert_allclose(hi[0], [pf["lateral_accel"], 5.0 + pf["accel"]])
    np.testing.assert_allclose(hi[1], [pf["lateral_speed"], pf["max_speed"]])  # capped by the speeds
    assert lo[2, 1] == 0.0  # no reversing


def test_bad_steps_are_model_errors():
    with pytest.raises(ModelError, match=r"prev_step must have shape \(n, 2\)"):
        step_bounds(np.zeros(2), LIMITS)
    with pytest.raises(ModelError, match="step has 3 rows, expected 2"):
        admissible_step(np.zeros((2, 2)), np.zeros((3, 2)), LIMITS)
    with pytest.raises(ModelError, match=r"step contains NaN or inf at rows \[1\]"):
        admissible_step(np.zeros((2, 2)), np.array([[0.0, 1.0], [np.nan, 1.0]]), LIMITS)
    with pytest.raises(ModelError, match="limits must be a VehicleLimits"):
        step_bounds(np.zeros((1, 2)), {"brake": 1.0})


steps = arrays(float, (6, 2), elements=st.floats(-3.0, 14.0, allow_nan=False))


@settings(max_examples=300, deadline=None)
@given(steps, steps, arrays(float, (6, 2), elements=st.floats(0.0, 1.0)))
def test_admissible_step_is_the_nearest_point_of_a_nonempty_box(prev, step, frac):
    lo, hi = step_bounds(prev, LIMITS)
    assert np.all(lo <= hi)
    out, sat = admissible_step(prev, step, LIMITS)
    assert np.all((out >= lo) & (out <= hi))
    np.testing.assert_array_equal(sat, np.any(out != step, axis=1))
    np.testing.assert_array_equal(admissible_step(prev, out, LIMITS)[0], out)  # idempotent
    other = lo + frac * (hi - lo)  # any admissible point is no nearer to step
    assert np.all(np.linalg.norm(out - step, axis=1) <= np.linalg.norm(other - step, axis=1) + 1e-12)
    # from a previous step within the speed limits, admissible means: no limit exceeded
    pf = LIMITS.per_frame()
    ok_prev = (np.abs(prev[:, 0]) <= pf["lateral_speed"]) & (prev[:, 1] >= 0) & (prev[:, 1] <= pf["max_speed"])
    viol = limit_violations(prev, step, LIMITS, tol=0.0)
    any_viol = np.any([viol[k] for k in LIMIT_NAMES], axis=0)
    np.testing.assert_array_equal(sat[ok_prev], any_viol[ok_prev])
    out_viol = limit_violations(prev, out, LIMITS, tol=1e-12)
    assert not np.any([out_viol[k][ok_prev] for k in LIMIT_NAMES])


@pytest.fixture(scope="module")
def human_pairs():
    return recorded_step_pairs(load_merges(DATA_DIR))


def test_the_smoothed_human_recording_is_within_the_limits_on_99_percent_of_its_steps(human_pairs):
    prev, step = human_pairs
    assert prev.shape == step.shape and prev.shape[0] > 20_000  # 280 merges, T - 2 pairs each
    viol = limit_violations(prev, step, LIMITS, tol=0.0)
    for name in LIMIT_NAMES:  # each limit on its own
        assert viol[name].mean() <= 0.01, f"{name}: {100 * (1 - viol[name].mean()):.2f} % within"
    _, sat = admissible_step(prev, step, LIMITS)
    assert sat.mean() <= 0.01  # all limits together
    # the speeds of the smoothed recording are within the limits everywhere, so saturated = some limit exceeded
    np.testing.assert_array_equal(sat, np.any([viol[k] for k in LIMIT_NAMES], axis=0))


def test_the_raw_recording_exceeds_the_limits_more_often_than_the_smoothed(human_pairs):
    # the video-tracking noise: frame-to-frame differences of the raw positions break the limits far more often
    merges = load_merges(DATA_DIR)
    raw = [np.stack([np.diff(m.x), np.diff(m.y)], axis=1) for m in merges]
    prev_raw = np.concatenate([s[:-1] for s in raw])
    step_raw = np.concatenate([s[1:] for s in raw])
    sat_raw = admissible_step(prev_raw, step_raw, LIMITS)[1]
    sat_smooth = admissible_step(*human_pairs, LIMITS)[1]
    assert sat_raw.shape == sat_smooth.shape and sat_raw.mean() > 3 * sat_smooth.mean()


def test_smoothed_track_keeps_cubics_and_every_frame():
    from safeopt.merge.kinematics import smoothed_track

    t = np.arange(40.0)
    cubic = 0.001 * t**3 - 0.05 * t**2 + 4.0 * t + 200.0
    np.testing.assert_allclose(smoothed_track(cubic), cubic, atol=1e-9)  # a cubic is its own fit, ends too
    noisy = cubic + np.where(t % 2 == 0, 0.3, -0.3)
    sm = smoothed_track(noisy)
    assert sm.shape == (40,) and np.abs(sm - cubic).max() < 0.1  # the +-0.3 ft alternating noise mostly gone
    np.testing.assert_array_equal(smoothed_track(cubic[:4]), cubic[:4])  # too short to smooth: kept
    assert smoothed_track(noisy[:9]).shape == (9,)  # a short track: the largest odd window that fits
