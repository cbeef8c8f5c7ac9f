"""The filter base (bookkeeping done once), statistics for every filter, the registry, and the soft QP's inputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.experiments.merge import run_comparison
from safeopt.merge.filters.base import (
    Decision,
    FilterBase,
    FilterStatistics,
    SafetyFilter,
    TimedFilter,
    with_statistics,
)
from safeopt.merge.filters.qp import QPSafetyFilter, soft_qp
from safeopt.merge.scene import STATUS_CORRECTED, STATUS_FALLBACK, STATUS_PASSED, FilterOutput, Scene, VehicleBatch
from tests.support.merge_worlds import constant, recorded_car


def _scene(n: int) -> Scene:
    z = np.zeros(n)
    ego = VehicleBatch(x=np.full(n, 62.0), y=np.linspace(600.0, 700.0, n), vx=z, vy=np.full(n, 4.0),
                       length=np.full(n, 15.0), width=np.full(n, 6.0), present=np.ones(n, bool))
    absent = VehicleBatch.absent(n)
    return Scene.from_roles(ego=ego, front=absent, back=absent, leader=absent, lane=np.full(n, 6),
                            frame=np.zeros(n, int))


class SlowDown(FilterBase):
    """Caps a_y at 3 ft/frame (mode 1), stops where a_y > 6 (mode 2, a fallback); counts the stops."""

    name = "slow-down"
    MODES = ("kept", "capped", "stopped")
    MODE_STATUS = (STATUS_PASSED, STATUS_CORRECTED, STATUS_FALLBACK)
    EXTRA_COUNTS = ("stops",)

    def decide(self, scene, a_bc):
        action = a_bc.copy()
        mode = np.where(a_bc[:, 1] > 6.0, 2, np.where(a_bc[:, 1] >= 3.0, 1, 0))
        action[mode == 1, 1] = 3.0
        action[mode == 2, 1] = 0.0
        return Decision(action=action, mode=mode, info={"cap": np.full(scene.n, 3.0)},
                        counts={"stops": int(np.sum(mode == 2))})


def test_the_base_maps_modes_counts_and_times_once():
    f = SlowDown()
    scene = _scene(4)
    a_bc = np.array([[0.0, 1.0], [0.0, 3.0], [0.0, 5.0], [0.0, 7.0]])  # kept, capped (unchanged), capped, stopped
    out = f(scene, a_bc)
    assert isinstance(out, FilterOutput) and isinstance(f, SafetyFilter)
    assert out.status.tolist() == [STATUS_PASSED, STATUS_PASSED, STATUS_CORRECTED, STATUS_FALLBACK]
    assert out.modified.tolist() == [False, False, True, True]
    assert out.info["mode"].tolist() == [0, 1, 1, 2] and out.info["mode"].dtype == np.int8
    assert np.all(out.info["solve_time"] > 0.0) and out.info["cap"].tolist() == [3.0] * 4
    assert np.allclose(out.correction, [0.0, 0.0, 2.0, 7.0])
    f(scene, a_bc)
    st = f.statistics()
    assert isinstance(st, FilterStatistics) and st.calls == 2 and st.steps == 8 and st.seconds > 0.0
    assert st.counts == {"steps": 8, "kept": 2, "capped": 4, "stopped": 2, "stops": 2}
    assert st.ms_per_call == pytest.approx(1e3 * st.seconds / 2)
    f.reset(4)
    st = f.statistics()
    assert st.calls == 0 and st.seconds == 0.0 and set(st.counts.values()) == {0} and np.isnan(st.ms_per_call)


def test_the_base_validates_every_filter_input():
    f = SlowDown()
    scene = _scene(2)
    with pytest.raises(ModelError, match=r"a_bc must have shape \(2, 2\): one \(a_x, a_y\) per merge"):
        f(scene, np.zeros((3, 2)))
    with pytest.raises(ModelError, match=r"a_bc contains NaN or inf at merges \[1\]"):
        f(scene, np.array([[0.0, 1.0], [np.nan, 1.0]]))
    bad = dataclasses.replace(scene, ego=VehicleBatch(x=np.array([62.0, np.inf]), y=np.zeros(2), vx=np.zeros(2),
                                                      vy=np.zeros(2), length=np.ones(2), width=np.ones(2),
                                                      present=np.ones(2, bool)))
    with pytest.raises(ModelError, match=r"scene.ego.x contains NaN or inf at merges \[1\]"):
        f(bad, np.zeros((2, 2)))
    assert f.statistics().calls == 0  # a refused call is not counted


class UsersOwn:
    """A filter of a user's own, not derived from the base and without statistics()."""

    name = "users-own"

    def reset(self, n):
        self.n = n

    def __call__(self, scene, a_bc):
        action = np.asarray(a_bc, float).copy()
        action[:, 0] = np.maximum(action[:, 0], -0.1)
        modified = np.any(action != a_bc, axis=1)
        return FilterOutput(action=action, modified=modified,
                            status=np.where(modified, STATUS_CORRECTED, STATUS_PASSED),
                            correction=np.linalg.norm(action - a_bc, axis=1))


