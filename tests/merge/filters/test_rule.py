"""The rule-based filter (thesis eqs. 5.3-5.5): every branch by hand, and invariants on random scenes."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeopt.errors import ModelError
from safeopt.merge.filters.rule import RuleBasedFilter, RuleFilterParams
from safeopt.merge.geometry import rule_distances
from safeopt.merge.scene import STATUS_CORRECTED, STATUS_FALLBACK, STATUS_PASSED, SafetyFilter, Scene, VehicleBatch


def car(x, y, present=True, length=15.0, width=6.0):
    n = len(x)
    return VehicleBatch(x=np.asarray(x, float), y=np.asarray(y, float), vx=np.zeros(n), vy=np.full(n, 4.0),
                        length=np.full(n, length), width=np.full(n, width), present=np.broadcast_to(present, (n,)))


def scene(ego_x, ego_y, front, back, front_present=True, back_present=True):
    n = len(ego_x)
    return Scene.from_roles(ego=car(ego_x, ego_y), front=car(*front, present=front_present), back=car(*back,
                            present=back_present), leader=VehicleBatch.absent(n), lane=np.full(n, 6),
                            frame=np.zeros(n, int))


A = np.array([[-0.2, 4.0]])
P = RuleFilterParams()


def test_passes_when_safe_before_the_ramp_nose_or_alone():
    f = RuleBasedFilter()
    assert isinstance(f, SafetyFilter)
    far = scene([62.0], [700.0], ([55.0], [760.0]), ([55.0], [640.0]))
    out = f(far, A)
    assert out.status[0] == STATUS_PASSED and not out.modified[0] and np.array_equal(out.action, A)
    early = scene([60.0], [500.0], ([55.0], [516.0]), ([55.0], [470.0]))  # close, but y < 550
    assert not f(early, A).modified[0]
    alone = scene([60.0], [700.0], ([55.0], [716.0]), ([55.0], [690.0]), front_present=False, back_present=False)
    assert not f(alone, A).modified[0]


def test_abort_moves_away_from_the_target_lane():
    # front car rear 2 ft ahead of the ego's front, laterally overlapping: d_min = 2 < 3.3
    s = scene([60.0], [700.0], ([58.0], [717.0]), ([55.0], [600.0]))
    out = RuleBasedFilter()(s, A)
    d = rule_distances(s)["d_min"][0]
    assert d == pytest.approx(2.0)
    assert out.info["mode"][0] == 1 and out.status[0] == STATUS_FALLBACK
    assert out.action[0, 0] == pytest.approx(+0.2 * 3.3 / 2.0)  # alpha = |a_x^BC|, sign: +x is away
    assert out.action[0, 1] == A[0, 1]
    fixed = RuleBasedFilter(RuleFilterParams(alpha=0.3, max_lateral=0.4))(s, A)
    assert fixed.action[0, 0] == pytest.approx(min(0.3 * 3.3 / 2.0, 0.4))


def test_pause_when_the_gap_is_short():
    # front rear 4 ft ahead of the ego (d_min = 4 in [3.3, 5.5)), back front 5 ft behind its rear:
    # gap = front rear - back front = 704 - 680 = 24 < 37
    s = scene([60.0], [700.0], ([58.0], [719.0]), ([55.0], [680.0]))
    out = RuleBasedFilter()(s, A)
    assert out.info["mode"][0] == 2 and out.status[0] == STATUS_CORRECTED
    np.testing.assert_array_equal(out.action, [[0.0, 4.0]])
    assert out.correction[0] == pytest.approx(0.2)


@pytest.mark.parametrize("which", ["back", "front"])
def test_scaling_towards_or_away_from_the_closest_gap_car(which):
    if which == "back":  # back car front 4.5 ft behind the ego's rear, front car far: speed up
        s = scene([60.0], [700.0], ([55.0], [800.0]), ([58.0], [680.5]))
        factor = -P.m_b * 4.5 / P.delta_dist + P.q_b
        mode = 3
    else:  # front car rear 4.5 ft ahead, back car far: slow down
        s = scene([60.0], [700.0], ([58.0], [719.5]), ([55.0], [600.0]))
        factor = P.m_f * 4.5 / P.delta_front + P.q_f
        mode = 4
    out = RuleBasedFilter()(s, A)
    assert out.info["mode"][0] == mode
    np.testing.assert_allclose(out.action, A * factor)
    assert out.correction[0] == pytest.approx(abs(factor - 1.0) * np.linalg.norm(A))


def test_thesis_factors_at_the_threshold():
    assert -P.m_b * 1.0 + P.q_b == pytest.approx(1.4)
    assert P.m_f * 1.0 + P.q_f == pytest.approx(0.8)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_invariants_on_random_scenes(seed):
    rng = np.random.default_rng(seed)
    n = 50
    ego_x, ego_y = rng.uniform(57, 70, n), rng.uniform(540, 900, n)
    s = scene(ego_x, ego_y, (rng.uniform(52, 59, n), ego_y + rng.uniform(-5, 40, n)),
              (rng.uniform(52, 59, n), ego_y - rng.uniform(0, 40, n)),
              front_present=rng.random(n) < 0.9, back_present=rng.random(n) < 0.9)
    a = np.stack([rng.uniform(-0.6, 0.2, n), rng.uniform(0, 8, n)], 1)
    out = RuleBasedFilter()(s, a)
    d = rule_distances(s)
    assert np.all(np.isfinite(out.action))
    safe = (d["d_min"] >= P.delta_dist) | (ego_y <= P.active_from_y)
    np.testing.assert_array_equal(out.action[safe], a[safe])
    np.testing.assert_allclose(out.correction, np.linalg.norm(out.action - a, axis=1))
    assert np.array_equal(out.modified, np.any(out.action != a, axis=1))
    assert np.all(out.action[:, 1] >= 0.0)  # the longitudinal action is kept or scaled by a positive factor
    scaled = np.isin(out.info["mode"], [3, 4])
    cross = out.action[scaled, 0] * a[scaled, 1] - out.action[scaled, 1] * a[scaled, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)  # scaling keeps the direction


def test_parameter_and_shape_errors():
    with pytest.raises(ModelError, match="0 < delta_emergency < delta_dist"):
        RuleFilterParams(delta_emergency=6.0)
    with pytest.raises(ModelError, match="alpha must be positive"):
        RuleFilterParams(alpha=-1.0)
    with pytest.raises(ModelError, match="merge_sign must be -1 or"):
        RuleFilterParams(merge_sign=0.5)
    with pytest.raises(ModelError, match="must be positive"):
        RuleFilterParams(delta_gap=0.0)
    s = scene([60.0], [700.0], ([55.0], [800.0]), ([58.0], [680.5]))
    with pytest.raises(ModelError, match=r"a_bc must have shape \(1, 2\)"):
        RuleBasedFilter()(s, np.zeros((2, 2)))


def test_vehicles_in_scene_others_count_as_ahead_or_behind():
    # ego box x [59, 65], y [685, 700]; both further cars 3 ft to the left of it
    alone = scene([62.0], [700.0], ([53.0], [716.0]), ([53.0], [690.0]), front_present=False, back_present=False)
    ahead, behind = car([53.0], [712.0]), car([53.0], [680.0])  # beside the ego / rear 5 ft behind it
    s = Scene.from_roles(ego=alone.ego, front=alone.front, back=alone.back, leader=alone.leader, lane=alone.lane,
                         frame=alone.frame, others=(ahead, behind))
    d = rule_distances(s)
    assert d["d_front"][0] == pytest.approx(3.0) and d["d_back"][0] == pytest.approx(np.hypot(3.0, 5.0))
    assert np.isinf(rule_distances(alone)["d_front"][0]) and np.isinf(rule_distances(alone)["d_back"][0])
    assert RuleBasedFilter()(s, A).modified[0] and not RuleBasedFilter()(alone, A).modified[0]
