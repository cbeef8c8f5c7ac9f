"""A sweep's start-up and held-out report on the workers: BC trained on a pool equals BC trained here, the
held-out runs split into tasks give the serial rows, an executor serves several maps between start and close."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd

from safeopt.merge.bc import CONFIG_FILE, split_by_merge
from safeopt.sweep.config import parse_config
from safeopt.sweep.executors import ProcessExecutor, SerialExecutor
from safeopt.sweep.heldout import bc_folder, held_out
from safeopt.sweep.pipeline import start_up
from safeopt.sweep.trial import evaluate, evaluate_unfiltered, run_part, run_trial, trial_result
from tests.sweep.test_sweep import RAW, merges


def _config():
    return parse_config({**RAW, "sweep": {**RAW["sweep"], "traffic": ["replay", "closed"], "epochs": 2}})


def _start(tmp_path, name, executor):
    config = _config()
    ms = merges(8)
    split = split_by_merge([m.merge_id for m in ms], fractions=config.fractions, seed=config.split_seed)
    with executor:
        return config, start_up(config, ms, split, tmp_path / name, [3, 4, 5], executor, log=lambda line: None)


def _weights(policy):
    return [np.asarray(w) for w in policy.weights] + [np.asarray(b) for b in policy.biases]


def test_bc_on_a_pool_and_the_held_out_tasks_equal_the_serial_runs(tmp_path):
    config, (serial_ctx, serial) = _start(tmp_path, "s", SerialExecutor())
    _, (pool_ctx, pooled) = _start(tmp_path, "p", ProcessExecutor(2))
    assert sorted(serial) == sorted(pooled) == [3, 4, 5]  # config.seed (3) and the report's seeds
    for seed in serial:
        assert (bc_folder(tmp_path / "p", config, seed) / CONFIG_FILE).is_file()
        for a, b in zip(_weights(serial[seed]), _weights(pooled[seed]), strict=True):
            np.testing.assert_array_equal(a, b)
    assert serial_ctx.train_ids == pool_ctx.train_ids and serial_ctx.test_ids == pool_ctx.test_ids
    # the held-out report, one task per (role, seed, traffic), on a pool and here: the same rows, and the
    # same as the whole-configuration evaluations
    here = held_out(serial_ctx, 1, {"qp.gamma": 0.2}, serial, log=lambda line: None)
    with ProcessExecutor(2) as pool:
        on_pool = held_out(pool_ctx, 1, {"qp.gamma": 0.2}, pooled, executor=pool, log=lambda line: None)
    pd.testing.assert_frame_equal(here, on_pool)
    assert list(here.which) == ["selected", "default", "bc"] * 3 and list(here.seed) == [3] * 3 + [4] * 3 + [5] * 3
    row = here.iloc[3:6].drop(columns=["which", "seed", "trial"]).to_dict("records")
    assert row[0] == evaluate(serial_ctx, {"qp.gamma": 0.2}, serial[4])[0]
    assert row[1] == evaluate(serial_ctx, {}, serial[4])[0]
    assert row[2] == evaluate_unfiltered(serial_ctx, serial[4])[0]
    # trained once: a second start-up loads every network from the store
    _, (_, again) = _start(tmp_path, "s", SerialExecutor())
    for seed in serial:
        for a, b in zip(_weights(serial[seed]), _weights(again[seed]), strict=True):
            np.testing.assert_array_equal(a, b)


def _pid(context, task):
    return os.getpid()


def test_a_trial_from_parts_in_any_order_is_the_whole_trial(tmp_path):
    config, (context, _) = _start(tmp_path, "s", SerialExecutor())
    from safeopt.sweep.trial import parts_of

    parts = parts_of(2, {"qp.gamma": 0.2}, context.traffic)
    assert [p.traffic for p in parts] == ["closed", "replay"]  # the longer mode first
    results = [run_part(context, p) for p in parts]
    _, whole, episodes = run_trial(context, (2, {"qp.gamma": 0.2}))
    _, joined, joined_episodes = trial_result(context, 2, results[::-1])
    strip = {"wall_s", "cpu_s"}
    assert {k: v for k, v in whole.items() if k not in strip} == {k: v for k, v in joined.items() if k not in strip}
    pd.testing.assert_frame_equal(episodes, joined_episodes)
    assert list(episodes.traffic.unique()) == ["replay", "closed"]  # the config's order, whatever ran first


def test_a_started_executor_serves_several_maps():
    with SerialExecutor() as serial:
        assert list(serial.map(_pid, None, [0])) == [os.getpid()]
        assert list(serial.map(_pid, None, [0, 1])) == [os.getpid()] * 2
    with ProcessExecutor(2) as pool:
        assert os.getpid() not in set(pool.map(_pid, None, [0, 1, 2]))
        assert len(list(pool.map(_pid, None, [0, 1]))) == 2


def test_ray_actors_serve_the_start_up_the_trials_and_the_report_like_serial(tmp_path):
    from safeopt.sweep.executors import RayExecutor
    from safeopt.sweep.store import TIMING, Store
    from safeopt.sweep.trial import run_sweep

    config, (serial_ctx, serial) = _start(tmp_path, "s", SerialExecutor())
    ms = merges(8)
    split = split_by_merge([m.merge_id for m in ms], fractions=config.fractions, seed=config.split_seed)
    with RayExecutor(workers=2) as on_ray:  # one set of actors for all three maps
        actors = list(on_ray._actors)
        store = Store(tmp_path / "r", config)  # as safeopt sweep: the store first, the networks in it
        context, pooled = start_up(config, ms, split, store.path, [3, 4, 5], on_ray, log=lambda line: None)
        frame = run_sweep(config, context, store, on_ray, progress=False)
        test = held_out(context, 1, {}, pooled, executor=on_ray, log=lambda line: None)
        assert on_ray._actors == actors
    assert on_ray._actors == []  # closed: the actors are gone
    for seed in serial:
        for a, b in zip(_weights(serial[seed]), _weights(pooled[seed]), strict=True):
            np.testing.assert_array_equal(a, b)
    here = run_sweep(config, serial_ctx, Store(tmp_path / "s2", config), SerialExecutor(), progress=False)
    pd.testing.assert_frame_equal(frame.drop(columns=list(TIMING)), here.drop(columns=list(TIMING)))
    pd.testing.assert_frame_equal(test, held_out(serial_ctx, 1, {}, serial, log=lambda line: None))
