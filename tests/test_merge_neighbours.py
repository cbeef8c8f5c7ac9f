"""The ego-relative neighbour pool: selection, de-duplication, and never seeing one's own recorded car."""

from dataclasses import replace

import numpy as np
import pytest
from test_merge_sim import constant, make_merge

from safeopt.errors import ModelError
from safeopt.merge.neighbours import _groups, build_pool, nearest
from safeopt.merge.sim import SimConfig, recorded_traffic, simulate


def two_merges():
    """A at y = 600 + 4t with back car at 560 + 4t; B 200 ft behind with a front car whose rear is at
    395 + 4t (front 410 + 4t with the assumed 15 ft); the same file and frames."""
    a = make_merge(T=40, y0=600.0, back=(55.0, 560.0, 40.0), mid="syn:1")
    b = make_merge(T=40, y0=400.0, back=(55.0, 300.0, 40.0), front=(55.0, 395.0, 40.0), mid="syn:2")
    return a, replace(b, vehicle_id=2)


def test_nearest_picks_the_closest_pool_cars_around_any_position():
    a, b = two_merges()
    rec = recorded_traffic([a, b], extra_frames=2)
    pool = build_pool(rec)
    g = _groups(rec)[:1]
    for ego_y, back_y, front_y in ((580.0, 560.0, None), (450.0, 410.0, 560.0), (350.0, 300.0, 410.0)):
        bi, fi = nearest(pool, g, np.array([ego_y]))
        assert pool.y[bi[0]] == pytest.approx(back_y)
        if front_y is None:
            assert fi[0] == -1
        else:
            assert pool.y[fi[0]] == pytest.approx(front_y)
    other_frame = g + 10_000
    assert nearest(pool, other_frame, np.array([450.0])) == (np.array([-1]), np.array([-1]))


def test_one_car_seen_as_a_front_and_as_a_back_is_kept_once_with_its_length():
    a = make_merge(T=20, y0=600.0, front=(55.0, 650.0, 40.0), mid="syn:1")  # rear of the car at 650 + 4t
    b = replace(make_merge(T=20, y0=700.0, back=(55.0, 668.0, 40.0), mid="syn:2"), vehicle_id=2)  # its front
    pool = build_pool(recorded_traffic([a, b], extra_frames=1))
    first = pool.group == pool.group.min()
    assert first.sum() == 1  # one car, not two
    assert pool.y[first][0] == pytest.approx(668.0) and pool.length[first][0] == pytest.approx(18.0)


def test_a_merge_never_sees_its_own_recorded_car():
    a, b = two_merges()
    # B's recorded front car IS A's recorded car (A drives in the 50-59 ft band)
    a = replace(a, x=np.full(a.n_frames, 58.0))
    b = replace(b, front_x=a.x.copy(), front_rear_y=a.y - a.length, front_present=np.ones(b.n_frames, bool),
                front_length=np.full(b.n_frames, a.length))
    rec = recorded_traffic([a, b], extra_frames=2)
    pool = build_pool(rec)
    assert set(pool.owner.tolist()) == {-1, 0}
    g = _groups(rec)
    # at frame 0 both egos stand just behind A's recorded car (front at 600; its back car's front at 560)
    bi, fi = nearest(pool, g, np.array([599.0, 590.0]), merge=np.array([0, 1]))
    assert pool.owner[fi[1]] == 0 and pool.y[fi[1]] == pytest.approx(600.0)  # B sees A's car ahead
    assert fi[0] == -1  # A does not see itself
    assert pool.y[bi[0]] == pytest.approx(560.0) and pool.y[bi[1]] == pytest.approx(560.0)
    ro = simulate(rec, constant(0.0, 4.0), config=SimConfig(neighbours="pool", extra_frames=2))
    assert ro.reason[0] != "collision_front"  # A drives exactly where its recording was


def test_pool_mode_sees_the_cars_around_a_lagging_ego():
    a, b = two_merges()
    rec = recorded_traffic([a, b], extra_frames=2)
    slow = constant(0.0, 2.0)  # A falls behind its recording by 2 ft per frame
    human = simulate(rec, slow, config=SimConfig(neighbours="human", extra_frames=2))
    pool = simulate(rec, slow, config=SimConfig(neighbours="pool", extra_frames=2))
    t = 30  # A's ego at 660, its recorded back car at 680: now ahead of it
    assert human.others["back"]["y"][0, t] == pytest.approx(680.0)
    assert pool.others["back"]["y"][0, t] <= pool.ego_y[0, t]
    assert pool.others["front"]["y"][0, t] == pytest.approx(680.0)
    with pytest.raises(ModelError, match="neighbours must be 'human' or 'pool'"):
        SimConfig(neighbours="all")


def test_second_nearest_cars_skip_a_car_recorded_twice():
    a, b = two_merges()
    # a third merge records a car 1 ft from B's back car (the same car, recorded slightly apart)
    c = replace(make_merge(T=40, y0=900.0, back=(55.5, 301.0, 40.0), mid="syn:3"), vehicle_id=3)
    rec = recorded_traffic([a, b, c], extra_frames=2)
    pool = build_pool(rec)
    g = _groups(rec)[:1]
    back, front, back2, front2 = nearest(pool, g, np.array([450.0]), second=True)
    assert pool.y[back[0]] == pytest.approx(410.0) and pool.y[front[0]] == pytest.approx(560.0)
    assert pool.y[back2[0]] in (pytest.approx(300.0), pytest.approx(301.0))  # one of the two records
    _, _, back3, _ = nearest(pool, g, np.array([405.0]), second=True)  # nearest behind: 300/301
    assert back3[0] == -1  # the other record of the same car is not a second car
    assert front2[0] == -1  # nothing recorded ahead of A's back car in that frame
