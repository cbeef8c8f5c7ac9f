"""The BC network: by-merge split, determinism, numpy evaluation = torch, safe save/load."""

import json

import numpy as np
import pytest
import torch

from safeopt.errors import DataError, ModelError
from safeopt.merge.bc import (
    CONFIG_FILE,
    STATE_FILE,
    BCConfig,
    _build_module,
    load_bc,
    save_bc,
    split_by_merge,
    train_bc,
)
from safeopt.merge.data import load_merges
from safeopt.merge.features import FEATURE_NAMES, causal_kinematics, training_rows
from tests.support.paths import DATA_DIR

TINY = BCConfig(hidden=(16, 16), epochs=3, batch_size=512, seed=3)


@pytest.fixture(scope="module")
def merges():
    return load_merges(DATA_DIR)[::7]  # 40 merges, every file represented


@pytest.fixture(scope="module")
def trained(merges):
    return train_bc(merges, TINY)


def test_split_is_by_merge_and_seeded():
    ids = [f"df1:{i}" for i in range(100)]
    a = split_by_merge(ids, seed=1)
    b = split_by_merge(list(reversed(ids)), seed=1)
    assert a == b
    sides = [set(a.train), set(a.validation), set(a.test)]
    assert sum(len(s) for s in sides) == 100 and len(set.union(*sides)) == 100
    assert (len(a.train), len(a.validation), len(a.test)) == (70, 15, 15)
    assert split_by_merge(ids, seed=2) != a
    with pytest.raises(ModelError, match="unique"):
        split_by_merge(["a", "a", "b"])
    with pytest.raises(ModelError, match="at least 3 merges"):
        split_by_merge(["a", "b"])


def test_training_rows_never_cross_the_split(merges, trained):
    X, Y, group = training_rows(merges)
    assert X.shape[1] == len(FEATURE_NAMES) and Y.shape == (X.shape[0], 2)
    ids = set(np.array([m.merge_id for m in merges])[group])
    assert ids == set(trained.split.train) | set(trained.split.validation) | set(trained.split.test)
    assert set(trained.split.train).isdisjoint(trained.split.test)
    assert set(trained.split.train).isdisjoint(trained.split.validation)
    for side in ("train", "validation", "test"):
        for out in ("step_x", "step_y"):
            e = trained.errors[side][out]
            assert 0 < e["mae"] <= e["rmse"] < 5.0


def test_training_is_deterministic(merges, trained):
    again = train_bc(merges, TINY)
    for w1, w2 in zip(trained.policy.weights, again.policy.weights):
        np.testing.assert_array_equal(w1, w2)
    assert again.history == trained.history


def test_numpy_policy_equals_the_torch_network(merges, trained):
    X, _, _ = training_rows(merges[:5])
    module = _build_module(TINY, X.shape[1], 2).double()
    module.load_state_dict(trained.state_dict)
    p = trained.policy
    with torch.no_grad():
        ref = module(torch.from_numpy((X - p.x_mean) / p.x_std)).numpy() * p.y_std + p.y_mean
    np.testing.assert_allclose(p(X), ref, rtol=1e-10, atol=1e-12)
    with pytest.raises(ModelError, match=r"features of shape \(n, 10\)"):
        p(X[:, :3])


def test_save_and_load_round_trip(trained, tmp_path, merges):
    save_bc(trained, tmp_path)
    loaded = load_bc(tmp_path)
    X, _, _ = training_rows(merges[:3])
    np.testing.assert_array_equal(loaded.policy(X), trained.policy(X))
    assert loaded.split == trained.split and loaded.config == trained.config
    meta = json.loads((tmp_path / CONFIG_FILE).read_text())
    assert meta["features"] == list(FEATURE_NAMES) and "test" in meta["errors_ft_per_frame"]


def test_load_errors(trained, tmp_path):
    with pytest.raises(DataError, match="bc_state.pt: missing"):
        load_bc(tmp_path)
    save_bc(trained, tmp_path)
    meta = json.loads((tmp_path / CONFIG_FILE).read_text())
    meta["features"] = ["Local_X"]
    (tmp_path / CONFIG_FILE).write_text(json.dumps(meta))
    with pytest.raises(DataError, match="features .* differ"):
        load_bc(tmp_path)
    save_bc(trained, tmp_path)
    (tmp_path / STATE_FILE).write_bytes(b"not a torch file")
    with pytest.raises(DataError, match="bc_state.pt: its sha256 .* differs from the one in bc_config.json"):
        load_bc(tmp_path)


def test_config_validation():
    with pytest.raises(ModelError, match="activation must be one of"):
        BCConfig(activation="gelu")
    with pytest.raises(ModelError, match="hidden must be"):
        BCConfig(hidden=())
    with pytest.raises(ModelError, match="three positive shares"):
        BCConfig(fractions=(0.5, 0.5, 0.5))
    with pytest.raises(ModelError, match="epochs, batch_size and threads"):
        BCConfig(epochs=0)


def test_causal_kinematics_matches_hand_computation():
    x = np.full(8, 60.0)
    y = np.cumsum(np.r_[0.0, np.full(7, 4.0)])  # 40 ft/s from frame 1 on
    speed, acc = causal_kinematics(x, y, 30.0)
    assert speed.tolist() == [30.0] + [40.0] * 7
    # acc_t = (speed_t - speed_{t-5}) / 0.5, speeds before frame 0 equal speed_0
    np.testing.assert_allclose(acc, [0.0] + [11.2] * 5 + [0.0, 0.0])
