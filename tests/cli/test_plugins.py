"""A user's own policy and filter on the command line, and the two examples that show it."""

from __future__ import annotations

import csv
import runpy
import sys

import pytest

from safeopt.cli import main
from safeopt.errors import ModelError
from safeopt.merge.filters.registry import make_filter, resolve
from tests.support.paths import ROOT

DATA_DIR = ROOT.parent / "shared/ngsim/us101-merges"


def test_my_filter_example_runs_a_users_policy_and_filter_through_safeopt_merge(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    monkeypatch.setattr(sys, "argv", ["merge_my_filter.py", "--out", str(out), "--data", str(DATA_DIR),
                                      "--max-merges", "3", "--traffic", "replay", "--no-figures", "--no-progress"])
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(ROOT / "examples/merge_my_filter.py"), run_name="__main__")
    assert exc.value.code == 0
    rows = list(csv.DictReader((out / "summary.csv").open()))
    policies = {r["policy"] for r in rows}
    assert {"human", "steady_policy", "steady_policy+rule", "steady_policy+leader-gap"} <= policies
    episodes = list(csv.DictReader((out / "episodes.csv").open()))
    mine = [e for e in episodes if e["policy"] == "steady_policy+leader-gap"]
    assert len(mine) == 3 and all(e["outcome"] in ("merged", "failed", "collided", "unresolved") for e in mine)
    assert "no BC training" in capsys.readouterr().out


def test_train_agent_example_trains_with_the_filter_wrapper(capsys):
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        mod = runpy.run_path(str(ROOT / "examples/train_agent_mergeenv.py"))
    finally:
        sys.path.remove(str(ROOT / "examples"))
    assert mod["main"](["--episodes", "2", "--data", str(DATA_DIR), "--traffic", "replay"]) == 0
    out = capsys.readouterr().out
    assert "episode 1/2" in out and "episode 2/2" in out and "interventions" in out and "best gain" in out


def test_plugins_name_what_is_wrong(tmp_path, capsys):
    with pytest.raises(ModelError, match="given as 'package.module:name'"):
        resolve("no-colon", what="policy")
    with pytest.raises(ModelError, match="has no attribute 'Nope'"):
        make_filter("safeopt.merge.filters.rule:Nope")
    with pytest.raises(ModelError, match="not callable"):
        make_filter("safeopt.merge.filters.registry:FILTERS")
    assert make_filter("safeopt.merge.filters.rule:RuleBasedFilter").name == make_filter("rule").name
    base = ["merge", "--out", str(tmp_path / "x"), "--data", str(DATA_DIR), "--max-merges", "2", "--no-figures"]
    assert main(base + ["--filter", "no_such_module:F"]) == 1
    assert "cannot import module 'no_such_module'" in capsys.readouterr().err
    assert main(base + ["--policy", "math:pi"]) == 1
    assert "the policy 'math:pi' is not callable" in capsys.readouterr().err
