"""Plan on the thesis's 5x5 gridworld by every method and compare their certificates.

    python examples/planning_gridworld.py
"""

import numpy as np

from safeopt.envs import GridWorld
from safeopt.mdp import policy_iteration, solve_dual_lp, solve_primal_lp, value_iteration

grid = GridWorld()  # 5x5, slip 0.3, forbidden top-right, terminal bottom-right
reward = grid.random_reward(np.random.default_rng(0))  # strictly negative: a well-posed SSP
mdp = grid.to_mdp(reward)  # gamma = 1, d0 uniform over non-terminal cells

pi = policy_iteration(mdp)
vi = value_iteration(mdp, tol=1e-9)
print(f"policy iteration: {pi.iterations} improvements, certified ||V - V*|| <= {pi.bound:.1e}")
print(f"value iteration:  {vi.iterations} backups,      certified ||V - V*|| <= {vi.bound:.1e}")
for backend in ("structured", "clarabel", "highs"):
    for solve in (solve_dual_lp, solve_primal_lp):
        res = solve(mdp, backend=backend)
        cert = res.certificate()
        print(f"{solve.__name__:16s} {backend:10s} objective {res.objective:+.6f}  "
              f"|V - V_PI| {np.max(np.abs(res.V - pi.V)):.1e}  gap {cert['duality_gap']:.1e}")
