"""The simulator's single step (ClosedLoop): an episode's result does not depend on its batch."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pandas as pd
import pytest

from safeopt.merge.filters.base import Decision, FilterBase, with_statistics
from safeopt.merge.filters.registry import make_filter
from safeopt.merge.metrics import episode_metrics
from safeopt.merge.scene import selector
from safeopt.merge.sim import ClosedLoop, SimConfig, simulate
from safeopt.merge.world.traffic import WorldConfig, episode_world

INDEX = (3, 50, 101, 170, 222, 279)


def policy(f):
    return np.stack([np.where(f[:, 1] > 700, -1.6, -0.2), 0.1 * f[:, 2] + 1.0], axis=1)


def _by_hand(world, name):
    """The rollout of ``policy`` on ``world``, stepping :class:`ClosedLoop` by hand (the batch kept whole)."""
    loop = ClosedLoop(world, config=SimConfig(), idm=world.config.idm, human=False)
    while True:
        scene, feats, active = loop.observe()
        if loop.done:
            break
        a = policy(feats)
        loop.apply(a, a, np.zeros(world.n, np.int8), np.zeros(world.n, bool), np.zeros(world.n))
        if loop.done:
            break
    return loop.finish().rollout(policy=name, filter="", wall_seconds=0.0)


@pytest.mark.parametrize("traffic", ["replay", "closed"])
def test_an_episode_alone_gives_what_it_gives_in_a_batch(real, traffic):
    merges, tracks = real
    cfg = WorldConfig(traffic=traffic)
    batch = episode_metrics(simulate(episode_world(tracks, merges, cfg, merge_index=INDEX), policy,
                                     safety_filter=make_filter("qp")))
    alone = pd.concat([episode_metrics(simulate(episode_world(tracks, merges, cfg, merge_index=[i]), policy,
                                                safety_filter=make_filter("qp"))) for i in INDEX],
                      ignore_index=True)
    assert len(set(batch.steps)) > 1  # the episodes end at different states
    # the filter's QP solves the batch at once: its last bits may differ (1e-16 ft/frame), nothing more
    pd.testing.assert_frame_equal(batch, alone, check_exact=False, rtol=0.0, atol=1e-9)


def test_stepping_the_loop_by_hand_is_simulate(real):
    merges, tracks = real
    world = episode_world(tracks, merges, WorldConfig(traffic="closed"), merge_index=INDEX)
    by_hand = _by_hand(world, "p")
    ro = simulate(world, policy)
    for f in ("steps", "outcome", "ego_x", "ego_y", "action"):
        np.testing.assert_array_equal(getattr(by_hand, f), getattr(ro, f))
    for f, arr in ro.near.items():
        np.testing.assert_array_equal(by_hand.near[f], arr)


class _Whole:
    """The QP filter without ``select``: the simulator must keep its batch whole."""

    def __init__(self):
        self.inner = make_filter("qp")
        self.name = self.inner.name

    def reset(self, n):
        self.inner.reset(n)

    def __call__(self, scene, a_bc):
        return self.inner(scene, a_bc)


def _assert_same_rollout(a, b):
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "wall_seconds":
            continue
        if isinstance(x, dict):
            assert x.keys() == y.keys()
            for key in x:
                np.testing.assert_array_equal(x[key], y[key], err_msg=f"{f.name}[{key}]")
        else:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=f.name)


@pytest.mark.parametrize("traffic", ["replay", "closed"])
def test_dropping_the_ended_episodes_from_the_batch_changes_nothing(real, traffic):
    merges, tracks = real
    world = episode_world(tracks, merges, WorldConfig(traffic=traffic), merge_index=list(range(0, 280, 9)))
    qp, whole = make_filter("qp"), _Whole()
    dropped, kept = simulate(world, policy, safety_filter=qp), simulate(world, policy, safety_filter=whole)
    assert len(set(dropped.steps)) > 3
    _assert_same_rollout(dropped, kept)
    # the batch did shrink with the selectable filter (fewer merge-steps filtered), not with the other
    s_qp, s_whole = qp.statistics(), whole.inner.statistics()
    assert s_qp.calls == s_whole.calls and s_whole.steps == world.n * s_whole.calls
    assert s_qp.steps < 0.8 * s_whole.steps
    # and without a filter (the policy alone) as well: stepping the loop by hand keeps the batch whole
    _assert_same_rollout(simulate(world, policy), _by_hand(world, "policy"))


@pytest.mark.parametrize("traffic", ["replay", "closed"])
def test_a_world_of_some_episodes_plans_what_the_whole_world_plans(real, traffic):
    merges, tracks = real
    world = episode_world(tracks, merges, WorldConfig(traffic=traffic), merge_index=list(range(0, 280, 23)))
    rows = np.array([5, 0, 11, 2])
    part = world.take(rows)
    assert part.merge_ids == tuple(world.merge_ids[i] for i in rows) and part.n == 4 and part.k == world.k
    for f in fields(world):
        value = getattr(part, f.name)
        if isinstance(value, np.ndarray) and value is not getattr(world, f.name):
            assert value.shape[0] == 4, f.name  # every per-episode array is cut, the flat ones shared
    for s in (0, 1, 40, 150):
        whole, some = world.planned(s), part.planned(s)
        for key in whole:
            np.testing.assert_array_equal(some[key], whole[key][rows], err_msg=f"{key} at state {s}")


def test_a_filter_with_memory_but_no_select_memory_keeps_the_batch_whole():
    class Remembers(FilterBase):
        def reset_memory(self, n):
            self.seen = np.zeros(n)

        def decide(self, scene, a_bc):
            return Decision(action=a_bc, mode=np.zeros(scene.n, int))

    class Follows(Remembers):
        def select_memory(self, keep):
            self.seen = self.seen[keep]

    assert not Remembers().selectable and selector(Remembers()) is None
    assert Follows().selectable and selector(Follows()) is not None
    assert make_filter("qp").selectable and make_filter("rule").selectable
    assert selector(with_statistics(_Whole())) is None and selector(with_statistics(make_filter("qp"))) is not None
