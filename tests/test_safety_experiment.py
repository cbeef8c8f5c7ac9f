"""The gridworld safety experiment (thesis 4.3) and its CLI module."""

import argparse
import csv

import numpy as np
import pytest

from safeopt.cli import gridworld as cli
from safeopt.errors import ModelError
from safeopt.experiments.gridworld_safety import TABLE_COLUMNS, default_forbidden, run_gridworld_experiment


@pytest.fixture(scope="module")
def exp10():
    return run_gridworld_experiment(10, rng=np.random.default_rng(0))


def test_experiment_guarantees_hold_on_10x10(exp10):
    e = exp10
    F = e.grid.forbidden_mask
    assert F.sum() == len(default_forbidden(10)) >= 4
    assert np.all(e.mdp.d0[F | e.unsafe["reach"].mask] == 0)  # starts are safe
    x_il = e.reports["imitation (l1 LP)"].failure_probability
    for d in ("one-step", "reach"):
        x_cert = e.reports[f"certified switching ({d})"].failure_probability
        assert np.all(x_cert <= x_il + 1e-9)  # Theorem 6a, from every start
    assert e.reports["safe_imitation_lp"].failure_from_d0 <= e.delta + 1e-10
    assert e.reports["pi_safe"].failure_from_d0 <= min(c.failure_from_d0 for c in e.reports.values()) + 1e-12
    rows = {r.policy: r for r in e.rows}
    assert rows["expert"].rel_value_error == 0.0
    assert all(r.proper for r in e.rows)
    assert set(rows) == set(e.policies)


def test_plain_switching_can_be_less_safe_than_imitation(exp10):
    # Measured (seed 0): the thesis's switching policy fails more often than pure imitation from d0.
    rows = {r.policy: r for r in exp10.rows}
    assert rows["switching (reach)"].fail_d0 > rows["imitation (l1 LP)"].fail_d0
    assert rows["certified switching (reach)"].fail_d0 <= rows["imitation (l1 LP)"].fail_d0


def test_default_forbidden_cells():
    assert default_forbidden(5) == [(0, 4)]
    cells = default_forbidden(20)
    assert (0, 19) in cells and (19, 19) not in cells and len(cells) == len(set(cells)) >= 10


def test_experiment_rejects_unknown_features():
    with pytest.raises(ModelError, match="features must be 'identity' or 'coordinates'"):
        run_gridworld_experiment(5, features="pixels", rng=np.random.default_rng(0))


def test_cli_help_and_reproduce_stage(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="safeopt")
    cli.register(parser.add_subparsers(dest="command"))
    with pytest.raises(SystemExit) as info:
        parser.parse_args(["gridworld", "--help"])
    assert info.value.code == 0
    assert "thesis section 4.3" in capsys.readouterr().out
    args = parser.parse_args(["gridworld", "--sizes", "5", "--out", str(tmp_path)])
    assert args.func is cli.run and args.delta == 0.05
    from safeopt.cli import reproduce
    from safeopt.cli.output import run_experiment

    config, experiment = dict((f, s) for _, f, s in reproduce.STAGES)["gridworld"](True)
    assert config.quick and config.grid_sizes == (5,)
    assert run_experiment(experiment, out=tmp_path / "stage", force=False, command="gridworld", args=config) == 0
    tmp_path = tmp_path / "stage"
    for name in ("rewards", "policies", "values", "failure"):
        assert (tmp_path / f"gridworld_5x5_{name}.png").stat().st_size > 1000
    with open(tmp_path / "gridworld_safety.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["policy"] for r in rows][:2] == ["expert", "imitation (l1 LP)"]
    assert set(rows[0]) == set(TABLE_COLUMNS)
    assert "| 5x5 | safe_imitation_lp |" in (tmp_path / "gridworld_safety.md").read_text()
