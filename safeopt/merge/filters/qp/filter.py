"""The QP safety filter: the smallest W-weighted change to the BC action that keeps the distances.

For each of the n merges of a step (docs/qp_filter.md derives every row)::

    minimise    (a - a_bc)^T W (a - a_bc)                 a = (a_x, a_y), ft/frame
    subject to  G a <= h                                  the rows of :mod:`.constraints`

The exact solver of :mod:`safeopt.solvers.qp2` solves all n at once and certifies each answer; an
action is applied only if its certificate passes at ``ACCEPT_TOL`` (1e-9, scaled). Otherwise, in this
order: (1) the soft QP of :mod:`.soft` (one slack per distance row, the hard rows kept), certified
from its own KKT conditions; (2) the emergency action (a_x = 0: abort the lateral move; a_y braked by
``emergency_brake`` within the bounds). The bounds lie within the vehicle limits
(``QPFilterConfig.limits``), so every action, the fallbacks' included, is admissible: the soft QP's is
the admissible action closest to meeting the distance rows, the emergency action brakes fully.
Where a merge stalls, the same QP is solved around the reference of :mod:`.seek` instead of a_bc;
the applied action is then the certified optimum of the QP around that reference
(``info["reference"]``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from safeopt.merge.filters.base import Decision, FilterBase
from safeopt.merge.filters.qp.config import QPFilterConfig
from safeopt.merge.filters.qp.constraints import QPConstraints, build_constraints
from safeopt.merge.filters.qp.plan import MergePlan, plan_reference
from safeopt.merge.filters.qp.seek import SEEK_TARGETS, _ttc_ok, gap_seek_reference, lateral_hold
from safeopt.merge.filters.qp.soft import SoftQPResult, soft_qp
from safeopt.merge.scene import STATUS_CORRECTED, STATUS_FALLBACK, STATUS_PASSED, Scene
from safeopt.solvers.qp2 import solve_qp2_batch
from safeopt.solvers.status import Status

__all__ = [
    "QPSafetyFilter",
    "SoftQPResult",
    "QPStep",
    "qp_filter_factory",
    "qp_assist_filter_factory",
    "qp_merge_filter_factory",
    "ASSIST_HOLD",
    "MERGE_PLAN",
    "MODE_PASSED",
    "MODE_CORRECTED",
    "MODE_SOFT",
    "MODE_EMERGENCY",
]

#: ``info["mode"]`` codes: kept, corrected by the exact QP, soft-QP fallback, emergency fallback.
MODE_PASSED, MODE_CORRECTED, MODE_SOFT, MODE_EMERGENCY = 0, 1, 2, 3
#: Frames of the merge assist's lateral hold (``safeopt merge --filters qp-assist``).
ASSIST_HOLD = 40
_HOLD = SEEK_TARGETS.index("lateral_hold")


@dataclass(frozen=True)
class QPStep:
    """The QP of n merges around one reference, solved, with its fallbacks applied.

    ``cons`` the rows; ``action`` (n, 2); ``mode`` (n,) int; the certificate ``max_violation``,
    ``stationarity``, ``complementarity`` (n,) (of the soft QP where it was needed); ``multipliers`` and
    ``active`` (n, m); ``slack`` (n, q); ``infeasibility`` (n,) the hard QP's smallest uniform relaxation.
    """

    cons: QPConstraints
    action: np.ndarray
    mode: np.ndarray
    max_violation: np.ndarray
    stationarity: np.ndarray
    complementarity: np.ndarray
    multipliers: np.ndarray
    active: np.ndarray
    slack: np.ndarray
    infeasibility: np.ndarray

    def take_over(self, other: QPStep, k: np.ndarray, use: np.ndarray) -> None:
        """Write ``other``'s results at its positions ``use`` into this step's merges ``k`` (in place; the
        constraints reported are those of the QP that produced the action)."""
        for f in ("action", "max_violation", "stationarity", "complementarity", "multipliers", "slack", "active",
                  "infeasibility"):
            getattr(self, f)[k] = getattr(other, f)[use]
        cons = other.cons.take(np.flatnonzero(use))
        for f in QPConstraints.__dataclass_fields__:
            getattr(self.cons, f)[k] = getattr(cons, f)


def _emergency(cons: QPConstraints, ref_y: np.ndarray, brake: float) -> np.ndarray:
    """(k, 2) abort the lateral move (a_x = 0) and brake by ``brake`` below ``ref_y``, within the bounds."""
    ax = np.clip(0.0, cons.lo[:, 0], cons.hi[:, 0])
    ay = np.clip(ref_y - brake, cons.lo[:, 1], cons.hi[:, 1])
    return np.stack([ax, ay], axis=1)


class QPSafetyFilter(FilterBase):
    """The one-step QP safety filter, a :class:`~safeopt.merge.filters.base.FilterBase`.

    ``filter(scene, a_bc)`` returns a :class:`~safeopt.merge.scene.FilterOutput` whose ``info`` holds,
    per merge: ``mode`` (:data:`MODE_PASSED`, :data:`MODE_CORRECTED`, :data:`MODE_SOFT`,
    :data:`MODE_EMERGENCY`), ``multipliers`` and ``active`` (n, m) of the rows
    :func:`~safeopt.merge.filters.qp.constraints.row_names` (m = 5 + scene.k, q = m - 5 distance rows),
    ``max_violation``, ``stationarity``, ``complementarity`` (n,) (the certificate: of the exact QP,
    or of the soft QP where it was needed; the soft QP's multipliers replace the QP's there),
    ``slack`` (n, q) of the distance rows (soft QP),
    ``side`` (n, q), ``margins_bc`` / ``margins`` (n, q) next separations with a_bc / with the action,
    ``required`` (n, q), ``infeasibility`` (n,) (the hard QP's smallest uniform relaxation),
    ``reference`` (n, 2) the reference the QP was solved around (a_bc, the gap-seeking reference of
    :func:`~safeopt.merge.filters.qp.seek.gap_seek_reference` where the merge stalled, or the lateral hold
    ``(-seek_lateral, a_bc_y)`` within ``seek_hold`` frames after a stall; the certificate is that QP's),
    ``seek_target`` (n,) (:data:`SEEK_TARGETS` index, 0 none, "lateral_hold" for the hold) and
    ``seek_shift`` (n,) ft, ``lateral`` (n, q) the distance rows given their lateral face because two
    longitudinal faces squeezed the ego (:func:`~safeopt.merge.filters.qp.constraints.build_constraints`), and
    ``solve_time`` (n,) the wall time of the call divided over its n merges, s.
    ``statistics().counts`` (and :attr:`counts`) count the steps of every mode, the modified references
    (``seek``, hold steps included) and the hold steps (``hold``). The filter remembers, per merge, the
    frame of its last stall (for the hold; forgotten at :meth:`reset` and at frame 0); ``lateral`` counts the
    merge-steps with such a row.
    """

    name = "BC + QP filter"
    MODES = ("passed", "corrected", "soft", "emergency")
    MODE_STATUS = (STATUS_PASSED, STATUS_CORRECTED, STATUS_FALLBACK, STATUS_FALLBACK)
    EXTRA_COUNTS = ("seek", "hold", "plan", "lateral")

    def __init__(self, config: QPFilterConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else QPFilterConfig()
        self.W = np.diag(np.asarray(self.config.weight, float))
        self._prev: np.ndarray | None = None
        self._prev2: np.ndarray | None = None
        self._last_stall: np.ndarray | None = None

    def reset_memory(self, n: int) -> None:
        """Forget the previous actions (rate limits, the reference's jerk limit) and the last stalls."""
        self._prev = np.full((n, 2), np.nan)
        self._prev2 = np.full((n, 2), np.nan)
        self._last_stall = np.full(n, -np.inf)

    def select_memory(self, keep: np.ndarray) -> None:
        """Keep the previous actions and last stalls of the merges ``keep``."""
        for name in ("_prev", "_prev2", "_last_stall"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, value[keep])

    def remember(self, action: np.ndarray) -> None:
        """Take ``action`` (n, 2) as the action applied at this step, where another filter decided it (keeps
        the rate-limit memory in step)."""
        self._prev = np.array(action, dtype=float)

    def solve(self, scene: Scene, a0: np.ndarray, prev: np.ndarray | None) -> QPStep:
        """Build and solve the QP around the reference ``a0`` (n, 2), with the fallbacks of section 8."""
        n = scene.n
        cons = build_constraints(scene, a0, self.config, prev)
        sol = solve_qp2_batch(a0, cons.G, cons.h, W=self.W)
        ok = sol.accepted()
        action = np.where(ok[:, None], sol.a, a0)
        mode = np.where(ok, np.where(np.all(sol.a == a0, axis=1), MODE_PASSED, MODE_CORRECTED), MODE_SOFT)
        mv, st, co = sol.primal_residual.copy(), sol.dual_residual.copy(), sol.gap.copy()
        lam = np.where(ok[:, None], sol.multipliers, 0.0)
        slack = np.zeros((n, cons.n_distance_rows))
        bad = np.flatnonzero(~ok)
        if bad.size:
            soft = soft_qp(a0[bad], cons.G[bad], cons.h[bad], self.W, self.config.soft_penalty,
                           n_soft=cons.n_distance_rows)
            good, e = bad[soft.accepted], bad[~soft.accepted]
            action[good], slack[good], lam[good] = soft.a[soft.accepted], soft.slack[soft.accepted], \
                soft.multipliers[soft.accepted]
            mv[bad], st[bad], co[bad] = soft.max_violation, soft.stationarity, soft.complementarity
            if e.size:
                ref = scene.ego.vy[e]
                if prev is not None:
                    ref = np.where(np.isfinite(prev[e, 1]), prev[e, 1], ref)
                action[e] = _emergency(cons.take(e), ref, self.config.emergency_brake)
                mode[e] = MODE_EMERGENCY
        return QPStep(cons, action, mode, mv, st, co, lam, sol.active & ok[:, None], slack,
                      np.where(sol.status == Status.OPTIMAL.code, 0.0, sol.infeasibility))

    def _memory(self, scene: Scene):
        """The previous two actions (n, 2) (None when unknown for this batch; NaN rows at frame 0)."""
        n = scene.n
        prev = self._prev if (self._prev is not None and self._prev.shape[0] == n) else None
        prev2 = self._prev2 if (self._prev2 is not None and self._prev2.shape[0] == n) else None
        if prev is not None:
            prev = np.where((scene.frame == 0)[:, None], np.nan, prev)
        return prev, prev2

    def _seek(self, scene: Scene, a_bc: np.ndarray, r: QPStep, prev, prev2, a_policy: np.ndarray | None = None):
        """Solve the stalled (and held) merges around their modified reference and take over the certified
        answers into ``r``; ``a_bc`` (n, 2) is the reference the QP of ``r`` was solved around (the planned
        one where the plan applied), ``a_policy`` the policy's action (default ``a_bc``: a step whose
        action equals it passed); returns ``(reference (n, 2), seek_target (n,), seek_shift (n,))``."""
        n, cfg = scene.n, self.config
        a_policy = a_bc if a_policy is None else a_policy
        reference, seek_target, seek_shift = a_bc.copy(), np.zeros(n, np.int8), np.zeros(n)
        acc_prev = None
        if prev is not None and prev2 is not None:
            acc_prev = np.where(scene.frame >= 2, prev[:, 1] - prev2[:, 1], np.nan)
        last = self._last_stall if (self._last_stall is not None and self._last_stall.shape[0] == n) \
            else np.full(n, -np.inf)
        last = np.where(scene.frame == 0, -np.inf, last)
        a_ref, seek, target, shift = gap_seek_reference(scene, a_bc, r.cons, r.action, cfg, acc_prev)
        self._last_stall = np.where(seek, scene.frame.astype(float), last)
        if cfg.seek_hold > 0 and cfg.seek_lateral > 0.0:
            hold = lateral_hold(scene, a_bc, seek, last, cfg)
            a_ref[hold, 0] = -cfg.seek_lateral
            target = np.where(hold, _HOLD, target)
            seek = seek | hold
        k = self._solve_around(scene, np.flatnonzero(seek), a_ref, r, prev, a_policy)
        reference[k], seek_target[k], seek_shift[k] = a_ref[k], target[k], shift[k]
        return reference, seek_target, seek_shift

    def _solve_around(self, scene: Scene, idx: np.ndarray, a_ref: np.ndarray, r: QPStep, prev,
                      a_policy: np.ndarray) -> np.ndarray:
        """Solve the merges ``idx`` again around the modified reference ``a_ref`` (n, 2) and take the
        certified answers (every mode but the emergency fallback) over into ``r``, PASSED where the action
        equals the policy's ``a_policy`` (n, 2); returns the merges taken over."""
        if idx.size == 0:
            return idx
        r2 = self.solve(scene.take(idx), a_ref[idx], None if prev is None else prev[idx])
        use = r2.mode != MODE_EMERGENCY
        k = idx[use]
        r.take_over(r2, k, use)
        r.mode[k] = np.where(r2.mode[use] == MODE_SOFT, MODE_SOFT,
                             np.where(np.all(r2.action[use] == a_policy[k], axis=1), MODE_PASSED, MODE_CORRECTED))
        return k

    def _plan(self, scene: Scene, a_bc: np.ndarray, r: QPStep, prev) -> tuple[np.ndarray, np.ndarray]:
        """Solve the merges that BC would leave on the ramp around the planned reference
        (:func:`~safeopt.merge.filters.qp.plan.plan_reference`) and take over the certified answers into
        ``r``; returns ``(base (n, 2), planned (n,) bool)``: the reference that gap seeking then keeps
        (the planned one where it was used, else a_bc). A planned reference that fails the
        time-to-collision check of gap seeking (``seek_ttc``) is not used."""
        base, urgent, _ = plan_reference(scene, a_bc, self.config.plan, self.config.lane_line_x)
        # as for gap seeking: no planned reference that closes in on a vehicle faster than seek_ttc allows
        urgent = _ttc_ok(scene, base, a_bc, self.config.seek_ttc, urgent)
        planned = np.zeros(scene.n, bool)
        planned[self._solve_around(scene, np.flatnonzero(urgent), base, r, prev, a_bc)] = True
        return np.where(planned[:, None], base, a_bc), planned

    def decide(self, scene: Scene, a_bc: np.ndarray) -> Decision:
        prev, prev2 = self._memory(scene)
        r = self.solve(scene, a_bc, prev)
        base, planned = a_bc, np.zeros(scene.n, bool)
        if self.config.plan is not None:
            base, planned = self._plan(scene, a_bc, r, prev)
        if self.config.gap_seek:
            reference, seek_target, seek_shift = self._seek(scene, base, r, prev, prev2, a_bc)
        else:
            reference, seek_target, seek_shift = base.copy(), np.zeros(scene.n, np.int8), np.zeros(scene.n)
        cons = r.cons
        if self.config.limits is not None:
            # certified to within ACCEPT_TOL of its bounds; put exactly inside them, so that the simulator's
            # saturation (the clip to the same box of vehicle limits) leaves every action unchanged
            r.action[:] = np.clip(r.action, cons.lo, cons.hi)
        self._prev2 = None if prev is None else prev.copy()
        self._prev = r.action.copy()
        info = {
            "multipliers": r.multipliers,
            "active": r.active,
            "max_violation": r.max_violation,
            "stationarity": r.stationarity,
            "complementarity": r.complementarity,
            "slack": r.slack,
            "side": cons.side,
            "margins_bc": cons.margins(a_bc),
            "margins": cons.margins(r.action),
            "required": cons.required,
            "infeasibility": r.infeasibility,
            "reference": reference,
            "seek_target": seek_target,
            "seek_shift": seek_shift,
            "planned": planned,
            "lateral": cons.lateral,
        }
        counts = {"seek": int(np.sum(seek_target > 0)), "hold": int(np.sum(seek_target == _HOLD)),
                  "plan": int(planned.sum()), "lateral": int(cons.lateral.any(axis=1).sum())}
        return Decision(action=r.action, mode=r.mode, info=info, counts=counts)


def qp_filter_factory(config: QPFilterConfig | None = None) -> QPSafetyFilter:
    """A fresh :class:`QPSafetyFilter` (the registration point of ``safeopt merge --filters qp``)."""
    return QPSafetyFilter(config)


def qp_assist_filter_factory(config: QPFilterConfig | None = None) -> QPSafetyFilter:
    """The QP filter with the merge assist: ``seek_hold = ASSIST_HOLD`` frames of lateral reference after
    a stall (``safeopt merge --filters qp-assist``). Within a hold a safe a_bc may be replaced; every
    applied action is still the certified optimum of the same QP (docs/qp_filter.md section 9)."""
    return QPSafetyFilter(replace(config or QPFilterConfig(), seek_hold=ASSIST_HOLD))


#: The lane-change plan of the merge filter (``safeopt merge --filters qp-merge``).
MERGE_PLAN = MergePlan()


def qp_merge_filter_factory(config: QPFilterConfig | None = None) -> QPSafetyFilter:
    """The QP filter that plans the lane change (``safeopt merge --filters qp-merge``): the QP filter with
    gap seeking plus :data:`MERGE_PLAN`, the lateral reference of a merge that BC would leave on the ramp
    before the gore (docs/qp_filter.md section 9b); ``config``'s ``seek_hold`` is kept (default 0: the
    plan takes the merge assist's place, and the two references alternated). A safe a_bc is replaced
    where the plan applies; every applied action is still the certified optimum of the same QP."""
    cfg = config or QPFilterConfig()
    return QPSafetyFilter(replace(cfg, plan=cfg.plan or MERGE_PLAN))
