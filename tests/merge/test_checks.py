"""Custom policies and safety filters: the protocol is checked at the simulator boundary."""

import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.checks import check_filter_output, check_policy_actions, validate_filter, validate_policy
from safeopt.merge.data import Merge
from safeopt.merge.scene import FilterOutput, passthrough_output
from safeopt.merge.sim import simulate
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import episode_world


def straight_merge(mid: str, T: int = 40) -> Merge:
    """A recorded merge without neighbours: the human drifts left from 66 to 57.2 ft at 40 ft/s."""
    t = np.arange(T)
    y = 600.0 + 4.0 * t
    none = np.zeros(T, bool)
    full = np.full
    return Merge(
        merge_id=mid, source="syn.csv", vehicle_id=int(mid.split(":")[1]), frame=t + 100,
        x=np.linspace(66.0, 57.2, T), y=y, vel=full(T, 40.0), acc=np.zeros(T), lane=np.where(y < 640, 7, 6),
        length=15.0, width=6.0, v_class=2, front_x=full(T, 55.0), front_rear_y=full(T, 1383.0),
        front_vel=full(T, 40.0), front_length=full(T, 15.0), front_width=full(T, 6.0), front_present=none,
        back_x=full(T, 55.0), back_y=full(T, 200.0), back_vel=full(T, 40.0), back_length=full(T, 15.0),
        back_width=full(T, 6.0), back_present=none, front_acc=np.zeros(T), back_acc=np.zeros(T),
        leader_id=np.zeros(T, int), leader_y=y, leader_present=none,
    )


MERGES = [straight_merge("syn:1"), straight_merge("syn:2")]
WORLD = episode_world(build_tracks(MERGES), MERGES)


def good_policy(f):
    return np.tile([-0.5, 4.0], (f.shape[0], 1))


class Filter:
    """A filter that keeps every action; ``output`` replaces what it returns."""

    name = "test"

    def __init__(self, output=None):
        self.output = output

    def reset(self, n):
        self.n = n

    def __call__(self, scene, a_bc):
        return passthrough_output(a_bc) if self.output is None else self.output(a_bc)


class NoReset:
    name = "no-reset"

    def __call__(self, scene, a_bc):
        return passthrough_output(a_bc)


class NoName(Filter):
    name = None


BAD_POLICIES = {
    "None": (None, "must be a callable features .* got None"),
    "not callable": (np.zeros((2, 2)), "must be a callable .* got a ndarray"),
    "n-1 rows": (lambda f: np.zeros((f.shape[0] - 1, 2)), r"\(n = 2\); got shape \(1, 2\)"),
    "2n rows": (lambda f: np.zeros((2 * f.shape[0], 2)), r"\(n = 2\); got shape \(4, 2\)"),
    "three columns": (lambda f: np.zeros((f.shape[0], 3)), r"finite \(n, 2\) displacements.* shape \(2, 3\)"),
    "returns None": (lambda f: None, r"got shape \(\) from None"),
    "text": (lambda f: [["a", "b"]] * f.shape[0], "must return a numeric"),
    "NaN": (lambda f: np.where(np.arange(f.shape[0])[:, None] == 1, np.nan, 1.0) * np.ones((1, 2)),
            "non-finite displacement .* merge row 1"),
    "inf": (lambda f: np.full((f.shape[0], 2), np.inf), r"non-finite displacement \[inf, inf\] .* row 0"),
}


@pytest.mark.parametrize("case", list(BAD_POLICIES))
def test_a_policy_that_breaks_the_protocol_is_named(case):
    policy, match = BAD_POLICIES[case]
    with pytest.raises(ModelError, match=match):
        simulate(WORLD, policy)


BAD_FILTERS = {
    "bare array": (Filter(lambda a: a.copy()), "must return a FilterOutput, got a ndarray"),
    "2n actions": (Filter(lambda a: passthrough_output(np.vstack([a, a]))), "returned 4 actions for 2 merges"),
    "n-1 actions": (Filter(lambda a: passthrough_output(a[:-1])), "returned 1 actions for 2 merges"),
    "None output": (Filter(lambda a: None), "must return a FilterOutput, got None"),
    "no reset": (NoReset(), r"\(NoReset\) has no reset\(n\) method"),
    "no name": (NoName(), r"\(NoName\) has no `name` string"),
    "not callable": ("rule", "the safety filter is a str, which cannot be called"),
}


@pytest.mark.parametrize("case", list(BAD_FILTERS))
def test_a_filter_that_breaks_the_protocol_is_named(case):
    flt, match = BAD_FILTERS[case]
    with pytest.raises(ModelError, match=match):
        simulate(WORLD, good_policy, safety_filter=flt)


def test_a_conforming_policy_and_filter_run_and_lists_are_accepted():
    ro = simulate(WORLD, lambda f: [[-0.5, 4.0]] * f.shape[0], safety_filter=Filter())
    assert list(ro.outcome) == ["merged", "merged"] and not ro.modified.any()


def test_the_checks_on_their_own():
    validate_policy(good_policy)
    validate_filter(Filter())
    a = check_policy_actions([[1, 2], [3, 4]], 2)
    assert a.dtype == float and a.shape == (2, 2)
    out = passthrough_output(a)
    assert check_filter_output(out, 2) is out
    with pytest.raises(ModelError, match="returned 2 actions for 3 merges"):
        check_filter_output(out, 3)
    with pytest.raises(ModelError, match=r"\(n = 3\); got shape \(2, 2\)"):
        check_policy_actions(a, 3)
    with pytest.raises(ModelError, match="must be finite"):  # FilterOutput checks its own fields
        FilterOutput(action=np.full((1, 2), np.nan), modified=[False], status=[0], correction=[0.0])
