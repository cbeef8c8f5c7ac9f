"""Safety on the 5x5 gridworld (thesis 4.3): unsafe set, pi_safe, switching, and the safe imitation LP.

Run from the repository root:  python examples/gridworld_safety.py  (writes figures to ./results).
"""

from pathlib import Path

import numpy as np

from safeopt.plots.grid import save_figure
from safeopt.safety import certify_policy, reach_probability
from safeopt.safety.experiment import run_gridworld_experiment
from safeopt.safety.plots import policy_figure, reward_figure, value_figure

exp = run_gridworld_experiment(5, delta=0.05, rng=np.random.default_rng(0))
F = exp.grid.forbidden_mask

print("unsafe cells (one-step, eq. 4.11 as printed):", exp.unsafe["one-step"].states.tolist())
print("unsafe cells (reach: Pmin >= delta):         ", exp.unsafe["reach"].states.tolist())
pmin = reach_probability(exp.mdp, F, mode="min")
print(f"safest achievable P(fail) from d0: {pmin.from_initial(exp.mdp.d0):.4f} (certified to {pmin.bound:.1e})")

for row in exp.rows:
    print(f"{row.policy:32s} value {row.value_d0:8.4f}  rel. error {row.rel_value_error:.4f}  "
          f"P(fail) {row.fail_d0:.4f} (worst start {row.fail_worst:.4f})  length {row.episode_length:.2f}")

cert = certify_policy(exp.mdp, exp.policies["safe_imitation_lp"], F)
print(f"safe_imitation_lp: exact P(fail) {cert.failure_from_d0:.4f} <= delta {exp.delta}: "
      f"{cert.failure_from_d0 <= exp.delta}")

out = Path("results")
for name, fig in (("rewards", reward_figure(exp)), ("policies", policy_figure(exp)), ("values", value_figure(exp))):
    print("wrote", save_figure(fig, out / f"example_gridworld_5x5_{name}.png"))
