"""Every vehicle the closed world drives obeys the ego's vehicle limits: IDM held to them
(``world.idm.idm_step``), the world's saturated steps counted, and lead-ins without teleports."""


import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.metrics import episode_metrics
from safeopt.merge.scene import VehicleBatch
from safeopt.merge.sim import simulate
from safeopt.merge.world.entry import LEAD_IN_CLOSING_FT, lead_ins
from safeopt.merge.world.idm import IDMParams, idm_acceleration, idm_step
from safeopt.merge.world.limits import VehicleLimits, limit_violations, step_bounds
from safeopt.merge.world.motion import advance, initial_state
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import WorldConfig, episode_world
from tests.support.merge_worlds import recorded_car

LIMITS = VehicleLimits()


def test_idm_never_brakes_beyond_the_vehicle_limit():
    p = IDMParams()
    assert p.max_brake_ft_s2 == pytest.approx(LIMITS.brake)  # 0.774 g, no longer 9 m/s^2
    # 40 ft/s with a stopped car 3 ft ahead: IDM asks for far more than 0.774 g
    acc = idm_acceleration(p, np.array([40.0]), np.array([40.0]), np.array([3.0]), np.array([0.0]))
    assert acc[0] == pytest.approx(-LIMITS.brake)
    unbounded = IDMParams(max_brake_ft_s2=1e6, limits=None)
    prev = np.array([[-0.48, 4.0]])  # moving left at 4.8 ft/s; lane keeping wants +0.2 ft/frame
    want, sat0 = idm_step(unbounded, prev, np.array([0.2]), np.array([40.0]), np.array([3.0]), np.array([0.0]))
    assert not sat0[0] and want[0, 1] < 4.0 - 2 * LIMITS.brake * 0.01  # what IDM alone would do
    step, sat = idm_step(p, prev, np.array([0.2]), np.array([40.0]), np.array([3.0]), np.array([0.0]))
    assert sat[0]
    assert step[0, 1] == pytest.approx(4.0 - LIMITS.brake * 0.01)
    assert step[0, 0] == pytest.approx(-0.48 + LIMITS.lateral_accel * 0.01)
    assert not any(v[0] for v in limit_violations(prev, step, LIMITS).values())


def test_idm_steps_are_admissible_on_random_states():
    rng = np.random.default_rng(0)
    m = 2000
    p = IDMParams()
    prev = np.stack([rng.uniform(-1.3, 1.3, m), rng.uniform(0.0, 9.5, m)], axis=1)
    step, sat = idm_step(p, prev, rng.uniform(-0.2, 0.2, m), rng.uniform(1.0, 95.0, m),
                         np.where(rng.random(m) < 0.2, np.inf, rng.uniform(0.0, 200.0, m)), rng.uniform(0, 95.0, m))
    bad = limit_violations(prev, step, LIMITS)
    assert not any(v.any() for v in bad.values())
    assert 0 < sat.sum() < m
    lo, hi = step_bounds(prev, LIMITS)
    assert np.all((step >= lo) & (step <= hi))


def test_idm_params_are_checked():
    with pytest.raises(ModelError, match="limits"):
        IDMParams(limits="strict")
    with pytest.raises(ModelError, match="max_brake"):
        IDMParams(max_brake_ft_s2=0.0)


def test_a_lead_in_behind_a_car_whose_records_end_has_no_jump():
    # car 3 is recorded for frames 100-140 only; car 2, first recorded at frame 160 at 4 ft/frame, is on its
    # lead-in 20 ft behind car 3's rear at frame 140. The backward sweep used to see no car ahead at 141
    # (car 3 has no state there) and then the full IDM spacing at 140: a 50 ft jump forward in one frame
    ego = recorded_car("syn:1", 1, T=100, x0=80.0, y0=300.0)  # in another lane: no bound
    ahead = recorded_car("syn:3", 3, T=41, x0=66.0, y0=500.0, step_y=4.0)  # front at 660 at frame 140
    behind = recorded_car("syn:2", 2, T=30, x0=66.0, y0=705.0, step_y=4.0, frame0=160)
    tracks = build_tracks([ego, behind, ahead])
    li = lead_ins(tracks)
    t2 = tracks.merge_track[1]
    y = li.y[li.offset[t2]: li.offset[t2] + li.length[t2]]
    steps = np.diff(np.append(y, 705.0))
    assert y.size > 100
    assert np.all(steps > 0) and steps.max() <= 4.0 + LEAD_IN_CLOSING_FT + 1e-9


def test_real_lead_ins_never_teleport_behind_a_car_whose_records_end(real):
    # the bug of df2:550's collision (track 465 jumped 58 ft in one frame at frame 2683 behind track 458,
    # whose records end there) is gone
    merges, tracks = real
    li = lead_ins(tracks)
    o = li.offset[465]
    assert li.vy[o: o + li.length[465]].max() <= 4.5


def test_real_closed_world_driven_vehicles_move_within_the_limits(real):
    merges, tracks = real
    world = episode_world(tracks, merges, WorldConfig(traffic="closed"), merge_index=range(0, 280, 5))
    idm = IDMParams()
    state = initial_state(world)
    n = world.n
    checked = 0
    for t in range(min(world.horizon, 250)):
        # a slow ego on the ramp: cars behind it react and drive by IDM
        y = world.ego_y0 + 2.0 * t
        ego = VehicleBatch(x=world.ego_x0, y=y, vx=np.zeros(n), vy=np.full(n, 2.0), length=world.ego_length,
                           width=world.ego_width, present=np.ones(n, bool))
        nxt = advance(world, t, state, ego, idm)
        both = state["driven"] & nxt["driven"] & state["present"] & nxt["present"]
        if both.any():
            prev = np.stack([state["vx"][both], state["vy"][both]], axis=1)
            step = np.stack([nxt["x"][both] - state["x"][both], nxt["y"][both] - state["y"][both]], axis=1)
            speed_ok = (np.abs(prev[:, 0]) <= LIMITS.lateral_speed * 0.1) & (prev[:, 1] <= LIMITS.max_speed * 0.1)
            bad = limit_violations(prev[speed_ok], step[speed_ok], LIMITS, tol=1e-9)
            assert not any(v.any() for v in bad.values()), t
            checked += int(speed_ok.sum())
        state = nxt
    assert checked > 1000
    assert state["saturated"].sum() > 0  # and they are counted


def test_real_world_saturated_steps_reach_the_episode_table(real):
    merges, tracks = real
    world = episode_world(tracks, merges, WorldConfig(traffic="closed"), merge_index=range(0, 280, 20))
    ro = simulate(world, lambda f: np.stack([np.zeros(len(f)), np.full(len(f), 1.0)], axis=1))
    ep = episode_metrics(ro)
    assert "world_saturated_steps" in ep and ep.world_saturated_steps.sum() == ro.world_saturated.sum() > 0
