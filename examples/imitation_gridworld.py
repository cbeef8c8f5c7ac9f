"""Imitation by occupancy matching on the thesis's 5x5 gridworld: every method, 10/100/1000 demonstrations.

Run from the repository root::

    python examples/imitation_gridworld.py [--n-demos 10 100 1000] [--size 5] [--out DIR]

The first part shows the API step by step on one data set; the second runs the full comparison that
``safeopt imitate`` prints (value error against the expert, occupancy l1 error, time, certificate gap)
and writes its table and figures into ``--out`` (default: ``safeopt-examples/imitation`` in the
system's temporary folder, never the checkout), with a progress line before each method.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from safeopt.envs import GridWorld
from safeopt.imitation import (
    distribution_matching,
    empirical_occupancy,
    imitate_l1,
    random_features,
    sample_trajectories,
)
from safeopt.mdp import occupancy, policy_evaluation, policy_iteration

DEFAULT_OUT = Path(tempfile.gettempdir()) / "safeopt-examples" / "imitation"


def walkthrough(seed: int = 0, size: int = 5) -> None:
    rng = np.random.default_rng(seed)
    grid = GridWorld(size, size)  # slip 0.3, forbidden top-right, terminal bottom-right
    mdp = grid.to_mdp(grid.random_reward(rng))  # episodic (SSP), reward maximised
    expert = policy_iteration(mdp).policy
    J_expert = mdp.d0 @ policy_evaluation(mdp, expert)

    demos = sample_trajectories(mdp, expert, 100, rng=rng)  # 100 episodes from d0
    mu_hat = empirical_occupancy(mdp, demos)  # eq. 3.15: mean visit counts per episode

    phi = random_features(rng, mdp, 16)  # 16 random state-action features
    res = imitate_l1(mdp, demos, phi)  # eq. 4.10 (demonstrations or mu_hat), shortest point of the optimal face
    print(f"expert value {J_expert:.4f}; imitate_l1 value {res.value(mdp):.4f}; "
          f"||Phi^T (mu - mu_hat)||_1 = {res.objective:.3g}; episode length {res.episode_length:.2f}")
    print(f"  adversary w* (features carrying the gap): {np.round(res.adversary, 2)}")
    print(f"  {res}")  # a one-line summary; the arrays are attributes (res.mu, res.policy, ...)
    eps = np.abs(occupancy(mdp, expert) - mu_hat).sum()
    dm = distribution_matching(mdp, mu_hat)
    print(f"distribution matching: value {dm.value(mdp):.4f}; eq. 3.19 bound 2 eps = {2 * eps:.3f}")


def main(argv=None) -> int:
    from safeopt.experiments.imitation import ImitationConfig, run
    from safeopt.experiments.report import write_report

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", nargs="?", type=Path, default=None, help="output folder (same as --out)")
    parser.add_argument("--out", type=Path, default=None, help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--n-demos", type=int, nargs="+", default=[10, 100, 1000], help="default 10 100 1000")
    parser.add_argument("--size", type=int, default=5, help="grid size N (N x N, default 5)")
    args = parser.parse_args(argv)
    out = args.out or args.folder or DEFAULT_OUT

    walkthrough(size=args.size)
    report = run(ImitationConfig(n_demos=tuple(args.n_demos), size=args.size, seed=0),
                 log=lambda line: print(line, flush=True))
    print(report.printed)
    out.mkdir(parents=True, exist_ok=True)
    for p in write_report(report, out):
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
