"""The fill comparison reuses the main comparison's tracks and runs no human row: its rows are those of
a comparison built from scratch with the same world."""

from dataclasses import replace

import pandas as pd

from safeopt.experiments.comparison import fill_comparison, run_comparison
from safeopt.merge.filters.rule import RuleBasedFilter
from safeopt.merge.world.traffic import WorldConfig
from tests.support.merge_worlds import constant, recorded_car

COLUMNS = ["policy", "traffic", "episodes", "merged", "failed", "collided", "unsafe_distance", "mean_correction"]


def _merges():
    """Three merging cars, each with a recorded yielding and front car 70 ft apart in lane 5 (what the
    measured fill is drawn from)."""
    return [recorded_car(f"syn:{i}", i, T=80, x0=66.0, y0=150.0 + 5 * i, step_x=-0.05, frame0=100 + 40 * i,
                         back=(54.0, 120.0 + 5 * i, 4.0), front=(54.0, 190.0 + 5 * i, 4.0)) for i in range(3)]


def test_fill_off_rows_equal_a_fresh_comparison_and_skip_the_human_row():
    merges, policy = _merges(), constant(-0.3, 4.0)
    world = WorldConfig(fill="measured", fill_seed=0)
    kw = dict(test_ids=["syn:1"], filters={"rule": RuleBasedFilter()})
    done = run_comparison(merges, policy, traffics=("closed",), world=world, **kw)
    fills = fill_comparison(merges, policy, world=world, seeds=[0], done=done, **kw)
    assert list(zip(fills.fill, fills.seed)) == [("none", 0)] * 2 + [("measured", 0)] * 2
    assert set(fills.policy) == {"bc", "bc+rule"}  # the closed rows only: no human row was run
    fresh = run_comparison(merges, policy, traffics=("closed",), world=replace(world, fill="none"), **kw).summary
    fresh = fresh[(fresh.subset == "all") & (fresh.traffic == "closed")]
    off = fills[fills.fill == "none"]
    pd.testing.assert_frame_equal(off[COLUMNS].reset_index(drop=True), fresh[COLUMNS].reset_index(drop=True))
    on = fills[fills.fill == "measured"]
    main = done.summary[(done.summary.subset == "all") & (done.summary.traffic == "closed")]
    pd.testing.assert_frame_equal(on[COLUMNS].reset_index(drop=True), main[COLUMNS].reset_index(drop=True))


def test_a_comparison_without_the_human_row_keeps_the_policy_rows():
    merges, policy = _merges(), constant(-0.3, 4.0)
    kw = dict(test_ids=["syn:1"], filters={"rule": RuleBasedFilter()}, traffics=("replay", "closed"))
    full = run_comparison(merges, policy, **kw)
    bare = run_comparison(merges, policy, tracks=full.tracks, human=False, **kw)
    assert ("human", "recorded") in full.rollouts and ("human", "recorded") not in bare.rollouts
    rows = full.summary[full.summary.policy != "human"].reset_index(drop=True)
    pd.testing.assert_frame_equal(bare.summary[COLUMNS].reset_index(drop=True), rows[COLUMNS])
