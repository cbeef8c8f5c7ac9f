"""``benchmarks/imitation_lps.py`` runs exactly the backends asked for (the cvxpy baseline only on request)."""

from __future__ import annotations

import sys

import pytest

from tests.support.paths import ROOT


@pytest.fixture()
def imitation_lps(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import imitation_lps

    yield imitation_lps
    sys.modules.pop("imitation_lps", None)


def test_the_planning_backends_map_to_the_imitation_paths_and_nothing_else(imitation_lps):
    backends = {b for _, b, _, _ in imitation_lps.jobs(["structured", "ipm"])}
    assert backends == {"auto", "ipm"}
    assert {b for _, b, _, _ in imitation_lps.jobs(["structured", "ipm", "cvxpy"])} == {"auto", "ipm", "cvxpy"}
    assert imitation_lps.jobs(["highs-ds"]) == []
    names = {name for name, _, _, _ in imitation_lps.jobs(["structured"])}
    assert names == {"imitation l1 (identity)", "imitation l1 (random16)"}


def test_the_baseline_runs_under_its_own_timeout(imitation_lps, monkeypatch):
    seen = []
    monkeypatch.setattr(imitation_lps, "_run", lambda fn, args, timeout: seen.append((args[2], timeout)) or
                        {"status": "timeout", "total_s": float("nan")})
    imitation_lps.bench_rows([5], ["auto", "cvxpy"], timeout=30.0, baseline_timeout=7.0, features=["random16"])
    assert seen == [("auto", 30.0), ("cvxpy", 7.0)]
