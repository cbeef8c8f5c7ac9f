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
    assert names == {"imitation l1 (identity)", "imitation l1 (random16)", imitation_lps.TWO_STAGE_JOB}
    # the fallback two-stage tie-break only where the ipm runs the face LP (auto, ipm), never on the baseline
    two = [(b, args) for name, b, _, args in imitation_lps.jobs(["structured", "ipm", "cvxpy", "clarabel"])
           if name == imitation_lps.TWO_STAGE_JOB]
    assert two == [("auto", ("random16", "auto", True)), ("ipm", ("random16", "ipm", True))]


def test_the_baseline_runs_under_its_own_timeout(imitation_lps, monkeypatch):
    seen = []
    monkeypatch.setattr(imitation_lps, "_run", lambda fn, args, timeout: seen.append((args[2], timeout)) or
                        {"status": "timeout", "total_s": float("nan")})
    imitation_lps.bench_rows([5], ["auto", "cvxpy"], timeout=30.0, baseline_timeout=7.0, features=["random16"])
    assert seen == [("auto", 30.0), ("cvxpy", 7.0)]


def test_the_fallback_two_stage_row_is_timed_and_judged_against_its_goal(imitation_lps, monkeypatch):
    """One real cell (N = 12, ipm) of the forced two-stage tie-break, and lp_scaling's goal table reading it."""
    import lp_scaling

    assert lp_scaling.FALLBACK_JOB == imitation_lps.TWO_STAGE_JOB
    row = imitation_lps.job_imitation(12, "random16", "ipm", True)
    assert row["iters"].count("+") == 1 and "face LP" in row["info"] and "(warm start)" in row["info"]
    assert row["gap"] <= 1e-4 and row["total_s"] > 0 and row["cpu_s"] > 0
    rows = [{"N": 100, "job": lp_scaling.FALLBACK_JOB, "backend": "auto", "status": "ok", "total_s": 1.5,
             "cpu_s": 1.5, "peak_MB": 90.0, "gap": 5e-6},
            {"N": 100, "job": lp_scaling.FALLBACK_JOB, "backend": "ipm", "status": "ok", "total_s": 2.5,
             "cpu_s": 2.4, "peak_MB": 90.0, "gap": 5e-6}]
    lines = lp_scaling.goal_lines(rows).splitlines()[2:]
    assert [line.split("|")[4].strip() for line in lines] == ["<= 2 s", "<= 2 s"]
    assert [line.split("|")[-2].strip() for line in lines] == ["yes", "no"]
