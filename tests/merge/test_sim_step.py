"""The simulator's single step (ClosedLoop): an episode's result does not depend on its batch."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from safeopt.merge.filters.registry import make_filter
from safeopt.merge.metrics import episode_metrics
from safeopt.merge.sim import ClosedLoop, SimConfig, simulate
from safeopt.merge.world.traffic import WorldConfig, episode_world

INDEX = (3, 50, 101, 170, 222, 279)


def policy(f):
    return np.stack([np.where(f[:, 1] > 700, -1.6, -0.2), 0.1 * f[:, 2] + 1.0], axis=1)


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
    loop = ClosedLoop(world, config=SimConfig(), idm=world.config.idm, human=False)
    while True:
        scene, feats, active = loop.observe()
        if loop.done:
            break
        a = policy(feats)
        loop.apply(a, a, np.zeros(world.n, np.int8), np.zeros(world.n, bool), np.zeros(world.n))
        if loop.done:
            break
    by_hand = loop.finish().rollout(policy="p", filter="", wall_seconds=0.0)
    ro = simulate(world, policy)
    for f in ("steps", "outcome", "ego_x", "ego_y", "action"):
        np.testing.assert_array_equal(getattr(by_hand, f), getattr(ro, f))
    for f, arr in ro.near.items():
        np.testing.assert_array_equal(by_hand.near[f], arr)