def test_a_users_filter_gets_timed_statistics():
    own = UsersOwn()
    assert not isinstance(own, SafetyFilter)
    timed = with_statistics(own)
    assert isinstance(timed, TimedFilter) and isinstance(timed, SafetyFilter) and timed.name == "users-own"
    assert with_statistics(timed) is timed and with_statistics(SlowDown()).__class__ is SlowDown
    not_a_filter = object()
    assert with_statistics(not_a_filter) is not_a_filter  # left to the simulator's protocol check
    timed.reset(2)
    assert own.n == 2
    timed(_scene(2), np.array([[-0.3, 4.0], [0.0, 4.0]]))
    st = timed.statistics()
    assert st.calls == 1 and st.seconds > 0.0 and st.counts == {"steps": 2, "passed": 1, "corrected": 1, "fallback": 0}


def test_the_comparison_reports_a_users_filter_instead_of_nan():
    merges = [recorded_car("syn:a", 1, T=30, x0=66.0, y0=600.0, step_x=-0.3),
              recorded_car("syn:b", 2, T=30, x0=66.0, y0=600.0, step_x=-0.3, frame0=1000)]
    res = run_comparison(merges, constant(-0.3, 4.0), test_ids=["syn:b"], filters={"own": UsersOwn()},
                         traffics=("replay",))
    s = res.summary.set_index(["subset", "policy", "traffic"])
    assert s.loc[("all", "bc+own", "replay"), "filter_ms_per_step"] > 0.0
    st = res.filter_statistics[("bc+own", "replay")]
    assert st.calls >= res.rollouts[("bc+own", "replay")].steps.max() and st.counts["corrected"] > 0
    assert np.isnan(s.loc[("all", "bc", "replay"), "filter_ms_per_step"])


def test_the_registry_builds_every_filter_and_names_the_known_ones():
    from safeopt.merge.filters.registry import FILTERS, make_filter

    assert set(FILTERS) == {"rule", "qp", "qp-assist", "qp-merge", "predictive"}
    for name in FILTERS:
        flt = make_filter(name)
        assert isinstance(flt, SafetyFilter) and flt.statistics().calls == 0
    with pytest.raises(ModelError, match="unknown safety filter 'mpc'; the registered ones are rule, qp, qp-assist"):
        make_filter("mpc")


def test_remember_feeds_the_qp_filters_rate_limits():
    """The predictive filter keeps the QP fallback's memory in step through ``remember`` (its public
    interface): the remembered action bounds the next step's action through the rate limits."""
    from safeopt.merge.filters.qp import QPFilterConfig

    qp = QPSafetyFilter(QPFilterConfig(rate_limit=(0.05, 0.05), gap_seek=False, limits=None))
    qp.reset(2)
    qp.remember(np.array([[0.1, 4.0], [0.0, 3.0]]))
    scene = _scene(2)
    scene = dataclasses.replace(scene, frame=np.ones(2, int))
    out = qp(scene, np.array([[0.1, 5.0], [0.0, 2.0]]))
    assert np.allclose(out.action, [[0.1, 4.05], [0.0, 2.95]], atol=1e-12)


def test_soft_qp_validates_its_input():
    a, G, h, W = np.zeros((1, 2)), np.zeros((1, 8, 2)), np.ones((1, 8)), np.eye(2)
    for rho in (-1.0, 0.0, np.nan, np.inf, True):
        with pytest.raises(ModelError, match="soft_qp: rho must be a positive finite number"):
            soft_qp(a, G, h, W, rho)
    with pytest.raises(ModelError, match="soft_qp: a_bc contains NaN or inf"):
        soft_qp(np.array([[np.nan, 0.0]]), G, h, W, 1e6)
    with pytest.raises(ModelError, match=r"soft_qp expects a_bc \(k, 2\), G \(k, m, 2\), h \(k, m\)"):
        soft_qp(a, G[:, :, :1], h, W, 1e6)
    with pytest.raises(ModelError, match=r"soft_qp: n_soft must be an integer in \[0, m\] = \[0, 8\]"):
        soft_qp(a, G, h, W, 1e6, n_soft=9)
    with pytest.raises(ModelError, match="W must be positive definite"):
        soft_qp(a, G, h, -np.eye(2), 1e6)
    res = soft_qp(a, G, h, W, 1e6)  # every row void: a_bc itself, certified
    assert res.accepted[0] and res.a[0].tolist() == [0.0, 0.0]
