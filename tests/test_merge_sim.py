"""The closed-loop simulator on synthetic merges (exact outcomes) and on the real data (batching)."""

from pathlib import Path

import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.data import GORE_Y_FT, MERGE_X_FT, Merge, load_merges
from safeopt.merge.features import causal_kinematics
from safeopt.merge.sim import IDMParams, SimConfig, human_rollout, idm_acceleration, recorded_traffic, simulate

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared/ngsim/us101-merges"


def make_merge(T=60, *, x0=66.0, y0=600.0, vel=40.0, back=None, front=None, leader_gap=None, mid="syn:1"):
    """A straight recorded merge: the human drives at ``vel`` ft/s and drifts left to 57.2 ft.

    back / front: (x, y0, vel) of a target-lane car (front: y0 of its REAR); leader_gap: own-lane
    leader front at y + leader_gap.
    """
    t = np.arange(T)
    y = y0 + 0.1 * vel * t
    x = np.linspace(x0, 57.2, T)
    none = np.zeros(T, bool)

    def car(spec, default_y):
        if spec is None:
            return np.full(T, 55.0), np.full(T, default_y), np.full(T, 40.0), none
        cx, cy, cv = spec
        return np.full(T, cx), cy + 0.1 * cv * t, np.full(T, cv), ~none

    bx, by, bv, bp = car(back, 200.0)
    fx, fy, fv, fp = car(front, 1383.0)
    lp = ~none if leader_gap is not None else none
    return Merge(
        merge_id=mid, source="syn.csv", vehicle_id=1, frame=t + 100, x=x, y=y, vel=np.full(T, vel),
        acc=np.zeros(T), lane=np.where(y < 640, 7, 6), length=15.0, width=6.0, v_class=2,
        front_x=fx, front_rear_y=fy, front_vel=fv, front_length=np.full(T, 15.0), front_width=np.full(T, 6.0),
        front_present=fp, back_x=bx, back_y=by, back_vel=bv, back_length=np.full(T, 15.0),
        back_width=np.full(T, 6.0), back_present=bp, front_acc=np.zeros(T), back_acc=np.zeros(T),
        leader_id=np.where(lp, 7, 0), leader_y=y + (leader_gap or 0.0), leader_present=lp,
    )


def constant(ax, ay):
    return lambda f: np.tile([ax, ay], (f.shape[0], 1))


def test_straight_left_merges_at_the_predicted_frame():
    m = make_merge()
    ro = simulate([m], constant(-0.5, 4.0))
    k = int(np.ceil((m.x[0] - MERGE_X_FT) / 0.5 + 1e-9))
    assert ro.outcome[0] == "merged" and ro.steps[0] == k
    np.testing.assert_allclose(ro.ego_x[0, : k + 1], m.x[0] - 0.5 * np.arange(k + 1))
    assert np.isnan(ro.ego_x[0, k + 1])


def test_no_lateral_motion_fails_when_the_traffic_ends_or_at_the_gore():
    m = make_merge(T=30)
    ro = simulate([m], constant(0.0, 4.0), config=SimConfig(extra_frames=5))
    assert (ro.outcome[0], ro.reason[0], ro.steps[0]) == ("failed", "traffic_end", 30 - 1 + 5)
    far = make_merge(T=60, y0=GORE_Y_FT - 40.0)
    ro = simulate([far], constant(0.0, 10.0))
    assert (ro.outcome[0], ro.reason[0], ro.steps[0]) == ("failed", "gore", 4)


def test_rear_end_on_the_ramp_is_a_collision_with_the_leader():
    m = make_merge(leader_gap=40.0)  # leader front 40 ft ahead, rear 25 ft ahead, same speed
    ro = simulate([m], constant(0.0, 6.0))  # 2 ft/frame faster than the leader
    assert ro.outcome[0] == "collided" and ro.reason[0] == "collision_leader"
    assert ro.steps[0] == 13  # 25 ft gap closes at 2 ft/frame: overlap from frame 13 on


def test_replayed_back_car_hits_a_cut_in_but_the_reactive_one_brakes():
    # the ego sits laterally inside lane 5 ahead of a back car closing at 10 ft/s
    m = make_merge(T=80, x0=58.0, back=(55.5, 560.0, 50.0))
    stay = constant(0.0, 4.0)  # ego at 40 ft/s, just right of the merge line
    replay = simulate([m], stay, config=SimConfig(traffic="replay"))
    assert replay.reason[0] == "collision_back"
    reactive = simulate([m], stay, config=SimConfig(traffic="reactive"))
    assert reactive.reason[0] == "traffic_end"
    gap = (reactive.ego_y[0] - 15.0) - reactive.others["back"]["y"][0]
    assert np.nanmin(gap[: reactive.steps[0] + 1]) > 0.0
    # once following the ego, the back car never beats its own speed in the recording
    assert np.nanmax(reactive.others["back"]["vy"][0, 1:] * 10) <= 50.0 + 1e-9


