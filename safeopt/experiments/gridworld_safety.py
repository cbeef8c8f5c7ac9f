"""The gridworld safety experiment of thesis section 4.3 (``safeopt gridworld``), pure (no files written).

Pipeline (one way): ground-truth reward -> expert (value iteration) -> demonstrations from random safe
start states -> empirical occupancy -> imitation policy (the l1 minimax LP, eq. 4.10) -> unsafe sets
(both definitions of eq. 4.11) -> ``pi_safe`` (artificial reward, eq. 4.13) -> switching policies (eq.
4.12) and the safety-constrained LP -> exact safety reports of every policy.

"Safe start states" are the transient states outside the forbidden set and outside the reach-unsafe
set; ``d0`` is uniform over them, both for the demonstrations and for the evaluation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from safeopt.envs.gridworld import GridWorld
from safeopt.errors import ModelError
from safeopt.experiments.report import Figure, Report
from safeopt.imitation import (
    coordinate_features,
    empirical_occupancy,
    identity_features,
    imitate_l1,
    sample_trajectories,
)
from safeopt.mdp.model import MDP
from safeopt.mdp.planning import policy_evaluation, value_iteration
from safeopt.mdp.properness import improper_states
from safeopt.safety.artificial import DEFAULT_ALPHA, safe_policy
from safeopt.safety.report import SafetyReport, safety_report
from safeopt.safety.safe_lp import safe_imitation_lp
from safeopt.safety.switching import certified_switching_policy, switching_policy
from safeopt.safety.unsafe import UnsafeSet, unsafe_states
from safeopt.tables import markdown_table

__all__ = ["GridSafetyExperiment", "GridworldConfig", "PolicyRow", "default_forbidden", "run_gridworld_experiment",
           "TABLE_COLUMNS", "run"]

TABLE_COLUMNS = ("grid", "policy", "value_d0", "rel_value_error", "fail_d0", "fail_worst", "episode_length",
                 "n_switched", "proper")


def default_forbidden(n: int) -> list[tuple[int, int]]:
    """The forbidden cells of an ``n x n`` grid: the top-right cell (thesis), plus, from ``n >= 10``, a
    fixed pattern of interior cells (about one per 25 cells) that the expert must route around."""
    cells = {(0, n - 1)}
    if n >= 10:
        fractions = [(0.3, 0.4), (0.6, 0.7), (0.8, 0.2), (0.15, 0.75), (0.45, 0.15), (0.7, 0.45),
                     (0.35, 0.9), (0.9, 0.6), (0.55, 0.35), (0.2, 0.2), (0.65, 0.85), (0.85, 0.85),
                     (0.1, 0.5), (0.4, 0.6), (0.75, 0.05), (0.5, 0.5)]
        for fr, fc in fractions[: max(3, n * n // 25 - 1)]:
            cells.add((int(fr * (n - 1)), int(fc * (n - 1))))
    cells.discard((n - 1, n - 1))
    return sorted(cells)


@dataclass(frozen=True)
class PolicyRow:
    """One row of the experiment's table (see :data:`TABLE_COLUMNS`)."""

    grid: str
    policy: str
    value_d0: float
    rel_value_error: float
    fail_d0: float
    fail_worst: float
    episode_length: float
    n_switched: int
    proper: bool

    def as_dict(self) -> dict:
        return {c: getattr(self, c) for c in TABLE_COLUMNS}


@dataclass(frozen=True, eq=False)
class GridSafetyExperiment:
    """Everything the experiment computed (for the table, the figures and the tests).

    ``policies`` maps a name to an ``(S,)`` or ``(S, A)`` policy; ``values`` to its ``(S,)`` value under
    the true reward (``-inf`` from improper states); ``reports`` to its
    :class:`~safeopt.safety.report.SafetyReport`.
    """

    grid: GridWorld
    mdp: MDP
    reward: np.ndarray
    artificial_reward: np.ndarray
    unsafe: dict[str, UnsafeSet]
    policies: dict[str, np.ndarray]
    values: dict[str, np.ndarray]
    reports: dict[str, SafetyReport]
    rows: tuple[PolicyRow, ...]
    delta: float
    n_demos: int


def _values(mdp: MDP, policy) -> np.ndarray:
    bad = improper_states(mdp, policy)
    if bad.size:
        V = np.full(mdp.n_states, -np.inf)
        V[mdp.terminal] = 0.0
        return V
    return policy_evaluation(mdp, policy)


