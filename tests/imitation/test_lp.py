"""The imitation LPs: imitate_l1, distribution_matching and LPAL (optima, tie-break, certificates, errors)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from safeopt.envs import GridWorld
from safeopt.errors import InfeasibleError, ModelError
from safeopt.imitation import (
    distribution_matching,
    empirical_occupancy,
    identity_features,
    imitate_l1,
    lpal,
    random_features,
    sample_trajectories,
    state_features,
)
from safeopt.mdp import MDP, expected_episode_length, is_proper, occupancy, value_iteration
from safeopt.testing import random_mdp, random_policy
from tests.support.problems import infeasible_lp, negative_ssp, trap_transitions


def _problem(seed, *, episodic, S=15, A=3, n=40):
    rng = np.random.default_rng(seed)
    if episodic:
        mdp = negative_ssp(rng, S, A)
    else:
        mdp = random_mdp(rng, S, A, gamma=0.9)
    expert = random_policy(rng, S, A)
    demos = sample_trajectories(mdp, expert, n, rng=rng, max_steps=None if episodic else 200)
    return mdp, expert, empirical_occupancy(mdp, demos), rng


@pytest.fixture(scope="module")
def degenerate_gridworld():
    """10x10 gridworld, optimal expert, 16 random features: the l1 optimum is 0 with a large face."""
    rng = np.random.default_rng(5)
    grid = GridWorld(10, 10)
    mdp = grid.to_mdp(grid.random_reward(rng))
    expert = value_iteration(mdp).policy
    mu_hat = empirical_occupancy(mdp, sample_trajectories(mdp, expert, 50, rng=rng))
    return mdp, expert, mu_hat, random_features(rng, mdp, 16)


@pytest.mark.parametrize("episodic", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_distribution_matching_equals_l1_with_identity_features(seed, episodic):
    mdp, _, mu_hat, _ = _problem(seed, episodic=episodic)
    dm = distribution_matching(mdp, mu_hat)
    l1 = imitate_l1(mdp, mu_hat, identity_features(mdp))
    assert dm.l1_optimum == pytest.approx(l1.l1_optimum, rel=1e-6, abs=1e-9)
    assert dm.objective == pytest.approx(np.abs(dm.mu - mu_hat).sum(), rel=1e-12)
    assert dm.objective <= dm.l1_optimum + 1e-5 * (1 + mu_hat.sum())
    for res in (dm, l1):
        assert all(c.gap <= c.tol for c in res.certificates)
        assert all(c.primal_residual <= c.tol for c in res.certificates)
        assert res.extraction_error <= 1e-6 * (1 + mu_hat.sum())


@pytest.mark.parametrize("backend", ["clarabel", "highs", "highs-ds"])
def test_backends_agree_on_the_l1_optimum(backend):
    mdp, _, mu_hat, rng = _problem(7, episodic=True)
    phi = random_features(rng, mdp, 4)
    ref = imitate_l1(mdp, mu_hat, phi, backend="clarabel")
    res = imitate_l1(mdp, mu_hat, phi, backend=backend)
    assert res.l1_optimum == pytest.approx(ref.l1_optimum, rel=1e-6, abs=1e-8)
    assert res.certificate.backend == backend


def test_degenerate_face_two_backends_same_policy_value(degenerate_gridworld):
    """(c) of the issue: on an instance whose l1 optimum is 0 with a large optimal face, the shortest
    tie-break gives policies of the same true value from an interior-point and a simplex-type backend."""
    mdp, _, mu_hat, phi = degenerate_gridworld
    results = {b: imitate_l1(mdp, mu_hat, phi, backend=b, tie_break="shortest") for b in ("clarabel", "highs")}
    values = {b: r.value(mdp) for b, r in results.items()}
    for r in results.values():
        assert r.l1_optimum == pytest.approx(0.0, abs=1e-7)
        assert r.tie_break == "shortest"
        assert is_proper(mdp, r.policy)
        # (b): the reported episode length is the extracted policy's, from d0
        assert r.episode_length == pytest.approx(mdp.d0 @ expected_episode_length(mdp, r.policy), rel=1e-8)
        assert r.tie_break_objective == pytest.approx(r.episode_length, rel=1e-5)
    assert values["clarabel"] == pytest.approx(values["highs"], rel=1e-5)
    assert results["clarabel"].episode_length == pytest.approx(results["highs"].episode_length, rel=1e-5)


def _least_episode_length(mdp) -> float:
    """min over policies of the expected episode length from d0, by policy iteration on unit costs."""
    from safeopt.mdp import policy_iteration

    R = np.full((mdp.n_states, mdp.n_actions), -1.0)
    R[np.setdiff1d(np.arange(mdp.n_states), mdp.transient)] = 0.0
    return float(-(mdp.d0 @ policy_iteration(mdp.with_rewards(R)).V))


def test_shortest_face_first_is_certified_and_agrees_with_the_two_stage_tie_break():
    """On a 30 x 30 gridworld with 4 features the l1 optimum (0) is reached on the least-length face:
    one restricted LP, certified as an optimum of the full l1 LP, replaces the face LP."""
    rng = np.random.default_rng(5)
    grid = GridWorld(30, 30)
    mdp = grid.to_mdp(grid.random_reward(rng))
    mu_hat = empirical_occupancy(mdp, sample_trajectories(mdp, value_iteration(mdp).policy, 50, rng=rng))
    phi = random_features(rng, mdp, 4)
    fast = imitate_l1(mdp, mu_hat, phi)
    assert fast.certificates[0].backend.endswith("(shortest face first)")
    assert fast.l1_optimum == pytest.approx(0.0, abs=1e-7)
    assert all(c.gap <= c.tol and c.primal_residual <= c.tol for c in fast.certificates)
    least = _least_episode_length(mdp)
    # to the interior-point accuracy (the extracted policy's exact length, and the LP's sum(mu))
    assert fast.episode_length == pytest.approx(least, rel=1e-5)
    assert fast.tie_break_objective == pytest.approx(least, rel=1e-5)
    slow = imitate_l1(mdp, mu_hat, phi, two_stage=True)
    assert slow.certificates[0].backend == "ipm" and len(slow.certificates) == 2
    assert slow.l1_optimum == pytest.approx(fast.l1_optimum, abs=1e-7)
    assert slow.tie_break_objective == pytest.approx(fast.tie_break_objective, rel=1e-4)


def test_shortest_face_first_falls_back_when_that_face_cannot_match_the_features(degenerate_gridworld, monkeypatch):
    import safeopt.imitation.l1 as l1_module

    mdp, _, mu_hat, phi = degenerate_gridworld
    outcomes = []
    original = l1_module._shortest_face_first

    def spy(*args, **kwargs):
        outcomes.append(original(*args, **kwargs))
        return outcomes[-1]

    monkeypatch.setattr(l1_module, "_shortest_face_first", spy)
    res = imitate_l1(mdp, mu_hat, phi)
    assert len(outcomes) == 1 and outcomes[0][0] is None  # the least-length face misses the features: two stages
    assert res.certificates[0].backend == "clarabel"  # "auto" on a 10 x 10 grid: below AUTO_IPM_MIN_VARIABLES
    assert res.episode_length > _least_episode_length(mdp) * (1 + 1e-3)


def test_shortest_tie_break_never_lengthens_episodes(degenerate_gridworld):
    mdp, _, mu_hat, phi = degenerate_gridworld
    none = imitate_l1(mdp, mu_hat, phi, tie_break="none")
    short = imitate_l1(mdp, mu_hat, phi, tie_break="shortest")
    assert short.episode_length <= none.episode_length + 1e-6
    assert len(none.certificates) == 1 and len(short.certificates) == 2


def test_closest_tie_break_discounted_backends_agree():
    mdp, _, mu_hat, rng = _problem(3, episodic=False, S=20)
    phi = random_features(rng, mdp, 3)
    a = imitate_l1(mdp, mu_hat, phi, backend="clarabel")
    b = imitate_l1(mdp, mu_hat, phi, backend="highs")
    assert a.tie_break == "closest"
    assert a.tie_break_objective == pytest.approx(np.abs(a.mu - mu_hat).sum(), rel=1e-4, abs=1e-7)
    assert a.tie_break_objective == pytest.approx(b.tie_break_objective, rel=1e-5, abs=1e-8)
    assert a.value(mdp) == pytest.approx(b.value(mdp), rel=1e-4, abs=1e-7)


def test_lpal_tie_breaks_and_backends():
    grid = GridWorld()
    rng = np.random.default_rng(4)
    mdp = grid.to_mdp(grid.random_reward(rng))
    demos = sample_trajectories(mdp, value_iteration(mdp).policy, 100, rng=rng)
    phi = state_features(mdp, sign=-1)
    res = {b: lpal(mdp, demos, phi, backend=b) for b in ("clarabel", "highs")}
    assert res["clarabel"].beta == pytest.approx(res["highs"].beta, abs=1e-7)
    # the shortest tie-break fixes the episode length; LPAL's max-min face may still hold several
    # policies of that length, so values agree only approximately (documented in lpal's docstring)
    assert res["clarabel"].episode_length == pytest.approx(res["highs"].episode_length, rel=1e-5)
    assert res["clarabel"].value(mdp) == pytest.approx(res["highs"].value(mdp), rel=1e-2)
    assert res["clarabel"].bound == res["clarabel"].beta
    discounted = grid.to_mdp(grid.random_reward(rng), gamma=0.95)
    demos_d = sample_trajectories(discounted, value_iteration(discounted).policy, 50, rng=rng, max_steps=400)
    closest = lpal(discounted, demos_d, state_features(discounted, sign=-1))
    assert closest.tie_break == "closest"
    assert np.all(closest.margins >= closest.beta - 1e-7)


def test_episode_length_and_mu_are_consistent():
    mdp, _, mu_hat, _ = _problem(9, episodic=True)
    res = distribution_matching(mdp, mu_hat)
    assert res.episode_length == pytest.approx(occupancy(mdp, res.policy).sum(), rel=1e-8)
    assert res.mu.shape == (mdp.n_states, mdp.n_actions)
    assert not res.mu.flags.writeable
    assert res.adversary.shape == (mdp.n_states * mdp.n_actions,)


# ------------------------------------------------------------------------------------------ bad input
def _small():
    mdp, _, mu_hat, rng = _problem(0, episodic=True, S=6, A=2, n=10)
    return mdp, mu_hat, random_features(rng, mdp, 2)


def test_mu_hat_wrong_shape():
    mdp, mu_hat, phi = _small()
    with pytest.raises(ModelError, match=r"mu_hat must have shape \(S, A\) = \(6, 2\).*reshape"):
        imitate_l1(mdp, mu_hat.ravel(), phi)
    with pytest.raises(ModelError, match=r"mu_hat must have shape"):
        distribution_matching(mdp, mu_hat[:3])


def test_mu_hat_negative_or_nan():
    mdp, mu_hat, phi = _small()
    bad = mu_hat.copy()
    bad[1, 0] = -0.5
    with pytest.raises(ModelError, match=r"mu_hat\[1, 0\] = -0.5 is negative"):
        imitate_l1(mdp, bad, phi)
    bad[1, 0] = np.nan
    with pytest.raises(ModelError, match="is not finite"):
        distribution_matching(mdp, bad)


def test_mu_hat_mass_on_terminal_state():
    mdp, mu_hat, phi = _small()
    bad = mu_hat.copy()
    bad[mdp.terminal.nonzero()[0][0], 0] = 1.0
    with pytest.raises(ModelError, match="puts mass on terminal state"):
        imitate_l1(mdp, bad, phi)


def test_features_with_nan_or_wrong_shape():
    mdp, mu_hat, phi = _small()
    dense = phi.toarray()
    dense[3, 1] = np.nan
    with pytest.raises(ModelError, match=r"phi has a non-finite entry at \(s=1, a=1\), feature 1"):
        imitate_l1(mdp, mu_hat, dense)
    with pytest.raises(ModelError, match=r"phi has a non-finite entry"):
        lpal(mdp, mu_hat, sp.csr_matrix(dense))
    with pytest.raises(ModelError, match=r"phi must have S\*A = 12 rows"):
        imitate_l1(mdp, mu_hat, np.ones((5, 2)))
    with pytest.raises(ModelError, match=r"must start with \(6, 2\)"):
        imitate_l1(mdp, mu_hat, np.ones((6, 3, 2)))
    with pytest.raises(ModelError, match="no features"):
        imitate_l1(mdp, mu_hat, np.ones((12, 0)))


def test_tie_break_options_are_checked():
    mdp, mu_hat, phi = _small()
    with pytest.raises(ModelError, match="tie_break must be one of"):
        imitate_l1(mdp, mu_hat, phi, tie_break="fastest")
    disc, _, mu_d, rng = _problem(1, episodic=False, S=6, A=2)
    with pytest.raises(ModelError, match="constant .* in a discounted MDP"):
        distribution_matching(disc, mu_d, tie_break="shortest")


def test_infeasible_flow_polytope():
    P = trap_transitions()
    mdp = MDP.from_dense(P, np.full((3, 2), -1.0) * [[1], [1], [0]], [0.5, 0.5, 0.0], 1.0, [False, False, True])
    mu_hat = np.zeros((3, 2))
    mu_hat[0, 1] = 1.0
    with pytest.raises(InfeasibleError, match="flow polytope is empty"):
        distribution_matching(mdp, mu_hat)
    with pytest.raises(InfeasibleError, match="flow polytope is empty"):
        imitate_l1(mdp, mu_hat, identity_features(mdp))


def test_lpal_unbounded_with_reward_features_and_an_improper_policy():
    P = trap_transitions()
    P[1, 1, 1], P[1, 1, 2] = 0.0, 1.0  # s1: action 0 loops forever, action 1 terminates
    mdp = MDP.from_dense(P, np.full((3, 2), -1.0) * [[1], [1], [0]], [1.0, 0.0, 0.0], 1.0, [False, False, True])
    mu_hat = np.zeros((3, 2))
    mu_hat[0, 1] = 1.0
    visits_s1 = state_features(mdp)[:, [1]]  # reward for each visit to s1, where a policy can loop forever
    with pytest.raises(InfeasibleError, match="unbounded.*cost features"):
        lpal(mdp, mu_hat, visits_s1)
    res = lpal(mdp, mu_hat, state_features(mdp, sign=-1))  # costs: bounded, and the loop is avoided
    assert is_proper(mdp, res.policy) or res.mu[1].sum() == pytest.approx(0.0, abs=1e-9)


# ------------------------------------------------------------------------------------------ the IPM backend
@pytest.mark.parametrize("episodic", [True, False])
def test_ipm_backend_matches_clarabel(episodic):
    mdp, _, mu_hat, rng = _problem(11, episodic=episodic, S=25)
    phi = random_features(rng, mdp, 5)
    for fn in (lambda b: distribution_matching(mdp, mu_hat, backend=b),
               lambda b: imitate_l1(mdp, mu_hat, phi, backend=b)):
        a, c = fn("ipm"), fn("clarabel")
        assert a.certificates[0].backend == "ipm"
        assert a.l1_optimum == pytest.approx(c.l1_optimum, rel=1e-6, abs=1e-8)
        assert a.tie_break_objective == pytest.approx(c.tie_break_objective, rel=1e-5, abs=1e-8)
        assert a.certificates[0].gap <= 1e-7 and a.certificates[0].tol == 1e-7
        assert all(cert.gap <= cert.tol <= 1e-4 for cert in a.certificates)


def test_ipm_backend_refuses_what_it_cannot_solve():
    from safeopt.errors import SolverError
    from safeopt.solvers import LinearProgram
    from safeopt.solvers.ipm_backend import solve_standard_lp

    ineq = solve_standard_lp(LinearProgram([-1.0, -1.0], A_ub=[[1.0, 2.0]], b_ub=[2.0], ub=[1.0, np.inf]))
    assert ineq.x == pytest.approx([1.0, 0.5], abs=1e-7) and ineq.y_ub[0] == pytest.approx(0.5, abs=1e-7)
    with pytest.raises(SolverError, match="finite lower bounds"):
        solve_standard_lp(LinearProgram([1.0, 1.0], A_eq=[[1.0, 1.0]], b_eq=[1.0], lb=-np.inf))
    with pytest.raises(SolverError, match="lb < ub"):
        solve_standard_lp(LinearProgram([1.0, 1.0], A_eq=[[1.0, 1.0]], b_eq=[1.0], ub=[1.0, 0.0]))
    with pytest.raises(SolverError, match="ipm"):  # infeasible: x1 + x2 = -1 with x >= 0
        solve_standard_lp(infeasible_lp())
    sol = solve_standard_lp(LinearProgram([1.0, 2.0], A_eq=[[1.0, 1.0]], b_eq=[1.0], ub=[0.5, np.inf]))
    assert sol.x == pytest.approx([0.5, 0.5], abs=1e-8) and sol.duality_gap <= 1e-7


@pytest.mark.parametrize("factor_backend", ["qdldl", "superlu"])
def test_ipm_reaches_the_same_optimum_with_every_factorisation(factor_backend):
    """CHOLMOD is the default; QDLDL and SuperLU (the fallbacks) give the same certified optimum."""
    from safeopt.imitation.occupancy_lp import scaled_flow
    from safeopt.solvers import LinearProgram
    from safeopt.solvers.ipm_backend import solve_standard_lp

    mdp, _, mu_hat, rng = _problem(12, episodic=True, S=20)
    phi = random_features(rng, mdp, 3)
    ref = imitate_l1(mdp, mu_hat, phi, backend="ipm", tie_break="none")
    fl = scaled_flow(mdp)
    lp = LinearProgram(np.ones(fl.n), A_eq=fl.A_eq, b_eq=fl.b_eq)
    a = solve_standard_lp(lp, factor_backend=factor_backend)
    b = solve_standard_lp(lp)
    assert a.objective == pytest.approx(b.objective, rel=1e-8)
    assert a.duality_gap <= 1e-7 and a.primal_residual <= 1e-7
    res = imitate_l1(mdp, mu_hat, phi, backend="ipm", tie_break="none", factor_backend=factor_backend)
    assert res.l1_optimum == pytest.approx(ref.l1_optimum, rel=1e-7, abs=1e-9)


def test_ipm_dense_feature_rows_path():
    """Feature rows with more than 1000 entries are formed as dense blocks of A D A'; same optimum."""
    rng = np.random.default_rng(13)
    grid = GridWorld(15, 15)
    mdp = grid.to_mdp(grid.random_reward(rng))
    mu_hat = empirical_occupancy(mdp, sample_trajectories(mdp, value_iteration(mdp).policy, 20, rng=rng))
    phi = random_features(rng, mdp, 4)
    a = imitate_l1(mdp, mu_hat, phi, backend="ipm", tie_break="none")
    c = imitate_l1(mdp, mu_hat, phi, backend="clarabel", tie_break="none")
    assert a.certificates[0].backend == "ipm"
    assert a.l1_optimum == pytest.approx(c.l1_optimum, rel=1e-6, abs=1e-8)