def test_idm_free_road_and_standstill():
    p = IDMParams()
    assert idm_acceleration(p, np.array([30.0]), np.array([30.0]), np.array([np.inf]), np.array([0.0]))[0] == 0.0
    assert idm_acceleration(p, np.array([0.0]), np.array([30.0]), np.array([np.inf]), np.array([0.0]))[0] == \
        pytest.approx(p.max_acc_ft_s2)
    assert idm_acceleration(p, np.array([40.0]), np.array([40.0]), np.array([1.0]), np.array([0.0]))[0] == \
        -p.max_brake_ft_s2


def test_policy_sees_speed_and_acceleration_of_its_simulated_positions():
    m = make_merge(T=40)
    seen = []

    def spy(f):
        seen.append(f.copy())
        return np.tile([-0.1, 3.0 + 0.05 * len(seen)], (f.shape[0], 1))

    ro = simulate([m], spy)
    k = ro.steps[0]
    speed, acc = causal_kinematics(ro.ego_x[0, : k + 1], ro.ego_y[0, : k + 1], m.vel[0])
    feats = np.concatenate(seen)[:k]
    np.testing.assert_allclose(feats[:, 2], speed[:k])
    np.testing.assert_allclose(feats[:, 3], acc[:k])


def test_batched_equals_one_by_one_on_real_merges():
    merges = load_merges(DATA_DIR)[::40]

    def policy(f):  # a smooth feature-dependent policy
        return np.stack([-0.004 * (f[:, 0] - 50.0) - 0.05, 0.1 * f[:, 2] + 0.01 * f[:, 3]], axis=1)

    both = simulate(merges, policy, config=SimConfig(traffic="reactive"))
    for i, m in enumerate(merges):
        one = simulate([m], policy, config=SimConfig(traffic="reactive"))
        k = one.steps[0]
        assert both.steps[i] == k and both.reason[i] == one.reason[0]
        np.testing.assert_allclose(both.ego_x[i, : k + 1], one.ego_x[0, : k + 1])
        np.testing.assert_allclose(both.others["back"]["y"][i, : k + 1], one.others["back"]["y"][0, : k + 1])


def test_human_rollout_is_the_recording():
    merges = load_merges(DATA_DIR)[:5]
    h = human_rollout(merges)
    for i, m in enumerate(merges):
        assert h.steps[i] == m.n_frames - 1 and h.outcome[i] == "merged"
        np.testing.assert_array_equal(h.ego_x[i, : m.n_frames], m.x)
        np.testing.assert_allclose(h.action[i, : m.n_frames - 1], m.displacements())
    rec = recorded_traffic(merges)
    np.testing.assert_allclose(rec.slots["front"]["y"][0, : merges[0].n_frames],
                               merges[0].front_rear_y + merges[0].front_length)


def test_errors():
    with pytest.raises(ModelError, match="traffic must be 'replay' or 'reactive'"):
        SimConfig(traffic="ghost")
    with pytest.raises(ModelError, match="extra_frames must be >= 1"):
        SimConfig(extra_frames=0)
    with pytest.raises(ModelError, match=r"finite \(n, 2\) displacements"):
        simulate([make_merge()], lambda f: np.zeros((f.shape[0], 3)))
    with pytest.raises(ModelError, match="at least one merge"):
        recorded_traffic([])
    with pytest.raises(ModelError, match="extended by 5 frames but SimConfig.extra_frames is 20"):
        simulate(recorded_traffic([make_merge()], extra_frames=5), constant(0.0, 4.0))


def test_the_filter_sees_no_vehicle_in_episodes_that_have_ended():
    from safeopt.merge.scene import passthrough_output

    seen = []

    class Spy:
        name = "spy"

        def reset(self, n):
            pass

        def __call__(self, scene, a_bc):
            seen.append([o.present.copy() for o in scene.vehicles()])
            return passthrough_output(a_bc)

    short = make_merge(T=30, mid="syn:short", front=(55.0, 640.0, 40.0))  # merges at frame 18
    long_ = make_merge(T=60, x0=70.0, mid="syn:long", front=(55.0, 640.0, 40.0))
    ro = simulate([short, long_], constant(-0.5, 4.0), safety_filter=Spy())
    assert ro.steps[0] < ro.steps[1]
    for t, pres in enumerate(seen):
        assert pres[0][0] == (t < ro.steps[0])  # shown while the episode runs (it ends at state steps)
    assert len(seen) > ro.steps[0] + 1
