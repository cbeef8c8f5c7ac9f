"""A sweep's workers: one-time costs paid when a worker starts (warm_up), results unchanged by it."""

from __future__ import annotations

import os

import pandas as pd

from safeopt.sweep.config import parse_config
from safeopt.sweep.executors import ProcessExecutor
from safeopt.sweep.trial import run_trial
from tests.sweep.test_sweep import RAW, context_for, merges

_FLAG = "SAFEOPT_TEST_WARMED_UP"


class _Context:
    def warm_up(self) -> None:
        os.environ[_FLAG] = str(os.getpid())


def _warmed(context, task):
    return os.environ.get(_FLAG) == str(os.getpid())


def test_each_process_worker_warms_up_before_its_first_task():
    assert _FLAG not in os.environ
    assert list(ProcessExecutor(2).map(_warmed, _Context(), [0, 1, 2])) == [True, True, True]


def test_warm_up_loads_the_kernels_and_changes_no_trial():
    from safeopt.solvers.qp2 import jit

    config = parse_config({**RAW, "split": {**RAW["split"], "folds": 1}})
    context = context_for(config, merges())
    _, before, episodes_before = run_trial(context, (1, {"qp.gamma": 0.2}))
    jit.compiled.cache_clear()
    context.warm_up()
    assert jit.compiled.cache_info().currsize >= 1  # the solver's compiled kernels are loaded
    _, after, episodes_after = run_trial(context, (1, {"qp.gamma": 0.2}))
    strip = {"wall_s", "cpu_s"}
    assert {k: v for k, v in before.items() if k not in strip} == {k: v for k, v in after.items() if k not in strip}
    pd.testing.assert_frame_equal(episodes_before, episodes_after)


def test_the_scale_example_has_100_configurations_the_defaults_first():
    from safeopt.sweep.config import load_config
    from safeopt.sweep.space import expand
    from tests.support.paths import ROOT

    config = load_config(ROOT / "examples" / "sweep_qp_assist_scale.toml")
    trials = expand(config)
    assert len(trials) == 100 and trials[0] == {} and len({tuple(sorted(t.items())) for t in trials}) == 100
    assert config.traffic == ("replay", "closed") and config.max_merges is None
