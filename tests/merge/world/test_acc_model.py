"""The closed world's car-following model: the ACC model (IIDM + CAH) of ``world.idm``, and lane keeping
that completes a lane change (``world.traffic.lane_keeping``)."""

import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.world.idm import IDMParams, idm_acceleration
from safeopt.merge.world.traffic import LANE5_CENTRE_FT, LANE_KEEP_STEP_FT, lane_centre, lane_keeping

P = IDMParams()
IIDM = IDMParams(coolness=0.0)


def _acc(p, v, gap, v_lead, a_lead=None):
    v, gap, v_lead = (np.atleast_1d(np.asarray(q, float)) for q in (v, gap, v_lead))
    return idm_acceleration(p, v, np.full(v.shape, p.v0), gap, v_lead,
                            None if a_lead is None else np.atleast_1d(np.asarray(a_lead, float)))


def test_the_desired_speed_is_the_free_road_one():
    assert P.v0 == pytest.approx(65.0 * 5280.0 / 3600.0)
    # on a free road from standstill the car accelerates at a; at v0 not at all
    assert _acc(P, 0.0, np.inf, 0.0)[0] == pytest.approx(P.max_acc_ft_s2)
    assert _acc(P, P.v0, np.inf, P.v0)[0] == pytest.approx(0.0, abs=1e-12)


def test_the_steady_state_is_s0_plus_v_t_at_every_speed():
    # the plain IDM at gap s0 + v T brakes (its free term is below 1); the IIDM does not: it keeps the
    # gap the lead-ins and lead-outs are planned at
    v = np.array([10.0, 25.0, 40.0, 60.0])
    gap = P.min_gap_ft + v * P.time_headway_s
    acc = _acc(P, v, gap, v)
    assert np.all(np.abs(acc) < 1e-9)
    plain = P.max_acc_ft_s2 * (1 - (v / P.v0) ** 4 - 1.0)
    assert np.all(plain < 0.0) and plain[-1] < -0.3  # -0.38 ft/s^2 at 60 ft/s


def test_a_faster_car_cutting_in_close_is_followed_by_comfortable_braking_not_full():
    # 40 ft/s, a car cuts in 3 ft ahead at 50 ft/s: the IIDM alone brakes at the model's maximum, the
    # ACC model at about the comfortable deceleration b (the gap is opening)
    full = _acc(IIDM, 40.0, 3.0, 50.0)[0]
    acc = _acc(P, 40.0, 3.0, 50.0)[0]
    assert full == pytest.approx(-P.max_brake_ft_s2)
    assert -1.2 * P.comfort_dec_ft_s2 < acc < 0.0


def test_a_slower_or_braking_leader_close_ahead_still_gets_full_braking():
    assert _acc(P, 40.0, 3.0, 0.0)[0] == pytest.approx(-P.max_brake_ft_s2)
    # the same faster leader braking hard: the CAH no longer lets the follower off
    soft = _acc(P, 40.0, 10.0, 45.0, a_lead=0.0)[0]
    hard = _acc(P, 40.0, 10.0, 45.0, a_lead=-20.0)[0]
    assert hard < soft


def test_the_model_is_finite_at_standstill_and_behind_a_stopped_car():
    acc = _acc(P, [0.0, 0.0, 5.0, 30.0], [10.0, 0.05, 0.0, -3.0], [0.0, 0.0, 0.0, 20.0], [0.0, 0.0, -5.0, 0.0])
    assert np.all(np.isfinite(acc)) and np.all(acc >= -P.max_brake_ft_s2 - 1e-12)


def test_bad_model_parameters_are_refused():
    with pytest.raises(ModelError, match="coolness"):
        IDMParams(coolness=1.0)
    with pytest.raises(ModelError, match="desired_speed"):
        IDMParams(desired_speed_ft_s=0.0)


def test_lane_keeping_completes_a_lane_change_and_otherwise_keeps_the_lane():
    c5 = LANE5_CENTRE_FT
    x = np.array([c5 + 0.3, 58.0, 50.0, 51.0, 58.0, c5])
    vx = np.array([0.0, 0.3, 0.3, -0.3, 0.05, 0.0])
    step = lane_keeping(x, vx)
    # back to the centre; a lane change to the right completed; moving back in is keeping the lane;
    # a lane change to the left completed; a drift below 1 ft/s is noise; at the centre: nothing
    np.testing.assert_allclose(step, [-LANE_KEEP_STEP_FT, LANE_KEEP_STEP_FT, LANE_KEEP_STEP_FT, -LANE_KEEP_STEP_FT,
                                      -LANE_KEEP_STEP_FT, 0.0])
    # once across the line it keeps the new lane's centre
    assert lane_centre(np.array([59.0]))[0] == pytest.approx(c5 + 12.0)
    assert lane_keeping(np.array([c5 + 12.0]), np.array([0.2]))[0] == 0.0
