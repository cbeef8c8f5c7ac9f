"""The QP safety filter: the smallest W-weighted change to the BC action that keeps the distances.

For each of the n merges of a step (docs/qp_filter.md derives every row)::

    minimise    (a - a_bc)^T W (a - a_bc)                 a = (a_x, a_y), ft/frame
    subject to  distance rows    one per present vehicle (target-lane front, target-lane back,
                                 own-lane leader): a separating half-plane that keeps the ego's box
                                 at least d_safe from the vehicle's box at its predicted next position
                                 (constant velocity over one frame), with the discrete-time barrier
                                 condition h(x + a) >= (1 - gamma) h(x) folded into its right-hand side;
                gap row          no lateral progress (a_x >= 0) while the target-lane gap is shorter than
                                 gap_min and the ego is within gap_zone of the lane line;
                bound rows       a_x, a_y within their limits (and, optionally, within a rate limit of
                                 the previous action).

The rows sit in fixed slots (absent vehicles and inactive rules are zero rows ``0 <= 1``). The exact
solver of :mod:`safeopt.merge.filters.qp_solver` solves all n at once and certifies each answer; an
action is applied only if its certificate passes at :data:`ACCEPT_TOL` (1e-9, scaled). Otherwise, in
this order: (1) a soft QP with one slack per distance row (bounds and gap row stay hard), penalty
``soft_penalty * |s|^2``, solved with daqp and re-certified by safeopt; (2) the emergency action
(a_x = 0: abort the lateral move; a_y braked by ``emergency_brake`` within the bounds). Every fallback
is counted in :attr:`QPSafetyFilter.counts`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.filters.qp_solver import ACCEPT_TOL, QP_OPTIMAL, solve_qp2_batch
from safeopt.merge.scene import (
    STATUS_CORRECTED,
    STATUS_FALLBACK,
    STATUS_PASSED,
    FilterOutput,
    Scene,
    VehicleBatch,
)

__all__ = [
    "QPFilterConfig",
    "QPConstraints",
    "QPSafetyFilter",
    "build_constraints",
    "qp_filter_factory",
    "OTHERS",
    "ROW_NAMES",
    "SIDES",
    "MODE_PASSED",
    "MODE_CORRECTED",
    "MODE_SOFT",
    "MODE_EMERGENCY",
]

#: The vehicles with a distance row, in row order.
OTHERS = ("front", "back", "leader")
#: Names of the QP's rows, in slot order.
ROW_NAMES = ("dist_front", "dist_back", "dist_leader", "gap", "ax_max", "ax_min", "ay_max", "ay_min")
#: Separating sides of a distance row: the ego LEFT of (smaller x), RIGHT of, BEHIND or AHEAD of the box.
SIDES = ("left", "right", "behind", "ahead")
# outward unit direction sigma_s of each side: the margin grows by sigma_s . a
_SIGMA = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])

#: ``info["mode"]`` codes: kept, corrected by the exact QP, soft-QP fallback, emergency fallback.
MODE_PASSED, MODE_CORRECTED, MODE_SOFT, MODE_EMERGENCY = 0, 1, 2, 3


@dataclass(frozen=True)
class QPFilterConfig:
    """Parameters of :class:`QPSafetyFilter` (feet, frames of 0.1 s).

    Attributes
    ----------
    d_safe:
        Minimum closest-point distance kept to every present vehicle, ft.
    gamma:
        Barrier rate in (0, 1]: a margin h may shrink by at most the share gamma per frame.
    gap_min:
        The target-lane gap (rear of the front car minus front of the back car) below which lateral
        progress is blocked, ft (the thesis's delta_gap = 37 ft).
    gap_zone:
        The gap row applies while the ego's left edge is less than this far right of ``lane_line_x``.
    lane_line_x:
        Lateral position of the target lane's right edge, ft (57.15 on US-101).
    ax_bounds, ay_bounds:
        (lo, hi) limits on a_x and a_y, ft/frame (a_x < 0 moves left, towards the mainline).
    rate_limit:
        None, or (dax, day): |a - a_prev| <= (dax, day) per component, ft/frame per frame.
    weight:
        (w_x, w_y): the diagonal of W.
    soft_penalty:
        rho of the soft QP's slack term ``rho |s|^2``.
    emergency_brake:
        How much the emergency action lowers a_y below the reference (previous action or ego.vy), ft/frame.
    """

    d_safe: float = 4.0
    gamma: float = 0.1
    gap_min: float = 37.0
    gap_zone: float = 3.0
    lane_line_x: float = 57.15
    ax_bounds: tuple[float, float] = (-1.0, 0.5)
    ay_bounds: tuple[float, float] = (0.0, 10.0)
    rate_limit: tuple[float, float] | None = None
    weight: tuple[float, float] = (1.0, 1.0)
    soft_penalty: float = 1e6
    emergency_brake: float = 0.25

    def __post_init__(self) -> None:
        def positive(name: str, v: float) -> None:
            if not (np.isfinite(v) and v > 0.0):
                raise ModelError(f"QPFilterConfig.{name} must be a positive finite number, got {v!r}")

        positive("d_safe", self.d_safe)
        if not (np.isfinite(self.gamma) and 0.0 < self.gamma <= 1.0):
            raise ModelError(f"QPFilterConfig.gamma must lie in (0, 1], got {self.gamma!r}")
        for name in ("gap_min", "gap_zone", "soft_penalty", "emergency_brake"):
            positive(name, getattr(self, name))
        if not np.isfinite(self.lane_line_x):
            raise ModelError("QPFilterConfig.lane_line_x must be finite")
        for name in ("ax_bounds", "ay_bounds"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise ModelError(f"QPFilterConfig.{name} must be finite (lo, hi) with lo <= hi, got {(lo, hi)!r}")
        if self.rate_limit is not None:
            for v in self.rate_limit:
                positive("rate_limit", v)
        for v in self.weight:
            positive("weight", v)


@dataclass(frozen=True)
class QPConstraints:
    """The rows of n filter QPs ``G a <= h`` and what each distance row means.

    ``G`` (n, 8, 2), ``h`` (n, 8) in the slot order :data:`ROW_NAMES`; ``side`` (n, 3) int index
    into :data:`SIDES` of each distance row (-1 where the vehicle is absent); ``margin_now`` (n, 3)
    the current separation on that side (ft, the vehicle at its current position); ``margin_offset``
    (n, 3) the separation at the next frame for a = 0 (the vehicle at its predicted position), so that
    the next separation is ``margin_offset + sigma_side . a``; ``required`` (n, 3) the right-hand side
    ``d_safe + max(0, (1 - gamma)(margin_now - d_safe))``; ``present`` (n, 3) bool; ``gap_active`` (n,)
    bool; ``lo``, ``hi`` (n, 2) the bounds on a.
    """

    G: np.ndarray
    h: np.ndarray
    side: np.ndarray
    margin_now: np.ndarray
    margin_offset: np.ndarray
    required: np.ndarray
    present: np.ndarray
    gap_active: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def margins(self, a: np.ndarray) -> np.ndarray:
        """(n, 3) next-frame separation on each distance row's side for actions a (n, 2), ft; inf if absent."""
        sig = _SIGMA[np.maximum(self.side, 0)]
        m = self.margin_offset + (sig * a[:, None, :]).sum(axis=2)
        return np.where(self.present, m, np.inf)


def _check_scene(scene: Scene, a_bc: np.ndarray) -> np.ndarray:
    a_bc = np.asarray(a_bc, dtype=float)
    if a_bc.shape != (scene.n, 2):
        raise ModelError(f"a_bc must have shape (n, 2) = ({scene.n}, 2), got {a_bc.shape}")
    if not np.all(np.isfinite(a_bc)):
        bad = np.flatnonzero(~np.isfinite(a_bc).all(axis=1))
        raise ModelError(f"a_bc contains NaN or inf at merges {bad[:5].tolist()}; the policy's actions must be finite")
    for name in ("ego", *OTHERS):
        vb: VehicleBatch = getattr(scene, name)
        mask = np.ones(scene.n, bool) if name == "ego" else vb.present
        for f in ("x", "y", "vx", "vy", "length", "width"):
            arr = getattr(vb, f)
            if not np.all(np.isfinite(arr[mask])):
                bad = np.flatnonzero(mask & ~np.isfinite(arr))
                raise ModelError(f"scene.{name}.{f} contains NaN or inf at merges {bad[:5].tolist()} "
                                 "(present vehicles need finite positions, velocities and sizes)")
            if f in ("length", "width") and np.any(arr[mask] < 0.0):
                raise ModelError(f"scene.{name}.{f} must be >= 0 (ft)")
    return a_bc


def build_constraints(scene: Scene, a_bc: np.ndarray, config: QPFilterConfig,
                      prev_action: np.ndarray | None = None) -> QPConstraints:
    """The rows of the filter QP for the n merges of ``scene`` (docs/qp_filter.md, constraints 1-4).

    ``a_bc`` (n, 2) ft/frame chooses each distance row's side: the side on which a_bc's next
    position satisfies its requirement best (so that a safe a_bc is never changed).
    ``prev_action`` (n, 2) or None feeds the optional rate limits.
    """
    a_bc = _check_scene(scene, a_bc)
    n = scene.n
    ego = scene.ego
    d, g = config.d_safe, config.gamma
    G = np.zeros((n, 8, 2))
    h = np.ones((n, 8))
    side = np.full((n, 3), -1)
    m_now = np.full((n, 3), np.inf)
    m_off = np.full((n, 3), np.inf)
    req = np.full((n, 3), d)
    present = np.zeros((n, 3), bool)
    rows = np.arange(n)
    for r, name in enumerate(OTHERS):
        o: VehicleBatch = getattr(scene, name)
        half = 0.5 * (o.width + ego.width)

        def seps(ox, oy, o=o, half=half):  # (n, 4) separations of the ego's CURRENT box per side
            return np.stack([ox - half - ego.x, ego.x - (ox + half), (oy - o.length) - ego.y,
                             (ego.y - ego.length) - oy], axis=1)

        now = seps(o.x, o.y)
        nxt = seps(o.x + o.vx, o.y + o.vy)  # other at its predicted position, ego not yet moved
        required = d + np.maximum(0.0, (1.0 - g) * (now - d))
        score = nxt + a_bc @ _SIGMA.T - required  # how well a_bc's next position meets each side
        s = np.argmax(score, axis=1)
        p = o.present
        side[:, r] = np.where(p, s, -1)
        m_now[:, r] = np.where(p, now[rows, s], np.inf)
        m_off[:, r] = np.where(p, nxt[rows, s], np.inf)
        req[:, r] = np.where(p, required[rows, s], d)
        present[:, r] = p
        # sigma_s . a >= required - nxt   <=>   -sigma_s . a <= nxt - required
        G[:, r] = np.where(p[:, None], -_SIGMA[s], 0.0)
        h[:, r] = np.where(p, nxt[rows, s] - required[rows, s], 1.0)
    # gap rule
    front, back = scene.front, scene.back
    gap = np.where(front.present & back.present, front.rear - back.y, np.inf)
    near = (ego.x - 0.5 * ego.width) - config.lane_line_x < config.gap_zone
    gap_active = (gap < config.gap_min) & near & (scene.lane != 5)
    G[:, 3, 0] = np.where(gap_active, -1.0, 0.0)
    h[:, 3] = np.where(gap_active, 0.0, 1.0)
    # bounds (optionally intersected with rate limits around the previous action)
    lo = np.broadcast_to(np.array([config.ax_bounds[0], config.ay_bounds[0]]), (n, 2)).copy()
    hi = np.broadcast_to(np.array([config.ax_bounds[1], config.ay_bounds[1]]), (n, 2)).copy()
    if config.rate_limit is not None and prev_action is not None:
        prev = np.clip(np.asarray(prev_action, float), lo, hi)
        rate = np.asarray(config.rate_limit, float)
        known = np.isfinite(prev).all(axis=1)
        lo = np.where(known[:, None], np.maximum(lo, prev - rate), lo)
        hi = np.where(known[:, None], np.minimum(hi, prev + rate), hi)
    # keep a_x = 0 admissible under the gap rule (a rate limit never forces lateral progress)
    hi[:, 0] = np.where(gap_active, np.maximum(hi[:, 0], 0.0), hi[:, 0])
    lo[:, 0] = np.minimum(lo[:, 0], hi[:, 0])
    G[:, 4] = (1.0, 0.0)
    h[:, 4] = hi[:, 0]
    G[:, 5] = (-1.0, 0.0)
    h[:, 5] = -lo[:, 0]
    G[:, 6] = (0.0, 1.0)
    h[:, 6] = hi[:, 1]
    G[:, 7] = (0.0, -1.0)
    h[:, 7] = -lo[:, 1]
    return QPConstraints(G, h, side, m_now, m_off, req, present, gap_active, lo, hi)


# ----------------------------------------------------------------------------------------------------
# fallbacks
# ----------------------------------------------------------------------------------------------------
def _soft_qp(a_bc: np.ndarray, G: np.ndarray, h: np.ndarray, W: np.ndarray, rho: float):
    """Soft QP with one slack per distance row (rows 0-2); rows 3-7 stay hard. Solved with daqp,
    then certified here. Returns (a (2,), slack (3,), accepted, residual)."""
    import qpsolvers

    # x = (a_x, a_y, s_0, s_1, s_2):  G_d a - s <= h_d, -s <= 0, G_hard a <= h_hard
    P = np.zeros((5, 5))
    P[:2, :2] = 2.0 * W
    P[2:, 2:] = 2.0 * rho * np.eye(3)
    q = np.zeros(5)
    q[:2] = -2.0 * W @ a_bc
    A = np.zeros((11, 5))
    b = np.zeros(11)
    A[:3, :2] = G[:3]
    A[:3, 2:] = -np.eye(3)
    b[:3] = h[:3]
    A[3:6, 2:] = -np.eye(3)
    A[6:, :2] = G[3:]
    b[6:] = h[3:]
    try:
        sol = qpsolvers.solve_problem(qpsolvers.Problem(P, q, A, b), solver="daqp")
    except Exception:  # a backend failure is a failed fallback, handled by the emergency action
        return None, None, False, np.inf
    if not sol.found or sol.x is None or sol.z is None:
        return None, None, False, np.inf
    x, lam = np.asarray(sol.x, float), np.asarray(sol.z, float)
    # safeopt's own certificate of the soft QP (same scalings as qp2_residuals)
    slack = b - A @ x
    gn = np.linalg.norm(A, axis=1)  # every row has a slack or a bound entry: gn > 0 except zero rows
    safe = np.where(gn > 0.0, gn, 1.0)
    R = max(1.0, float(np.abs(x).max()), float(np.abs(a_bc).max()),
            float(np.where(gn > 0.0, np.abs(b) / safe, 0.0).max()))
    viol = max(0.0, float(np.where(gn > 0.0, -slack / safe, -b).max())) / R
    grad = P @ x + q
    D = max(1.0, float(np.abs(grad).max()), float((np.abs(lam) * gn).sum()))
    stat = (float(np.abs(grad + A.T @ lam).max()) + max(0.0, -float(lam.min()))) / D
    comp = float((np.abs(lam) * np.abs(slack)).max()) / (D * R)
    res = max(viol, stat, comp)
    return x[:2], np.maximum(x[2:], 0.0), bool(res <= ACCEPT_TOL), res


def _emergency(scene: Scene, cons: QPConstraints, ref_y: np.ndarray, brake: float) -> np.ndarray:
    """(k, 2) abort the lateral move (a_x = 0) and brake by ``brake`` below ``ref_y``, within the bounds."""
    ax = np.clip(0.0, cons.lo[:, 0], cons.hi[:, 0])
    ay = np.clip(ref_y - brake, cons.lo[:, 1], cons.hi[:, 1])
    return np.stack([ax, ay], axis=1)


# ----------------------------------------------------------------------------------------------------
# the filter
# ----------------------------------------------------------------------------------------------------
class QPSafetyFilter:
    """The one-step QP safety filter (issue 6); implements :class:`safeopt.merge.scene.SafetyFilter`.

    ``filter(scene, a_bc)`` returns a :class:`~safeopt.merge.scene.FilterOutput` whose ``info`` holds,
    per merge: ``mode`` (:data:`MODE_PASSED`, :data:`MODE_CORRECTED`, :data:`MODE_SOFT`,
    :data:`MODE_EMERGENCY`), ``multipliers`` and ``active`` (n, 8) of the rows :data:`ROW_NAMES`,
    ``max_violation``, ``stationarity``, ``complementarity`` (n,) (the certificate; for soft-QP steps
    the soft QP's residual sits in ``max_violation``), ``slack`` (n, 3) of the distance rows (soft QP),
    ``side`` (n, 3), ``margins_bc`` / ``margins`` (n, 3) next separations with a_bc / with the action,
    ``required`` (n, 3), ``infeasibility`` (n,) (the hard QP's smallest uniform relaxation), and
    ``solve_time`` (n,) the wall time of the call divided over its n merges, s.
    """

    name = "BC + QP filter"

    def __init__(self, config: QPFilterConfig | None = None) -> None:
        self.config = config if config is not None else QPFilterConfig()
        self.W = np.diag(np.asarray(self.config.weight, float))
        self.counts = {"steps": 0, "passed": 0, "corrected": 0, "soft": 0, "emergency": 0}
        self._prev: np.ndarray | None = None

    def reset(self, n: int) -> None:
        """Start a batch of n episodes: forget the previous actions (rate limits)."""
        self._prev = np.full((int(n), 2), np.nan)

    def __call__(self, scene: Scene, a_bc: np.ndarray) -> FilterOutput:
        t0 = time.perf_counter()
        a_bc = _check_scene(scene, a_bc)
        n = scene.n
        prev = self._prev if (self._prev is not None and self._prev.shape[0] == n) else None
        if prev is not None:
            prev = np.where((scene.frame == 0)[:, None], np.nan, prev)
        cons = build_constraints(scene, a_bc, self.config, prev)
        sol = solve_qp2_batch(a_bc, cons.G, cons.h, W=self.W)
        ok = sol.accepted()
        action = np.where(ok[:, None], sol.a, a_bc)
        mode = np.where(ok, np.where(np.all(sol.a == a_bc, axis=1), MODE_PASSED, MODE_CORRECTED), MODE_SOFT)
        mv, st, co = sol.max_violation.copy(), sol.stationarity.copy(), sol.complementarity.copy()
        slack = np.zeros((n, 3))
        bad = np.flatnonzero(~ok)
        emergency = []
        for k in bad:
            a, s, accepted, res = _soft_qp(a_bc[k], cons.G[k], cons.h[k], self.W, self.config.soft_penalty)
            if accepted:
                action[k], slack[k] = a, s
                mv[k], st[k], co[k] = res, 0.0, 0.0
            else:
                emergency.append(k)
        if emergency:
            e = np.asarray(emergency)
            ref = scene.ego.vy[e]
            if prev is not None:
                ref = np.where(np.isfinite(prev[e, 1]), prev[e, 1], ref)
            sub = QPConstraints(*(getattr(cons, f)[e] for f in QPConstraints.__dataclass_fields__))
            action[e] = _emergency(scene.take(e), sub, ref, self.config.emergency_brake)
            mode[e] = MODE_EMERGENCY
        status = np.choose(mode, [STATUS_PASSED, STATUS_CORRECTED, STATUS_FALLBACK, STATUS_FALLBACK]).astype(np.int8)
        modified = np.any(action != a_bc, axis=1)
        self._prev = action.copy()
        for key, code in (("passed", MODE_PASSED), ("corrected", MODE_CORRECTED), ("soft", MODE_SOFT),
                          ("emergency", MODE_EMERGENCY)):
            self.counts[key] += int(np.sum(mode == code))
        self.counts["steps"] += n
        elapsed = time.perf_counter() - t0
        info = {
            "mode": mode.astype(np.int8),
            "multipliers": np.where(ok[:, None], sol.multipliers, 0.0),
            "active": sol.active & ok[:, None],
            "max_violation": mv,
            "stationarity": st,
            "complementarity": co,
            "slack": slack,
            "side": cons.side,
            "margins_bc": cons.margins(a_bc),
            "margins": cons.margins(action),
            "required": cons.required,
            "infeasibility": np.where(sol.status == QP_OPTIMAL, 0.0, sol.infeasibility),
            "solve_time": np.full(n, elapsed / max(n, 1)),
        }
        return FilterOutput(action=action, modified=modified, status=status,
                            correction=np.linalg.norm(action - a_bc, axis=1), info=info)


def qp_filter_factory(config: QPFilterConfig | None = None) -> QPSafetyFilter:
    """A fresh :class:`QPSafetyFilter` (the registration point for ``safeopt merge``)."""
    return QPSafetyFilter(config)