def test_the_warm_started_face_lp_agrees_with_the_cold_one_and_two_other_backends(monkeypatch):
    """The two-stage ``"shortest"`` tie-break on the ipm: its face LP warm-started from the first LP's point
    and the least-length values (reason ``... (warm start)``), certified, and the same answer as without
    the warm start and as Clarabel and HiGHS (20 x 20 gridworld, 16 features, l1 optimum 0)."""
    import safeopt.imitation.l1 as l1_module

    rng = np.random.default_rng(5)
    grid = GridWorld(20, 20)
    mdp = grid.to_mdp(grid.random_reward(rng))
    mu_hat = empirical_occupancy(mdp, sample_trajectories(mdp, value_iteration(mdp).policy, 50, rng=rng))
    phi = random_features(rng, mdp, 16)
    warm = imitate_l1(mdp, mu_hat, phi, two_stage=True, backend="ipm")
    assert [c.reason for c in warm.certificates] == ["optimal", "optimal (warm start)"]
    assert all(c.accepted() for c in warm.certificates)
    assert warm.certificates[1].primal_residual <= 1e-12  # polished onto the constraints
    others = [imitate_l1(mdp, mu_hat, phi, two_stage=True, backend=b) for b in ("clarabel", "highs")]
    monkeypatch.setattr(l1_module, "_face_start", lambda *args, **kwargs: None)
    cold = imitate_l1(mdp, mu_hat, phi, two_stage=True, backend="ipm")
    assert cold.certificates[1].reason == "optimal"
    for ref in (cold, *others):
        assert warm.l1_optimum == pytest.approx(ref.l1_optimum, abs=1e-9)
        assert warm.tie_break_objective == pytest.approx(ref.tie_break_objective, rel=1e-5)
        assert warm.episode_length == pytest.approx(ref.episode_length, rel=1e-5)
        assert warm.value(mdp) == pytest.approx(ref.value(mdp), rel=1e-3)
    # the occupancy itself: the tie-break's optimum is nearly unique here (Clarabel and HiGHS: 3e-9 apart)
    assert np.abs(warm.mu - others[0].mu).sum() <= 1e-3 * others[0].mu.sum()


