"""The chapter-5 experiment on the real NGSIM US-101 merges (``safeopt merge``).

Its core, :func:`run_comparison` (human drivers, the policy alone and the policy + each safety filter,
in each traffic mode), is the stable entry point that :mod:`safeopt.sweep` calls:
``run_comparison(merges, policy, *, test_ids, filters, traffics=("replay", "closed"), world=None,
sim=None, simulate_ids=None, progress=False, policy_name="bc") -> ComparisonResult``.
"""

from __future__ import annotations

from safeopt.experiments.comparison import ComparisonResult, fill_comparison, run_comparison

__all__ = ["ComparisonResult", "fill_comparison", "run_comparison"]