def run_gridworld_experiment(
    n: int = 5,
    *,
    forbidden=None,
    slip: float = 0.3,
    delta: float = 0.05,
    n_demos: int | None = None,
    features: str = "identity",
    alpha: float = DEFAULT_ALPHA,
    z: float = 1.0,
    rng: np.random.Generator,
) -> GridSafetyExperiment:
    """Run the section 4.3 experiment on an ``n x n`` grid (module docstring).

    Parameters
    ----------
    forbidden:
        ``(row, col)`` cells; default :func:`default_forbidden`. The terminal cell is bottom-right.
    delta:
        ``delta_safety`` for both unsafe sets and the bound of :func:`safe_imitation_lp`.
    n_demos:
        Number of expert demonstrations (default ``2 * n * n``).
    features:
        ``"identity"`` (distribution matching) or ``"coordinates"`` (few features, a harder imitation).
    rng:
        Draws the reward and the demonstrations.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ModelError(f"the gridworld experiment needs n >= 2 (an n x n grid with a start cell that is neither "
                         f"the terminal corner nor forbidden); got n = {n!r}.")
    grid = GridWorld(n, n, slip=slip, forbidden=default_forbidden(n) if forbidden is None else forbidden)
    F = grid.forbidden_mask
    reward = grid.random_reward(rng)
    mdp0 = grid.to_mdp(reward)
    unsafe_reach = unsafe_states(mdp0, F, delta, definition="reach")  # does not depend on d0
    safe_start = ~F & ~grid.terminal_mask & ~unsafe_reach.mask
    if not safe_start.any():
        safe_start = ~F & ~grid.terminal_mask
    if not safe_start.any():  # checked before d0 is formed: no 0 / 0 warning ahead of the error
        raise ModelError(f"every cell of the {n}x{n} grid is forbidden or terminal: there is no start cell. "
                         "Forbid fewer cells.")
    mdp = grid.to_mdp(reward, d0=safe_start / safe_start.sum())
    unsafe = {"one-step": unsafe_states(mdp, F, delta, definition="one-step"), "reach": unsafe_reach}

    expert = value_iteration(mdp, tol=1e-10).policy
    demos = sample_trajectories(mdp, expert, n_demos or 2 * n * n, rng=rng)
    mu_hat = empirical_occupancy(mdp, demos)
    if features == "identity":
        phi = identity_features(mdp)  # sparse (S*A, S*A)
    elif features == "coordinates":
        phi = coordinate_features(n, n, mdp.n_actions)
    else:
        raise ModelError(f"features must be 'identity' or 'coordinates'; got {features!r}")
    pi_il = imitate_l1(mdp, mu_hat, phi).policy
    sp_ = safe_policy(mdp, F, z=z, alpha=alpha)

    policies: dict[str, np.ndarray] = {"expert": expert, "imitation (l1 LP)": pi_il}
    switched: dict[str, int] = {}
    for name, U in unsafe.items():
        policies[f"switching ({name})"] = switching_policy(pi_il, sp_.policy, U)
        switched[f"switching ({name})"] = int(U.mask.sum())
        cert_pi, check = certified_switching_policy(mdp, pi_il, sp_.policy, U, F)
        policies[f"certified switching ({name})"] = cert_pi
        switched[f"certified switching ({name})"] = int(check.satisfied.sum())
    policies["safe_imitation_lp"] = safe_imitation_lp(mdp, mu_hat, phi, F, delta).policy
    policies["pi_safe"] = sp_.policy

    values = {k: _values(mdp, p) for k, p in policies.items()}
    certs = {k: safety_report(mdp, p, F) for k, p in policies.items()}
    v_exp = float(mdp.d0 @ values["expert"])
    rows = []
    for k in policies:
        v = float(mdp.d0 @ values[k])
        c = certs[k]
        rows.append(PolicyRow(f"{n}x{n}", k, v, abs(v - v_exp) / abs(v_exp), c.failure_from_d0, c.worst_failure,
                              c.episode_length_from_d0, switched.get(k, 0), c.is_proper))
    return GridSafetyExperiment(grid, mdp, reward, sp_.reward[:, 0].copy(), unsafe, policies, values, certs,
                                tuple(rows), float(delta), int(n_demos or 2 * n * n))


_LEGEND = (
    "value_d0 = d0 . V^pi under the true reward (d0 uniform over the safe start states); rel_value_error = "
    "|value - value(expert)| / |value(expert)|; fail_d0 = exact P(ever enter a forbidden cell) from d0; "
    "fail_worst = its maximum over the non-forbidden start cells; episode_length = expected steps from d0; "
    "n_switched = unsafe cells where the policy uses pi_safe. 'certified switching' switches only where "
    "the one-step improvement condition holds, which guarantees fail <= imitation's from every cell."
)


@dataclass(frozen=True)
class GridworldConfig:
    """``sizes``: grid sizes ``N``; ``seed``: seed of the reward and the demonstrations (one generator
    for all grids, in order); ``slip``: slip probability; ``delta``: delta_safety in (0, 1); ``alpha``
    and ``z``: eq. 4.13 (``alpha`` None: :data:`~safeopt.safety.artificial.DEFAULT_ALPHA`);
    ``features``: of the l1 imitation LP, ``"identity"`` or ``"coordinates"``; ``n_demos``:
    demonstrations per grid (None: ``2 N^2``); ``quick``: the 5 x 5 grid alone."""

    sizes: Sequence[int] = (5, 10, 20)
    seed: int = 0
    slip: float = 0.3
    delta: float = 0.05
    alpha: float | None = None
    z: float = 1.0
    features: str = "identity"
    n_demos: int | None = None
    quick: bool = False

    def __post_init__(self):
        if not self.sizes or any(int(n) != n or n < 1 for n in self.sizes):
            raise ModelError(f"sizes must be whole numbers >= 1, got {list(self.sizes)}")
        if not 0.0 < self.delta < 1.0:
            raise ModelError(f"delta must lie strictly between 0 and 1, got {self.delta}")
        if not self.z > 0:
            raise ModelError(f"z must be > 0, got {self.z}")
        if self.features not in ("identity", "coordinates"):
            raise ModelError(f"features must be 'identity' or 'coordinates'; got {self.features!r}")

    @property
    def grid_sizes(self) -> tuple[int, ...]:
        """The sizes that run: ``(5,)`` when ``quick``, else ``sizes``."""
        return (5,) if self.quick else tuple(int(n) for n in self.sizes)


def run(config: GridworldConfig, *, log: Callable[[str], None] | None = None) -> Report:
    """Run every grid; the report holds, per grid, ``gridworld_NxN_rewards.png``, ``_policies.png``,
    ``_values.png`` and ``_failure.png``, and ``gridworld_safety.csv`` and ``gridworld_safety.md``.
    ``log``: a line before each grid."""
    from safeopt.experiments.gridworld_figures import failure_figure, policy_figure, reward_figure, value_figure

    rng = np.random.default_rng(config.seed)
    rows, figures, lines = [], {}, []
    for n in config.grid_sizes:
        if log is not None:
            log(f"{n}x{n}: expert, imitation, unsafe sets, pi_safe, switching, safe imitation LP")
        exp = run_gridworld_experiment(
            n, slip=config.slip, delta=config.delta, n_demos=config.n_demos, features=config.features,
            alpha=DEFAULT_ALPHA if config.alpha is None else config.alpha, z=config.z, rng=rng)
        rows += [r.as_dict() for r in exp.rows]
        sets = ", ".join(f"{k}: {int(u.mask.sum())}" for k, u in exp.unsafe.items())
        lines.append(f"{n}x{n}: forbidden {exp.grid.forbidden_mask.sum()} cell(s); unsafe cells ({sets})")
        for name, draw in (("rewards", reward_figure), ("policies", policy_figure), ("values", value_figure),
                           ("failure", failure_figure)):
            figures[f"gridworld_{n}x{n}_{name}.png"] = Figure(lambda draw=draw, exp=exp: draw(exp))
    table = markdown_table(rows, TABLE_COLUMNS, style="general")
    md = (f"# Safety on the gridworld (thesis 4.3), seed {config.seed}, slip {config.slip}, delta {config.delta}\n\n"
          f"{_LEGEND}\n\n{table}\n")
    return Report(tables={"gridworld_safety.csv": pd.DataFrame(rows, columns=list(TABLE_COLUMNS))},
                  texts={"gridworld_safety.md": md}, figures=figures, printed="\n".join([*lines, table]),
                  na_rep="nan")
