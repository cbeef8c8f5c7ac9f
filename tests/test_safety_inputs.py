"""Bad input to the safety layer: every user-triggerable message is triggered here."""

import numpy as np
import pytest

from safeopt.envs.gridworld import GridWorld
from safeopt.errors import ModelError
from safeopt.safety import (
    artificial_reward,
    improvement_condition,
    safe_imitation_lp,
    safe_policy,
    safety_report,
    safety_row,
    switching_policy,
    unsafe_states,
)
from safeopt.testing import random_mdp

G = GridWorld(5, 5)
MDP5 = G.to_mdp(G.random_reward(np.random.default_rng(0)))
F = G.forbidden_mask
MU = np.zeros((25, 5))


@pytest.mark.parametrize("call", [
    lambda f: unsafe_states(MDP5, f, 0.05),
    lambda f: artificial_reward(MDP5, f),
    lambda f: safe_policy(MDP5, f),
    lambda f: safety_report(MDP5, np.zeros(25, dtype=int), f),
    lambda f: safe_imitation_lp(MDP5, MU, None, f, 0.05),
    lambda f: safety_row(MDP5, f),
])
def test_forbidden_set_must_be_nonempty_and_transient(call):
    with pytest.raises(ModelError, match="forbidden set is empty"):
        call(np.zeros(25, dtype=bool))
    with pytest.raises(ModelError, match=r"forbidden state\(s\) 24 are terminal"):
        call(F | G.terminal_mask)
    with pytest.raises(ModelError, match="forbidden set is empty"):
        call([])


@pytest.mark.parametrize("delta", [0.0, -0.1, 1.5, float("nan")])
def test_delta_outside_unit_interval(delta):
    with pytest.raises(ModelError, match=r"delta must lie in \(0, 1\]"):
        unsafe_states(MDP5, F, delta)
    with pytest.raises(ModelError, match=r"delta must lie in \(0, 1\]"):
        safe_imitation_lp(MDP5, MU, None, F, delta)


def test_delta_not_a_number():
    with pytest.raises(ModelError, match=r"delta must be a probability in \(0, 1\]"):
        unsafe_states(MDP5, F, "small")


def test_unknown_definition():
    with pytest.raises(ModelError, match="definition must be one of"):
        unsafe_states(MDP5, F, 0.05, definition="two-step")


@pytest.mark.parametrize("z", [0.0, -1.0, float("inf")])
def test_z_must_be_positive(z):
    with pytest.raises(ModelError, match="z must be a finite number > 0"):
        artificial_reward(MDP5, F, z=z)
    with pytest.raises(ModelError, match="z must be a finite number > 0"):
        safe_policy(MDP5, F, z=z)


@pytest.mark.parametrize("alpha", [0.5, 0.0, -3.0])
def test_alpha_at_least_one(alpha):
    with pytest.raises(ModelError, match="alpha must be a finite number >= 1"):
        artificial_reward(MDP5, F, alpha=alpha)


def test_z_alpha_not_numbers():
    with pytest.raises(ModelError, match="z and alpha must be numbers"):
        artificial_reward(MDP5, F, alpha="big")


def test_policies_of_the_wrong_shape():
    det = np.zeros(25, dtype=int)
    with pytest.raises(ModelError, match="disagree on the number of states"):
        switching_policy(det, np.zeros(24, dtype=int), np.zeros(25, dtype=bool))
    with pytest.raises(ModelError, match="different shapes"):
        switching_policy(np.full((25, 5), 0.2), np.full((25, 4), 0.25), np.zeros(25, dtype=bool))
    with pytest.raises(ModelError, match="must have shape \\(S,\\) \\(deterministic\\) or \\(S, A\\)"):
        switching_policy(np.zeros((25, 5, 1)), det, np.zeros(25, dtype=bool))
    with pytest.raises(ModelError, match="nonnegative integer action indices"):
        switching_policy(np.full(25, 0.5), det, np.zeros(25, dtype=bool))
    with pytest.raises(ModelError, match="rows summing to 1"):
        switching_policy(np.full((25, 5), 0.3), det, np.zeros(25, dtype=bool))
    with pytest.raises(ModelError, match="action index >= A = 5"):
        switching_policy(np.full(25, 7), np.full((25, 5), 0.2), np.zeros(25, dtype=bool))
    with pytest.raises(ModelError, match="unsafe must be an UnsafeSet or a boolean mask of shape \\(25,\\)"):
        switching_policy(det, det, np.zeros(24, dtype=bool))
    with pytest.raises(ModelError, match="deterministic policy must have shape \\(25,\\)"):
        safety_report(MDP5, np.zeros(24, dtype=int), F)
    with pytest.raises(ModelError, match="policy must be deterministic with shape"):
        improvement_condition(MDP5, np.full((25, 3), 1 / 3), det, np.zeros(25, dtype=bool), F)


def test_safe_imitation_lp_bad_options():
    with pytest.raises(ModelError, match="needs an episodic MDP"):
        mdp = random_mdp(np.random.default_rng(0), 6, 2, gamma=0.9)
        safe_imitation_lp(mdp, np.zeros((6, 2)), None, [0], 0.1)
    with pytest.raises(ModelError, match="count must be one of"):
        safe_imitation_lp(MDP5, MU, None, F, 0.05, count="hits")
    with pytest.raises(ModelError, match="tie_break must be 'shortest' or 'none'"):
        safe_imitation_lp(MDP5, MU, None, F, 0.05, tie_break="closest")
    with pytest.raises(ModelError, match=r"margin must lie in \[0, 1\)"):
        safe_imitation_lp(MDP5, MU, None, F, 0.05, margin=-1e-3)
    with pytest.raises(ModelError, match="mu_hat must have shape"):
        safe_imitation_lp(MDP5, np.zeros((25, 4)), None, F, 0.05)


def test_gridworld_experiment_refuses_a_grid_without_a_start_cell_before_any_warning():
    """n = 1 (the one cell is the terminal corner) is refused by name, before d0 = 0 / 0 warns."""
    import warnings

    from safeopt.experiments.gridworld_safety import run_gridworld_experiment

    for n in (1, 0, 2.5):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a numpy RuntimeWarning ahead of the error would fail here
            with pytest.raises(ModelError, match="needs n >= 2"):
                run_gridworld_experiment(n, rng=np.random.default_rng(0))
    with pytest.raises(ModelError, match="no start cell"):
        run_gridworld_experiment(2, forbidden=[(0, 0), (0, 1), (1, 0)], rng=np.random.default_rng(0))
