"""Saving and loading: every kind of object round-trips exactly, and a damaged or edited file is a
DataError naming the file."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from safeopt.envs import GridWorld
from safeopt.errors import DataError
from safeopt.imitation import (
    L1Result,
    LPALResult,
    empirical_occupancy,
    imitate_l1,
    lpal,
    maxent_irl,
    sample_trajectories,
    state_features,
)
from safeopt.mdp import MDP, solve_dual_lp, value_iteration
from safeopt.persistence import load, load_demonstrations, load_mdp, load_policy, load_result, save


@pytest.fixture(scope="module")
def world():
    grid = GridWorld(4, 4)
    mdp = grid.to_mdp(grid.random_reward(np.random.default_rng(3)))
    lp = solve_dual_lp(mdp, backend="clarabel")
    demos = sample_trajectories(mdp, lp.policy, 8, rng=np.random.default_rng(4))
    return mdp, lp, demos


def _same_arrays(a, b) -> None:
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
            assert x.dtype == y.dtype


def test_mdp_round_trip(tmp_path, world):
    mdp = world[0]
    path = save(tmp_path / "mdp.npz", mdp)
    back = load_mdp(path)
    assert isinstance(back, MDP)
    assert (back.P != mdp.P).nnz == 0 and back.P.shape == mdp.P.shape
    np.testing.assert_array_equal(back.R, mdp.R)
    np.testing.assert_array_equal(back.d0, mdp.d0)
    np.testing.assert_array_equal(back.terminal, mdp.terminal)
    assert back.gamma == mdp.gamma


def test_discounted_mdp_round_trip_and_suffix_added(tmp_path):
    mdp = MDP.from_dense(np.array([[[0.5, 0.5]], [[0.0, 1.0]]]), [[1.0], [-2.0]], [1.0, 0.0], 0.9)
    path = save(tmp_path / "small", mdp)
    assert path.name == "small.npz"
    back = load(path)
    np.testing.assert_array_equal(back.to_dense(), mdp.to_dense())
    assert back.gamma == 0.9 and not back.terminal.any()


def test_demonstrations_round_trip(tmp_path, world):
    mdp, _, demos = world
    back = load_demonstrations(save(tmp_path / "demos.npz", demos), mdp)
    assert len(back) == len(demos)
    for a, b in zip(demos, back):
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.actions, b.actions)
        assert (a.terminated, a.truncated) == (b.terminated, b.truncated)
    np.testing.assert_array_equal(empirical_occupancy(mdp, back), empirical_occupancy(mdp, demos))


def test_policy_round_trip(tmp_path, world):
    mdp, lp, _ = world
    det = load_policy(save(tmp_path / "det.npz", lp.policy), mdp)
    np.testing.assert_array_equal(det, lp.policy)
    assert det.dtype == lp.policy.dtype
    sto = mdp.as_stochastic_policy(lp.policy) * 0.5 + 0.5 / mdp.n_actions
    np.testing.assert_array_equal(load(save(tmp_path / "sto.npz", sto)), sto)


def test_lp_result_round_trip(tmp_path, world):
    lp = world[1]
    back = load_result(save(tmp_path / "lp.npz", lp))
    assert type(back) is type(lp)
    _same_arrays(lp, back)
    _same_arrays(lp.solution, back.solution)
    assert back.certificate == lp.certificate and back.to_dict() == lp.to_dict()
    assert back.objective == lp.objective


def test_planning_result_round_trip(tmp_path, world):
    vi = value_iteration(world[0], tol=1e-8)
    back = load(save(tmp_path / "vi.npz", vi))
    _same_arrays(vi, back)
    assert back.bound == vi.bound and back.method == vi.method


@pytest.mark.filterwarnings("ignore:maxent_irl converged for the ridge")
@pytest.mark.parametrize("method", ["imitate_l1", "lpal", "maxent_irl"])
def test_imitation_result_round_trip(tmp_path, world, method):
    mdp, _, demos = world
    phi = state_features(mdp)
    res = {"imitate_l1": lambda: imitate_l1(mdp, demos, phi),
           "lpal": lambda: lpal(mdp, demos, state_features(mdp, sign=-1)),
           "maxent_irl": lambda: maxent_irl(mdp, demos, phi, l2=1e-2, max_iter=30)}[method]()
    back = load_result(save(tmp_path / f"{method}.npz", res))
    assert type(back) is type(res)
    _same_arrays(res, back)
    assert back.objective == res.objective and back.certificate == res.certificate
    if isinstance(res, (L1Result, LPALResult)):
        assert back.certificates == res.certificates
    assert back.value(mdp) == res.value(mdp)
    assert not back.policy.flags.writeable  # results stay read-only after loading


def _rewrite(src, dst, edit) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, edit(item.filename, zin.read(item.filename)))


def test_tampered_array_fails_checksum(tmp_path, world):
    path = save(tmp_path / "mdp.npz", world[0])
    bad = tmp_path / "bad.npz"

    def edit(name, data):
        if name == "R.npy":
            arr = bytearray(data)
            arr[-1] ^= 0xFF  # flip the bits of one reward byte
            return bytes(arr)
        return data

    _rewrite(path, bad, edit)
    with pytest.raises(DataError, match=r"bad\.npz: checksum mismatch"):
        load(bad)


def test_edited_header_fails_checksum(tmp_path, world):
    path = save(tmp_path / "lp.npz", world[1])
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(str(arrays["__header__"]))
    header["meta"]["fields"]["objective"]["v"] = 123.0
    arrays["__header__"] = np.array(json.dumps(header))
    edited = tmp_path / "edited.npz"
    np.savez(edited, **arrays)
    with pytest.raises(DataError, match=r"edited\.npz: checksum mismatch"):
        load(edited)


def test_truncated_file_is_data_error(tmp_path, world):
    path = save(tmp_path / "demos.npz", world[2])
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DataError, match=r"cut\.npz: not a readable safeopt \.npz file"):
        load(cut)


def test_foreign_npz_missing_file_and_wrong_kind(tmp_path, world):
    plain = tmp_path / "plain.npz"
    np.savez(plain, x=np.arange(3))
    with pytest.raises(DataError, match=r"plain\.npz: not a safeopt file"):
        load(plain)
    with pytest.raises(DataError, match=r"nope\.npz: no such file"):
        load(tmp_path / "nope.npz")
    demos = save(tmp_path / "demos.npz", world[2])
    with pytest.raises(DataError, match=r"demos\.npz: holds a demonstrations, not an MDP"):
        load_mdp(demos)


def test_demonstrations_that_do_not_fit_the_mdp(tmp_path, world):
    path = save(tmp_path / "demos.npz", world[2])
    small = MDP.from_dense(np.array([[[1.0]]]), [[0.0]], [1.0], 0.5)
    with pytest.raises(DataError, match=r"demos\.npz: the demonstrations do not fit the MDP"):
        load_demonstrations(path, small)


def test_unsupported_object_is_refused(tmp_path):
    with pytest.raises(DataError, match="cannot save a dict"):
        save(tmp_path / "x.npz", {"a": 1})
    assert not (tmp_path / "x.npz").exists()
