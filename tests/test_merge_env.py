"""MergeEnv and SafetyFilterWrapper: the gymnasium API, and the same episodes as the batch simulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from safeopt.envs import MergeEnv, SafetyFilterWrapper
from safeopt.errors import ModelError
from safeopt.experiments.merge import run_comparison
from safeopt.merge.bc import BCConfig, train_bc
from safeopt.merge.data import load_merges
from safeopt.merge.filters.registry import make_filter
from safeopt.merge.world.tracks import build_tracks

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared/ngsim/us101-merges"
TINY = BCConfig(hidden=(16, 16), epochs=3, batch_size=512, seed=3)
CHOSEN = (0, 61, 127, 203, 266)


@pytest.fixture(scope="module")
def data():
    merges = load_merges(DATA_DIR)
    return merges, build_tracks(merges), train_bc(merges[::7], TINY).policy


def _episode(env, policy):
    obs, info = env.reset()
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs[None, :10])[0])
        done = terminated or truncated
    return info, terminated, truncated


def test_bc_through_the_env_and_wrapper_matches_the_batch_simulator(data):
    merges, tracks, policy = data
    ids = [merges[i].merge_id for i in CHOSEN]
    res = run_comparison(merges, policy, test_ids=[], filters={"qp": make_filter("qp")}, simulate_ids=ids)
    ep = res.episodes.set_index(["policy", "traffic", "merge_id"])
    worst, outcomes = 0.0, set()
    for traffic in ("replay", "closed"):
        for name in ("bc", "bc+qp"):
            for mid in ids:
                env = MergeEnv(merges, merge_id=mid, traffic=traffic, tracks=tracks)
                if name == "bc+qp":
                    env = SafetyFilterWrapper(env, "qp")
                info, terminated, truncated = _episode(env, policy)
                row = ep.loc[(name, traffic, mid)]
                assert info["outcome"] == row.outcome and info["metrics"]["steps"] == row.steps
                assert truncated == (row.outcome == "unresolved") and terminated != truncated
                for col in ("min_distance_ft", "min_dist_front_ft", "min_dist_back_ft", "filter_steps",
                            "mean_correction", "min_ttc_s"):
                    a, b = float(info["metrics"][col]), float(row[col])
                    assert a == b or abs(a - b) <= 1e-9, (traffic, name, mid, col, a, b)
                    if np.isfinite(a):
                        worst = max(worst, abs(a - b))
                outcomes.add(row.outcome)
    assert worst <= 1e-9
    print(f"largest difference from the batch simulator: {worst:.3g} ft")
    assert len(outcomes) >= 2  # the merges chosen end in more than one way


def test_check_env_passes_for_both_observations_and_the_wrapper(data):
    merges, tracks, _ = data
    pool = [m.merge_id for m in merges[:20]]
    for obs in ("features", "nearby"):
        env = MergeEnv(merges, draw_from=pool, observation=obs, tracks=tracks, traffic="closed")
        check_env(env, skip_render_check=True)
        assert env.observation_space.shape == ((10,) if obs == "features" else (10 + 7 * 8,))
    check_env(SafetyFilterWrapper(MergeEnv(merges, draw_from=pool, tracks=tracks), "rule"), skip_render_check=True)


def test_reset_draws_the_merge_with_the_seed_and_the_wrapper_reports_interventions(data):
    merges, tracks, policy = data
    pool = [m.merge_id for m in merges[::10]]
    env = MergeEnv(merges, draw_from=pool, tracks=tracks)
    drawn = [(env.reset(seed=s), env.merge_id)[1] for s in range(6)]
    again = [(env.reset(seed=s), env.merge_id)[1] for s in range(6)]
    assert drawn == again and set(drawn) <= set(pool) and len(set(drawn)) > 1
    wrapped = SafetyFilterWrapper(MergeEnv(merges, merge_id=pool[0], tracks=tracks), "qp")
    wrapped.reset()
    total = 0
    for _ in range(30):
        obs, _, term, trunc, info = wrapped.step(np.array([-3.0, 9.0]))  # a hard swerve into the lane
        total += info["filter"]["modified"]
        assert info["interventions"] == total
        assert info["filter"]["modified"] == (not np.array_equal(info["filter"]["action"], [-3.0, 9.0]))
        if term or trunc:
            break
    assert total > 0


def test_bad_input_is_named(data):
    merges, tracks, _ = data
    with pytest.raises(ModelError, match="unknown merge ids"):
        MergeEnv(merges, merge_id="nope", tracks=tracks)
    with pytest.raises(ModelError, match="traffic must be one of"):
        MergeEnv(merges, traffic="dense", tracks=tracks)
    with pytest.raises(ModelError, match="observation must be one of"):
        MergeEnv(merges, observation="pixels", tracks=tracks)
    env = MergeEnv(merges, merge_id=merges[0].merge_id, tracks=tracks)
    with pytest.raises(ModelError, match="before reset"):
        env.step(np.zeros(2))
    env.reset()
    with pytest.raises(ModelError, match="finite \\(a_x, a_y\\) pair"):
        env.step(np.array([np.nan, 1.0]))
    with pytest.raises(ModelError, match="unknown safety filter 'mpc'"):
        SafetyFilterWrapper(env, "mpc")
    with pytest.raises(ModelError, match="cannot import module 'no_such_module'"):
        SafetyFilterWrapper(env, "no_such_module:F")
