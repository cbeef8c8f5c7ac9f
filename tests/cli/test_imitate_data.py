"""``safeopt imitate --mdp FILE --demos FILE``: the imitation comparison on a user's own saved MDP and
demonstrations (here Taxi, imported from gymnasium, and its optimal policy's demonstrations)."""

from __future__ import annotations

import csv
import warnings

import gymnasium as gym
import numpy as np
import pytest

from safeopt.cli import main
from safeopt.imitation import empirical_occupancy, sample_trajectories
from safeopt.mdp import MDP, policy_iteration
from safeopt.persistence import save


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mdp = MDP.from_gymnasium(gym.make("CliffWalking-v1"))
    expert = policy_iteration(mdp).policy
    demos = sample_trajectories(mdp, expert, 20, rng=np.random.default_rng(0))
    folder = tmp_path_factory.mktemp("data")
    return save(folder / "cliff.npz", mdp), save(folder / "demos.npz", demos), mdp, demos


def test_imitate_on_user_files(tmp_path, files, capsys):
    mdp_file, demos_file, mdp, demos = files
    out = tmp_path / "out"
    code = main(["imitate", "--mdp", str(mdp_file), "--demos", str(demos_file), "--methods",
                 "distribution_matching", "imitate_l1[state]", "behavioral_cloning", "--out", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "demonstrations' empirical value J = -13.000000" in text  # every demonstration takes the 13-step path
    for name in ("imitation.csv", "imitation.md", "imitation_value_error.png", "imitation_comparison.png",
                 "run.json"):
        assert (out / name).stat().st_size > 0
    rows = list(csv.DictReader((out / "imitation.csv").open()))
    assert [r["method"] for r in rows] == ["distribution_matching", "imitate_l1[state]", "behavioral_cloning"]
    assert all(int(r["n_demos"]) == len(demos) for r in rows)
    # a deterministic expert's demonstrations are matched exactly by distribution matching and BC
    dm = rows[0]
    assert float(dm["value_error"]) < 1e-6 and float(dm["occupancy_l1"]) < 1e-6
    assert "cliff.npz" in (out / "imitation.md").read_text()
    assert np.isclose(empirical_occupancy(mdp, demos).sum(), 13.0)


def test_imitate_needs_both_files(tmp_path, files, capsys):
    mdp_file = files[0]
    assert main(["imitate", "--mdp", str(mdp_file), "--out", str(tmp_path / "o")]) == 1
    assert "--mdp and --demos go together" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_imitate_with_swapped_or_damaged_files(tmp_path, files, capsys):
    mdp_file, demos_file = files[:2]
    assert main(["imitate", "--mdp", str(demos_file), "--demos", str(mdp_file), "--out", str(tmp_path / "o")]) == 1
    assert "holds a demonstrations, not an MDP" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(mdp_file.read_bytes()[:100])
    assert main(["imitate", "--mdp", str(bad), "--demos", str(demos_file), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "bad.npz: not a readable safeopt .npz file" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