def test_the_face_start_is_built_only_for_the_ipm_and_reuses_the_least_length_solution(degenerate_gridworld,
                                                                                        monkeypatch):
    """No guess is computed for a backend that cannot use it; the failed shortest-face-first attempt's
    least-length solution is the guess (no second policy iteration); and the guess is dual feasible for the
    face LP (its reduced costs are the least-length LP's)."""
    import safeopt.imitation.l1 as l1_module
    import safeopt.mdp.planning as planning

    mdp, _, mu_hat, phi = degenerate_gridworld
    seen = []
    original = l1_module._face_start
    monkeypatch.setattr(l1_module, "_face_start", lambda *a, **k: seen.append(original(*a, **k)) or seen[-1])
    imitate_l1(mdp, mu_hat, phi, backend="clarabel", two_stage=True)
    assert seen == [None]
    calls = []
    real = planning.solved_policy_iteration
    monkeypatch.setattr(planning, "solved_policy_iteration", lambda *a, **k: calls.append(1) or real(*a, **k))
    res = imitate_l1(mdp, mu_hat, phi, backend="ipm")  # shortest face first fails here (previous tests)
    x, y = seen[-1]
    assert res.certificates[1].reason.endswith("(warm start)") and res.certificates[0].accepted()
    assert calls == []  # the ipm solved the least-length LP in the attempt; its duals were reused
    fl = l1_module.scaled_flow(mdp)
    reduced = 1.0 + fl.A_eq.T @ y[: fl.A_eq.shape[0]]
    assert reduced.min() >= -1e-7 and x.shape == (fl.n + 2 * phi.shape[-1],)
    imitate_l1(mdp, mu_hat, phi, backend="ipm", two_stage=True)  # no attempt: policy iteration gives the guess
    assert len(calls) == 1 and seen[-1] is not None
