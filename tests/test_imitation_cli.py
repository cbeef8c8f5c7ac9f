"""``safeopt imitate`` (registered on a fresh parser), its reproduce stage and the example script."""

from __future__ import annotations

import argparse
import csv
import runpy
import sys

import pytest

from safeopt.cli import imitate
from safeopt.errors import ModelError
from safeopt.experiments.imitation import METHODS, imitation_table


def _parser():
    parser = argparse.ArgumentParser(prog="safeopt")
    imitate.register(parser.add_subparsers(dest="command"))
    return parser


def test_help_lists_the_options(capsys):
    with pytest.raises(SystemExit) as exc:
        _parser().parse_args(["imitate", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--n-demos" in out and "--backend" in out and "imitation_value_error.png" in out


def test_run_writes_table_csv_and_figure(tmp_path, capsys):
    args = _parser().parse_args(["imitate", "--n-demos", "10", "30", "--methods", "distribution_matching",
                                 "lpal[state costs]", "behavioral_cloning", "--out", str(tmp_path)])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "| n_demos | method | value_error" in out
    rows = list(csv.DictReader((tmp_path / "imitation.csv").open()))
    assert len(rows) == 6 and {r["method"] for r in rows} == {"distribution_matching", "lpal[state costs]",
                                                            "behavioral_cloning"}
    assert all(float(r["value_error"]) >= 0 for r in rows)
    assert (tmp_path / "imitation_value_error.png").stat().st_size > 1000
    assert (tmp_path / "imitation_comparison.png").stat().st_size > 1000
    assert (tmp_path / "imitation.md").read_text().startswith("# Imitation on the 5x5 gridworld")


def test_every_method_runs_and_lp_certificates_are_tight():
    rows, ctx = imitation_table((20,), seed=1)
    assert [r["method"] for r in rows] == list(METHODS)
    for r in rows:
        assert r["episode_length"] > 0 and r["value_error"] <= abs(ctx["J_expert"])
        if r["method"] not in ("behavioral_cloning", "maxent_irl[state]"):
            assert r["certificate"] <= 1e-6
    with pytest.raises(ModelError, match="unknown method"):
        imitation_table((5,), methods=["gail"])


def test_conic_methods_in_the_table_and_figure(tmp_path, capsys):
    args = _parser().parse_args(["imitate", "--n-demos", "10", "30", "--methods", "mce_irl_convex[state]",
                                 "gail_tabular[lam=0.01]", "distribution_matching", "--out", str(tmp_path)])
    assert args.func(args) == 0
    rows = list(csv.DictReader((tmp_path / "imitation.csv").open()))
    assert {r["method"] for r in rows} == {"mce_irl_convex[state]", "gail_tabular[lam=0.01]",
                                           "distribution_matching"}
    for r in rows:  # certified: the largest recomputed gap of every program the method solved
        assert 0 <= float(r["certificate"]) <= 1e-6 and float(r["seconds"]) > 0
        assert float(r["value_error"]) >= 0 and float(r["occupancy_l1"]) >= 0
    assert "gail_tabular[lam=0.01]" in capsys.readouterr().out
    assert (tmp_path / "imitation_comparison.png").stat().st_size > 1000


def test_reproduce_stage_quick(tmp_path, capsys):
    from safeopt.cli import reproduce
    from safeopt.cli.output import run_experiment

    config, experiment = dict((f, s) for _, f, s in reproduce.STAGES)["imitate"](True)
    assert config.quick and config.demo_counts == (10, 100)
    assert run_experiment(experiment, out=tmp_path, force=True, command="imitate", args=config) == 0
    rows = list(csv.DictReader((tmp_path / "imitation.csv").open()))
    assert {int(r["n_demos"]) for r in rows} == {10, 100}
    assert len(rows) == 2 * len(METHODS)


def test_example_script_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["imitation_gridworld.py", str(tmp_path), "--n-demos", "10", "--size", "4"])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path("examples/imitation_gridworld.py", run_name="__main__")
    assert exc.value.code == 0
    assert "imitate_l1 value" in capsys.readouterr().out
    assert (tmp_path / "imitation_value_error.png").exists()
