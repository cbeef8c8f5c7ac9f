"""A damaged saved network, a diverging training run and a NaN-producing policy are clear errors."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from safeopt.errors import DataError, ModelError
from safeopt.merge.bc import CONFIG_FILE, STATE_FILE, BCConfig, BCPolicy, load_bc, save_bc, train_bc
from safeopt.merge.data import load_merges

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared/ngsim/us101-merges"
SMALL = BCConfig(hidden=(8,), epochs=1, batch_size=4096, seed=1)


@pytest.fixture(scope="module")
def merges():
    return load_merges(DATA_DIR, verify=False)[::40]


@pytest.fixture(scope="module")
def trained(merges):
    return train_bc(merges, SMALL)


def _flip(folder):
    raw = bytearray((folder / STATE_FILE).read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (folder / STATE_FILE).write_bytes(bytes(raw))


def _truncate(folder):
    raw = (folder / STATE_FILE).read_bytes()
    (folder / STATE_FILE).write_bytes(raw[: len(raw) // 3])


def _edit_config(change):
    def edit(folder):
        meta = json.loads((folder / CONFIG_FILE).read_text())
        change(meta)
        (folder / CONFIG_FILE).write_text(json.dumps(meta))
    return edit


def _weights(change):
    """Save a network whose state dict is changed by ``change`` (the config's sha256 matches it)."""
    def edit(folder, result):
        state = {k: v.clone() for k, v in result.state_dict.items()}
        change(state)
        save_bc(replace(result, state_dict=state), folder)
    return edit


DAMAGED = {
    "flipped byte": (_flip, r"bc_state.pt: its sha256 .* differs from the one in bc_config.json"),
    "truncated weights": (_truncate, r"bc_state.pt: its sha256 .* damaged, truncated"),
    "x_std all 0": (_edit_config(lambda m: m["scaling"].update(x_std=[0.0] * 10)), r"x_std must be finite and > 0"),
    "x_std negative": (_edit_config(lambda m: m["scaling"]["x_std"].__setitem__(3, -1.0)), "x_std must be finite"),
    "y_std NaN": (_edit_config(lambda m: m["scaling"]["y_std"].__setitem__(0, float("nan"))),
                  "y_std must be finite and > 0"),
    "no split": (_edit_config(lambda m: m.pop("split")), r"bc_config.json: no 'split'"),
    "no checksum": (_edit_config(lambda m: m.pop("state_sha256")), r"bc_config.json: no 'state_sha256'"),
    "bad activation": (_edit_config(lambda m: m["config"].update(activation="gelu")), "activation must be one of"),
    "config not an object": (lambda f: (f / CONFIG_FILE).write_text("[1, 2]"), "not a saved BC config"),
    "config not JSON": (lambda f: (f / CONFIG_FILE).write_text("{'config':"), r"bc_config.json: cannot be read"),
    "config missing": (lambda f: (f / CONFIG_FILE).unlink(), "bc_config.json: missing"),
}

DAMAGED_WEIGHTS = {
    "NaN weights": (_weights(lambda s: s["0.weight"].fill_(float("nan"))), "layer 0 has non-finite weights"),
    "inf bias": (_weights(lambda s: s["2.bias"].__setitem__(0, float("inf"))), "layer 1 has non-finite weights"),
    "other shapes": (_weights(lambda s: s.update({"0.weight": torch.zeros(8, 3, dtype=torch.float64)})),
                     r"layer 0: weight \(3, 8\) .* do not chain from 10 inputs"),
    "missing layer": (_weights(lambda s: s.pop("2.weight")), "cannot load the BC network .*KeyError.*2.weight"),
}


@pytest.mark.parametrize("case", list(DAMAGED))
def test_a_damaged_saved_network_is_refused(trained, tmp_path, case):
    damage, match = DAMAGED[case]
    save_bc(trained, tmp_path)
    damage(tmp_path)
    with pytest.raises(DataError, match=match):
        load_bc(tmp_path)


@pytest.mark.parametrize("case", list(DAMAGED_WEIGHTS))
def test_saved_weights_that_would_give_nan_are_refused(trained, tmp_path, case):
    damage, match = DAMAGED_WEIGHTS[case]
    damage(tmp_path, trained)
    with pytest.raises(DataError, match=match):
        load_bc(tmp_path)


def test_the_checked_round_trip_and_the_stored_checksum(trained, tmp_path, merges):
    import hashlib

    save_bc(trained, tmp_path)
    meta = json.loads((tmp_path / CONFIG_FILE).read_text())
    assert meta["state_sha256"] == hashlib.sha256((tmp_path / STATE_FILE).read_bytes()).hexdigest()
    X = np.random.default_rng(0).normal(size=(5, 10))
    np.testing.assert_array_equal(load_bc(tmp_path).policy(X), trained.policy(X))


@pytest.mark.parametrize(("field", "value", "match"), [
    ("x_std", np.zeros(10), r"x_std must be finite and > 0"),
    ("y_mean", np.array([0.0, np.inf]), "y_mean must be finite"),
    ("weights", None, "layer 0 has non-finite weights"),
    ("activation", "gelu", "activation must be one of"),
])
def test_a_policy_built_in_code_is_checked(trained, field, value, match):
    p = trained.policy
    if field == "weights":
        value = (np.full_like(p.weights[0], np.nan), *p.weights[1:])
    with pytest.raises(ModelError, match=match):
        replace(p, **{field: value})
    assert isinstance(p, BCPolicy)


@pytest.mark.parametrize("lr", [1e150, 1e300])
def test_a_diverging_training_run_is_a_model_error(merges, lr):
    with pytest.raises(ModelError, match=r"BC training diverged: at epoch 1 .* loss (inf|nan).*lower BCConfig.lr"):
        train_bc(merges, replace(SMALL, lr=lr))


@pytest.mark.parametrize("lr", [float("inf"), float("nan"), 0.0, -1e-3])
def test_a_learning_rate_that_is_not_finite_and_positive_is_refused(lr):
    with pytest.raises(ModelError, match=rf"lr a finite number > 0, got .*lr={lr}"):
        BCConfig(lr=lr)


@pytest.mark.parametrize(("case", "reason"), [
    ("truncated weights", "damaged, truncated"),
    ("no split", "no 'split'"),
    ("x_std all 0", "x_std must be finite and > 0"),
    ("config not JSON", "bc_config.json: cannot be read"),
])
def test_the_merge_command_retrains_when_its_cached_network_is_damaged(trained, merges, tmp_path, capsys, case,
                                                                       reason):
    from safeopt.experiments.merge_steps import bc_artefact, train_or_load

    old, new = tmp_path / "old", tmp_path / "new"
    save_bc(trained, old, data_checksums={"df1.csv": "x"})
    DAMAGED[case][0](old)
    got = train_or_load(merges, SMALL, retrain=False, checksums={"df1.csv": "x"}, progress=False, previous=old)
    bc_artefact(got, {"df1.csv": "x"})(new)  # what the merge report writes into its folder
    out = capsys.readouterr().out
    assert "cached copy unusable" in out and reason in out and "training again" in out and "BC network: trained" in out
    np.testing.assert_array_equal(load_bc(new).policy(np.ones((2, 10))), got.policy(np.ones((2, 10))))


def test_the_merge_command_reuses_a_sound_cached_network(trained, merges, tmp_path, capsys):
    from safeopt.experiments.merge_steps import bc_artefact, train_or_load

    save_bc(trained, tmp_path / "old", data_checksums={"df1.csv": "x"})
    got = train_or_load(merges, SMALL, retrain=False, checksums={"df1.csv": "x"}, progress=False,
                        previous=tmp_path / "old")
    bc_artefact(got, {"df1.csv": "x"})(tmp_path / "new")
    assert "loaded from" in capsys.readouterr().out and got.split == trained.split
    assert load_bc(tmp_path / "new").config == SMALL  # the new folder holds its own copy


@pytest.mark.parametrize("fractions", [(0.9, 0.2, -0.1), (0.5, 0.5), (0.7, 0.15, 0.1), (float("nan"), 0.5, 0.5)])
def test_split_by_merge_refuses_fractions_that_are_not_three_shares(fractions):
    from safeopt.merge.bc import split_by_merge

    with pytest.raises(ModelError, match="fractions must be three positive shares summing to 1"):
        split_by_merge([f"df1:{i}" for i in range(10)], fractions=fractions)


def test_non_finite_training_rows_are_named_by_merge(merges, monkeypatch):
    import safeopt.merge.bc as bc_mod

    real = bc_mod.training_rows

    def rows(ms):
        X, Y, group = real(ms)
        X = X.copy()
        X[5, 2] = np.inf
        return X, Y, group

    monkeypatch.setattr(bc_mod, "training_rows", rows)
    with pytest.raises(ModelError, match=rf"a feature row of merge {merges[0].merge_id} is not finite"):
        train_bc(merges, SMALL)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_the_policy_refuses_non_finite_features(trained, value):
    X = np.ones((3, 10))
    X[2, 4] = value
    with pytest.raises(ModelError, match="non-finite feature row 2"):
        trained.policy(X)
