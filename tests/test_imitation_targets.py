"""Occupancy targets are checked against the flow of d0 (summed counts, a missing normalisation), and an
imitation LP's infeasible verdict is believed only when the graph proves the flow polytope empty."""

import warnings

import numpy as np
import pytest

from safeopt import MDP, InfeasibleError, ModelError, SolverError
from safeopt.envs import GridWorld
from safeopt.imitation import (
    coordinate_features,
    distribution_matching,
    empirical_occupancy,
    imitate_l1,
    lpal,
    sample_trajectories,
    state_features,
)
from safeopt.imitation.empirical import flow_scale
from safeopt.mdp import occupancy, policy_iteration
from safeopt.safety import safe_imitation_lp
from safeopt.solvers import BACKENDS
from safeopt.solvers.backend_answer import BackendAnswer
from safeopt.solvers.status import Status
from safeopt.testing import random_mdp, random_policy

GRID = GridWorld()
SSP = GRID.to_mdp(GRID.random_reward(np.random.default_rng(0)))
DISC = GRID.to_mdp(GRID.random_reward(np.random.default_rng(0)), gamma=0.9)
PHI = coordinate_features(5, 5, 5)


def demo_occupancy(mdp, n, seed=1):
    expert = policy_iteration(mdp).policy
    return empirical_occupancy(mdp, sample_trajectories(mdp, expert, n, rng=np.random.default_rng(seed)))


MU_SSP = demo_occupancy(SSP, 20)
MU_DISC = demo_occupancy(DISC, 20)

TARGET_TAKERS = {
    "imitate_l1": lambda mdp, mu: imitate_l1(mdp, mu, PHI),
    "distribution_matching": lambda mdp, mu: distribution_matching(mdp, mu),
    "lpal": lambda mdp, mu: lpal(mdp, mu, state_features(mdp, sign=-1)),
    "safe_imitation_lp": lambda mdp, mu: safe_imitation_lp(mdp, mu, PHI, [4], delta=0.5),
}


@pytest.mark.parametrize("seed", range(4))
def test_flow_scale_of_an_exact_occupancy_is_one(seed):
    rng = np.random.default_rng(seed)
    for mdp in (random_mdp(rng, 12, 3, gamma=0.9), random_mdp(rng, 12, 3, gamma=1.0, n_terminal=2)):
        mu = occupancy(mdp, random_policy(rng, 12, 3))
        assert flow_scale(mdp, mu) == pytest.approx(1.0, rel=1e-9)


def test_per_episode_averages_of_few_episodes_are_accepted():
    """Sampling noise of a per-episode average never reaches the error threshold (the chance is
    below e^-9 for one episode); discounted averages are at most 1 exactly."""
    for seed in range(10):
        for mdp in (SSP, DISC):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a single episode may warn (high or low scale)
                mu = demo_occupancy(mdp, 1, seed)
            f = flow_scale(mdp, mu)
            assert 0 < f < 10 and (mdp.is_episodic or f <= 1.0)
    assert flow_scale(SSP, MU_SSP) == pytest.approx(1.0, abs=0.5)


@pytest.mark.parametrize("name", TARGET_TAKERS)
@pytest.mark.parametrize("factor", [20, 1e9])
def test_summed_counts_are_refused_with_the_factor(name, factor):
    with pytest.raises(ModelError, match=r"mu_hat carries .* expected terminations .* summed over about"):
        TARGET_TAKERS[name](SSP, MU_SSP * factor)


@pytest.mark.parametrize("name", ["imitate_l1", "distribution_matching", "lpal"])
def test_discounted_target_scaled_up_is_refused(name):
    with pytest.raises(ModelError, match=r"carries 20 total mass .* divide by 20"):
        TARGET_TAKERS[name](DISC, MU_DISC * 20 / MU_DISC.sum())
    with pytest.raises(ModelError, match=r"the \(1 - gamma\) factor seems missing"):
        TARGET_TAKERS[name](DISC, MU_DISC / MU_DISC.sum() / (1 - DISC.gamma))


def test_targets_scaled_down_or_normalised_warn():
    with pytest.warns(UserWarning, match="normalised to sum 1"):
        distribution_matching(SSP, MU_SSP / MU_SSP.sum())
    with pytest.warns(UserWarning, match="scaled down"):
        distribution_matching(DISC, MU_DISC * 1e-3)
    with pytest.warns(UserWarning, match="mu_hat is zero"):
        distribution_matching(SSP, np.zeros_like(MU_SSP))


def test_a_false_infeasible_verdict_is_reported_as_the_numerical_failure_it_is(monkeypatch):
    def liar(lp, *, tol, **_):
        return BackendAnswer(Status.INFEASIBLE, "PrimalInfeasible", None, None, None, 1)

    monkeypatch.setitem(BACKENDS, "liar", (liar, lambda: True, ""))
    for name, run in (("imitate_l1", lambda: imitate_l1(SSP, MU_SSP, PHI, backend="liar", tie_break="none")),
                      ("distribution_matching", lambda: distribution_matching(SSP, MU_SSP, backend="liar")),
                      ("lpal", lambda: lpal(SSP, MU_SSP, state_features(SSP, sign=-1), backend="liar")),
                      ("safe_imitation_lp",
                       lambda: safe_imitation_lp(SSP, MU_SSP, PHI, [4], delta=0.5, backend="liar"))):
        with pytest.raises(SolverError, match="reported the LP infeasible .* which is false: a proper policy") as e:
            run()
        assert not isinstance(e.value, InfeasibleError), name
        assert "flow polytope is empty" not in str(e.value)


def test_an_empty_flow_polytope_is_proved_on_the_graph_and_named():
    """d0 puts mass on state 1, which falls into the trap 2 with probability 1/2 under every action."""
    P = np.zeros((4, 2, 4))
    P[0, :, 3] = 1.0
    P[1, :, 3] = P[1, :, 2] = 0.5
    P[2, :, 2] = 1.0
    P[3, :, 3] = 1.0
    R = -np.ones((4, 2))
    R[3] = 0.0
    mdp = MDP.from_dense(P, R, np.array([0.5, 0.5, 0.0, 0.0]), 1.0, np.array([False, False, False, True]))
    mu = np.zeros((4, 2))
    mu[0, 0] = 0.5
    mu[1, 0] = 0.5
    with pytest.raises(InfeasibleError, match=r"flow polytope is empty \(proved on the graph\): from state\(s\) 1,"):
        distribution_matching(mdp, mu, backend="clarabel")


@pytest.mark.parametrize("kw, match", [
    (dict(tol=0.0), "tol must be a finite number > 0"),
    (dict(tol=float("nan")), "tol must be a finite number > 0"),
    (dict(face_tol=-1.0), "face_tol must be a finite number >= 0"),
    (dict(tie_tol=float("inf")), "tie_tol must be a finite number > 0"),
    (dict(tie_tol="1e-4"), None),  # a numeric string is a number
])
@pytest.mark.parametrize("name", ["imitate_l1", "distribution_matching", "lpal"])
def test_imitation_tolerances_are_validated(name, kw, match):
    fn = {"imitate_l1": lambda **k: imitate_l1(SSP, MU_SSP, PHI, **k),
          "distribution_matching": lambda **k: distribution_matching(SSP, MU_SSP, **k),
          "lpal": lambda **k: lpal(SSP, MU_SSP, state_features(SSP, sign=-1), **k)}[name]
    if match is None:
        assert fn(**kw).certificate.gap <= 1e-4
        return
    with pytest.raises(ModelError, match=match):
        fn(**kw)
