"""Progress reports off a terminal are plain lines; BC training stops early and keeps the best epoch."""

from __future__ import annotations

import io

import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.bc import BCConfig, train_bc
from safeopt.merge.data import load_merges
from safeopt.progress import progress
from tests.support.paths import DATA_DIR


def test_plain_lines_off_a_terminal():
    out = io.StringIO()
    assert list(progress(range(5), desc="sim", unit="step", every_s=0.0, stream=out)) == list(range(5))
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert lines[:5] == [f"sim: {i}/5 step ({0} s)" for i in range(1, 6)] and lines[-1].startswith("sim: done, 5 step")
    quiet = io.StringIO()
    list(progress(iter(range(3)), desc="x", every_s=60.0, stream=quiet))
    assert quiet.getvalue() == ""  # a short loop says nothing


def test_bc_training_stops_early_and_keeps_the_best_epoch():
    merges = load_merges(DATA_DIR)[::7]
    base = dict(hidden=(16, 16), batch_size=128, lr=0.03, seed=3, epochs=20)  # overfits within a few epochs
    full = train_bc(merges, BCConfig(**base, patience=None))
    early = train_bc(merges, BCConfig(**base, patience=3))
    h_full, h_early = full.history["validation_loss"], early.history["validation_loss"]
    assert len(h_full) == 20 and len(h_early) < 20
    assert h_early == h_full[: len(h_early)]  # the same training, only cut short
    assert early.best_epoch == int(np.argmin(h_early)) + 1
    assert len(h_early) - early.best_epoch == 3  # stopped after 3 epochs without a lower validation loss
    if full.best_epoch == early.best_epoch:  # nothing better came later: the very same network
        for w1, w2 in zip(full.policy.weights, early.policy.weights):
            np.testing.assert_array_equal(w1, w2)
    with pytest.raises(ModelError, match="patience must be None or an integer >= 1"):
        BCConfig(patience=0)


def test_heartbeat_reports_a_long_step_and_stays_quiet_for_a_short_one():
    import time

    from safeopt.progress import heartbeat

    out = io.StringIO()
    with heartbeat("building", every_s=0.05, stream=out):
        time.sleep(0.3)
    lines = out.getvalue().splitlines()
    assert len(lines) >= 2 and all(line.startswith("building: still working (") for line in lines)
    assert "\r" not in out.getvalue()
    quiet = io.StringIO()
    with heartbeat("quick", every_s=60.0, stream=quiet):
        pass
    with heartbeat("off", every_s=0.01, stream=quiet, enabled=False):
        time.sleep(0.05)
    assert quiet.getvalue() == ""
    with pytest.raises(ValueError, match="inside"):  # an error in the block propagates, and the thread ends
        with heartbeat("failing", every_s=60.0, stream=quiet):
            raise ValueError("inside")
