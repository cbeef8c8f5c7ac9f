"""Figures of the gridworld safety experiment (thesis figures 6-8), built on :mod:`safeopt.plots.grid`.

Each function takes a :class:`~safeopt.experiments.gridworld_safety.GridSafetyExperiment` and returns a matplotlib
figure (Agg backend); :func:`safeopt.experiments.report.write_report` and the example save them.
"""

from __future__ import annotations

import numpy as np

from safeopt.plots.grid import draw_policy, draw_values, new_figure

__all__ = ["reward_figure", "policy_figure", "value_figure", "failure_figure"]


def reward_figure(exp):
    """Figure 6: the ground-truth reward and the artificial reward of eq. 4.13, as heat maps."""
    fig, axes = new_figure(2)
    draw_values(axes[0], exp.grid, exp.reward, title="ground-truth reward", cmap="magma")
    draw_values(axes[1], exp.grid, exp.artificial_reward, title="artificial reward (eq. 4.13)", cmap="magma")
    return fig


def policy_figure(exp, *, definition: str = "reach"):
    """Figure 7: expert, pi_safe and the switching policy as arrows, the unsafe cells in yellow; plus the
    certified switching policy and the safety-constrained LP's policy."""
    U = exp.unsafe[definition].mask
    panels = [("expert", "pi_exp", None), ("pi_safe", "pi_safe", U),
              (f"switching ({definition})", "switching 4.12\n", U),
              (f"certified switching ({definition})", "certified switching\n", U),
              ("safe_imitation_lp", f"safe LP, delta={exp.delta:g}", None)]
    fig, axes = new_figure(len(panels), size=4.5)
    for ax, (key, title, marked) in zip(axes, panels):
        draw_policy(ax, exp.grid, exp.policies[key], title=title, marked=marked)
    return fig


def value_figure(exp, *, agent: str = "switching (reach)"):
    """Figure 8: per-state values of expert and agent under the true reward and their relative error."""
    V_e, V_a = exp.values["expert"], exp.values[agent]
    rel = np.where(np.abs(V_e) > 0, np.abs(V_e - V_a) / np.maximum(np.abs(V_e), 1e-300), 0.0)
    fig, axes = new_figure(3)
    draw_values(axes[0], exp.grid, V_e, title="V expert")
    draw_values(axes[1], exp.grid, V_a, title=f"V {agent}")
    draw_values(axes[2], exp.grid, rel, title="relative error |V_e - V_a| / |V_e|", cmap="Reds")
    return fig


def failure_figure(exp, keys=("imitation (l1 LP)", "switching (reach)", "certified switching (reach)",
                              "safe_imitation_lp")):
    """Beyond the thesis: the exact probability of ever entering a forbidden cell from each start cell."""
    fig, axes = new_figure(len(keys))
    for ax, key in zip(axes, keys):
        c = exp.reports[key]
        draw_values(ax, exp.grid, c.failure_probability, title=f"P(fail) {key}\nfrom d0: {c.failure_from_d0:.4f}",
                    cmap="Reds")
    return fig
