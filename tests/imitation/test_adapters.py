"""Demonstrations from and to the imitation library's Trajectory and Minari episodes.

Neither library is installed in CI, so the conversions are tested on stand-ins with the same fields:
``_ImitationTrajectory`` copies imitation.data.types.Trajectory (obs, acts, infos, terminal), and
``_EpisodeData`` copies minari.EpisodeData (id, observations, actions, rewards, terminations,
truncations, infos); a dataset stand-in offers Minari's ``iterate_episodes``. Real episodes of
gymnasium's FrozenLake are recorded into them and read back against ``MDP.from_gymnasium``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest

from safeopt.errors import DataError
from safeopt.imitation import check_trajectories, empirical_occupancy
from safeopt.imitation.adapters import from_imitation, from_minari, to_imitation, to_minari_buffers
from safeopt.mdp import MDP


@dataclass(frozen=True)
class _ImitationTrajectory:
    obs: np.ndarray
    acts: np.ndarray
    infos: np.ndarray | None
    terminal: bool


@dataclass(frozen=True)
class _EpisodeData:
    id: int
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    infos: dict


class _Dataset:
    def __init__(self, episodes):
        self.episodes = episodes

    def iterate_episodes(self):
        yield from self.episodes


def _record(n: int, max_steps: int = 8):
    """FrozenLake episodes under a random policy: (obs, acts, rewards, terminated, truncated) lists."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make("FrozenLake-v1", max_episode_steps=max_steps)
    rng = np.random.default_rng(0)
    out = []
    for seed in range(n):
        s, _ = env.reset(seed=seed)
        obs, acts, rews = [int(s)], [], []
        while True:
            a = int(rng.integers(4))
            s, r, term, trunc, _ = env.step(a)
            obs.append(int(s))
            acts.append(a)
            rews.append(r)
            if term or trunc:
                out.append((obs, acts, rews, term, trunc))
                break
    return env, out


def test_imitation_round_trip_on_frozenlake_episodes():
    env, episodes = _record(20)
    mdp = MDP.from_gymnasium(env, gamma=1.0)
    sink = mdp.n_states - 1
    recorded = [_ImitationTrajectory(np.array(o), np.array(a),
                                     np.array([{}] * (len(a) - 1) + [{"TimeLimit.truncated": tr and not te}]),
                                     True)
                for o, a, _, te, tr in episodes]
    demos = from_imitation(recorded, terminal_state=sink)
    check_trajectories(mdp, demos)  # they fit the imported MDP
    assert [d.terminated for d in demos] == [bool(t) for _, _, _, t, _ in episodes]
    assert [d.truncated for d in demos] == [not t for _, _, _, t, _ in episodes]
    assert any(d.terminated for d in demos) and any(d.truncated for d in demos)
    for d, (o, a, _, term, _) in zip(demos, episodes):
        np.testing.assert_array_equal(d.actions, a)
        np.testing.assert_array_equal(d.states[:-1], o[:-1])
        assert d.states[-1] == (sink if term else o[-1])
    back = to_imitation(demos, factory=_ImitationTrajectory)
    again = from_imitation(back)
    for x, y in zip(demos, again):
        np.testing.assert_array_equal(x.states, y.states)
        assert (x.terminated, x.truncated) == (y.terminated, y.truncated)
    assert all(t.terminal for t in back)


@pytest.mark.filterwarnings("ignore:.*truncated")
def test_minari_round_trip_and_dataset_form():
    env, episodes = _record(15)
    mdp = MDP.from_gymnasium(env)
    sink = mdp.n_states - 1
    eps = [_EpisodeData(i, np.array(o), np.array(a), np.array(r, float), np.r_[np.zeros(len(a) - 1, bool), te],
                        np.r_[np.zeros(len(a) - 1, bool), tr], {}) for i, (o, a, r, te, tr) in enumerate(episodes)]
    demos = from_minari(_Dataset(eps), terminal_state=sink)
    check_trajectories(mdp, demos)
    buffers = to_minari_buffers(demos, mdp=mdp)
    for buf, d, (o, a, _, te, _) in zip(buffers, demos, episodes):
        np.testing.assert_array_equal(buf["observations"], d.states)
        np.testing.assert_array_equal(buf["observations"][:-1], o[:-1])
        assert buf["observations"][-1] == (sink if te else o[-1])
        np.testing.assert_array_equal(buf["actions"], a)
        # the MDP's expected reward of each step; FrozenLake's reward is 1 only on entering the goal
        assert buf["rewards"].shape == (len(a),) and np.all((buf["rewards"] >= 0) & (buf["rewards"] <= 1))
        assert bool(buf["terminations"][-1]) == bool(te) and bool(buf["truncations"][-1]) == (not te)
    goal = to_minari_buffers(demos, final_state=15)
    assert all(b["observations"][-1] == 15 for b, d in zip(goal, demos) if d.terminated)
    again = from_minari(buffers, terminal_state=sink)  # dict episodes, as in Minari's buffers
    np.testing.assert_array_equal(empirical_occupancy(mdp, again), empirical_occupancy(mdp, demos))


def test_observations_that_are_not_indices():
    ep = {"observations": np.array([[0.5, 1.0], [1.0, 2.0]]), "actions": np.array([0]),
          "terminations": np.array([True]), "truncations": np.array([False])}
    with pytest.raises(DataError, match=r"episode 0: observations must be integer indices.*obs_to_state"):
        from_minari([ep])
    demos = from_minari([ep], obs_to_state=lambda o: int(o[1]))
    np.testing.assert_array_equal(demos[0].states, [1, 2])
    assert demos[0].terminated and not demos[0].truncated


def test_malformed_inputs_are_data_errors():
    with pytest.raises(DataError, match=r"episode 0 \(dict\) is not a Minari episode: it lacks terminations"):
        from_minari([{"observations": [0, 1], "actions": [0], "truncations": [False]}])
    with pytest.raises(DataError, match=r"trajectory 0 \(tuple\) is not an imitation Trajectory"):
        from_imitation([(np.array([0, 1]), np.array([0]))])
    bad = _ImitationTrajectory(np.array([0, 1, 2]), np.array([0]), None, True)
    with pytest.raises(DataError, match=r"episode 0: 1 action\(s\) need 2 observations"):
        from_imitation([bad])


def test_to_imitation_without_the_library_says_how_to_install():
    try:
        import imitation  # noqa: F401
    except ImportError:
        with pytest.raises(DataError, match=r"pip install imitation"):
            to_imitation(from_minari([{"observations": [0, 1], "actions": [0], "terminations": [True],
                                       "truncations": [False]}]))
    else:  # the real library: its Trajectory validates the same fields
        out = to_imitation(from_minari([{"observations": [0, 1], "actions": [0], "terminations": [True],
                                         "truncations": [False]}]))
        assert out[0].terminal and len(out[0]) == 1
