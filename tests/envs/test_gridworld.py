"""The thesis's gridworld: dynamics, indexing, rewards and the gymnasium interface."""

import numpy as np
import pytest

from safeopt import ModelError
from safeopt.envs import DOWN, LEFT, RIGHT, STAY, UP, GridWorld, GridWorldEnv


def test_defaults_are_the_thesis_layout():
    g = GridWorld()
    assert (g.n_rows, g.n_cols, g.slip) == (5, 5, 0.3)
    assert g.forbidden == ((0, 4),) and g.terminal == ((4, 4),)
    assert g.forbidden_mask[g.state(0, 4)] and g.terminal_mask[g.state(4, 4)]
    assert g.coords(g.state(2, 3)) == (2, 3)


def test_slip_replaces_the_action_by_a_uniform_one():
    g = GridWorld(slip=0.3)
    P = g.P.toarray().reshape(25, 5, 25)
    s = g.state(2, 2)
    assert P[s, RIGHT, g.state(2, 3)] == pytest.approx(0.7 + 0.06)
    for dest in (g.state(2, 1), g.state(1, 2), g.state(3, 2), s):
        assert P[s, RIGHT, dest] == pytest.approx(0.06)
    # corner: moving up or left stays in place
    c = g.state(0, 0)
    assert P[c, UP, c] == pytest.approx(0.7 + 0.06 * 3)
    assert P[c, STAY, c] == pytest.approx(0.7 + 0.06 * 3)
    assert P[c, DOWN, g.state(1, 0)] == pytest.approx(0.76)
    assert P[c, LEFT, c] == pytest.approx(0.88)
    np.testing.assert_allclose(P.sum(axis=2), 1.0)
    t = g.state(4, 4)
    np.testing.assert_allclose(P[t, :, t], 1.0)


def test_to_mdp_and_random_reward():
    g = GridWorld(6, 7, forbidden=[(0, 6), (2, 3)], terminal=[(5, 6)])
    r = g.random_reward(np.random.default_rng(0))
    assert np.all(r[~g.terminal_mask] < 0) and np.all(r[g.terminal_mask] == 0)
    assert r[g.forbidden_mask].max() < r[~g.forbidden_mask & ~g.terminal_mask].min()
    mdp = g.to_mdp(r)
    assert mdp.is_episodic and mdp.n_states == 42
    np.testing.assert_allclose(mdp.d0[~g.terminal_mask], 1 / 41)
    assert mdp.P.nnz <= 42 * 5 * 5  # sparse: at most five successors per pair


def test_bad_layouts_raise():
    with pytest.raises(ModelError, match="both forbidden and terminal"):
        GridWorld(forbidden=[(4, 4)])
    with pytest.raises(ModelError, match="outside the 5x5 grid"):
        GridWorld(terminal=[(5, 0)])
    with pytest.raises(ModelError, match="slip must lie in"):
        GridWorld(slip=1.5)
    with pytest.raises(ModelError, match=r"R must have shape \(25,\) or \(25, 5\)"):
        GridWorld().to_mdp(np.zeros(3))
    with pytest.raises(ModelError, match="need low < high < 0"):
        GridWorld().random_reward(np.random.default_rng(0), high=0.5)


def test_gymnasium_env_passes_the_checker_and_is_seeded():
    from gymnasium.utils.env_checker import check_env

    g = GridWorld()
    env = GridWorldEnv(g, g.random_reward(np.random.default_rng(0)), max_steps=50)
    check_env(env, skip_render_check=True)

    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(20):
            obs, rew, term, trunc, _ = env.step(RIGHT)
            out.append(obs)
            if term or trunc:
                break
        return out

    assert rollout(3) == rollout(3)
    env.reset(seed=0)
    env._s = 0  # put the agent far from the marked cells
    assert env.render().splitlines() == ["A...X", ".....", ".....", ".....", "....T"]
    with pytest.raises(ModelError, match="not in"):
        env.step(7)
