"""Imitation by occupancy matching on the thesis's 5x5 gridworld: every method, 10/100/1000 demonstrations.

Run from the repository root::

    python examples/imitation_gridworld.py            # prints the table, writes results/imitation_*.png

The first part shows the API step by step on one data set; the second runs the full comparison that
``safeopt imitate`` prints (value error against the expert, occupancy l1 error, time, certificate gap).
"""

from __future__ import annotations

import sys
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


def walkthrough(seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    grid = GridWorld()  # 5x5, slip 0.3, forbidden top-right, terminal bottom-right
    mdp = grid.to_mdp(grid.random_reward(rng))  # episodic (SSP), reward maximised
    expert = policy_iteration(mdp).policy
    J_expert = mdp.d0 @ policy_evaluation(mdp, expert)

    demos = sample_trajectories(mdp, expert, 100, rng=rng)  # 100 episodes from d0
    mu_hat = empirical_occupancy(mdp, demos)  # eq. 3.15: mean visit counts per episode

    phi = random_features(rng, mdp, 16)  # 16 random state-action features
    res = imitate_l1(mdp, mu_hat, phi)  # eq. 4.10, the shortest-episode point of the optimal face
    print(f"expert value {J_expert:.4f}; imitate_l1 value {res.value(mdp):.4f}; "
          f"||Phi^T (mu - mu_hat)||_1 = {res.objective:.3g}; episode length {res.episode_length:.2f}")
    print(f"  adversary w* (features carrying the gap): {np.round(res.adversary, 2)}")
    print(f"  certificate: {res.certificate}")
    eps = np.abs(occupancy(mdp, expert) - mu_hat).sum()
    dm = distribution_matching(mdp, mu_hat)
    print(f"distribution matching: value {dm.value(mdp):.4f}; eq. 3.19 bound 2 eps = {2 * eps:.3f}")


def main(out: Path = Path("results")) -> int:
    from safeopt.cli.imitate import format_table, write_outputs
    from safeopt.imitation.experiment import COLUMNS, imitation_table

    walkthrough()
    rows, context = imitation_table((10, 100, 1000), seed=0)
    print(format_table(rows, COLUMNS))
    for p in write_outputs(rows, context, out):
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results")))
