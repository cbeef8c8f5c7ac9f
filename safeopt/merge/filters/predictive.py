"""A short-horizon predictive safety filter (casadi + IPOPT): apply the first action of a safe plan.

For each merge that needs it, over N frames (docs/qp_filter.md, "The predictive filter")::

    minimise    (a - a_bc)^T W (a - a_bc) + reg * sum_k |u_k|^2
    over        a = v_1 (the first displacement, ft/frame), u_1..u_{N-1} (changes of displacement,
                ft/frame^2), and one separating normal (n, t) per vehicle and frame
    subject to  v_{k+1} = v_k + u_k, p_k = p_0 + v_1 + ... + v_k   (double integrator of the ego)
                lo <= v_k <= hi, u_lo <= u_k <= u_hi                 (speed/lateral-rate, accelerations)
                n_ok . (p_k - c_ok) - hx_o t_okx - hy_o t_oky >= d_ok,  |n_ok|^2 <= 1,  t_ok >= |n_ok|

with c_ok, (hx_o, hy_o) the centre and half-sizes of the Minkowski box of vehicle o at frame k
(constant velocity), and d_ok = d_safe + (1 - gamma)^k (D_o - d_safe) for a vehicle now at distance
D_o >= d_safe (the barrier envelope; a recovery ramp towards d_safe for one already closer).
``max over |n| <= 1 of n . (p - c) - hx |n_x| - hy |n_y|`` IS the Euclidean
distance from p to the box, so the rows are the exact distance constraints (not a convexification):
a plan meets them iff every planned box is at least d from every predicted box.

The filter first checks, in numpy for all merges at once, whether the plan "keep a_bc for N
frames" is safe (then a_bc passes; so does an ego already past the merge line or the off-ramp gore,
whose episode has ended). The others are solved one NLP per merge (or stacked in blocks,
``PredictiveFilterConfig.block``; casadi builds each solver once and takes the data as parameters).
Every returned plan is re-verified by
safeopt (bounds to 1e-9, exact distances at every planned frame to ``verify_tol``); an unverified
plan is never applied: the merge falls back to the previous verified plan shifted by one frame (if
it is still safe), else to the QP filter's action. IPOPT's word alone is never trusted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.filters.base import Decision, FilterBase
from safeopt.merge.filters.qp import QPFilterConfig, QPSafetyFilter
from safeopt.merge.scene import STATUS_CORRECTED, STATUS_FALLBACK, STATUS_PASSED, Scene, VehicleBatch

__all__ = ["PredictiveFilterConfig", "PredictiveSafetyFilter", "plan_distances", "predictive_filter_factory"]

#: ``info["mode"]`` codes of the predictive filter.
MODE_PASSED, MODE_PLANNED, MODE_SHIFTED, MODE_QP = 0, 1, 2, 3
_FAR = 1e4  # absent vehicles are placed this far away (ft): their rows are void


@dataclass(frozen=True)
class PredictiveFilterConfig:
    """Parameters of :class:`PredictiveSafetyFilter` (ft, frames).

    ``horizon``: N frames planned; ``d_safe``: distance kept at every planned frame; ``gamma``: the
    barrier rate: a vehicle now at distance D >= d_safe must stay at least
    ``d_safe + (1 - gamma)^k (D - d_safe)`` at planned frame k (0 < gamma <= 1; the default 1 drops the
    envelope: on the Euclidean distance it forbids a car in the next lane from passing beside the
    ego, which is safe, e.g. gamma = 1/16 made a 4.5 ft gap to a braking leader with a faster car
    passing 5 ft to the side infeasible); ``ax_bounds``,
    ``ay_bounds``: limits on every planned displacement (as the QP filter's); ``u_x``, ``u_y``:
    (lo, hi) limits on the change of displacement between planned frames, ft/frame^2 (0.1 ft/frame^2
    = 10 ft/s^2); ``weight``: diag(W); ``reg``: weight of the plan's smoothness term;
    ``block``: the most merges per stacked NLP (solvers for 1, 4, ... up to ``block`` merges are built
    once each, and a call is padded to the next size). Default 1: one NLP per merge, so that IPOPT's
    termination is per merge (a stacked block shares it: one hard merge sends the whole block to the
    fallbacks); measured on the 42 test merges, block 1 was also the fastest (22 s vs 42 s for 16);
    ``recovery``: where a vehicle is already
    closer than ``d_safe``, the plan must reach ``min(d_safe, distance_now + k * recovery)`` at
    frame k (ft/frame), so that a state inside the zone has a plan out of it; ``verify_tol``: tolerance of the distance
    re-verification (IPOPT's constraint tolerance is 1e-8); ``gore_y``: the off-ramp gore (US-101:
    1344.5 ft), past which (or past the merge line ``fallback.lane_line_x``) an episode has ended and
    no plan is computed; ``ipopt``: extra IPOPT options;
    ``fallback``: the QP filter's configuration for the last fallback.
    """

    horizon: int = 10
    d_safe: float = 4.0
    gamma: float = 1.0
    ax_bounds: tuple[float, float] = (-1.0, 0.5)
    ay_bounds: tuple[float, float] = (0.0, 10.0)
    u_x: tuple[float, float] = (-0.05, 0.05)
    u_y: tuple[float, float] = (-0.3, 0.15)
    weight: tuple[float, float] = (1.0, 1.0)
    reg: float = 1e-3
    block: int = 1
    recovery: float = 0.5
    verify_tol: float = 1e-6
    gore_y: float = 1344.5
    ipopt: dict = field(default_factory=dict)
    fallback: QPFilterConfig = field(default_factory=QPFilterConfig)

    def __post_init__(self) -> None:
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ModelError(f"PredictiveFilterConfig.horizon must be a positive integer, got {self.horizon!r}")
        if not (np.isfinite(self.d_safe) and self.d_safe > 0):
            raise ModelError(f"PredictiveFilterConfig.d_safe must be positive, got {self.d_safe!r}")
        if not (np.isfinite(self.gamma) and 0.0 < self.gamma <= 1.0):
            raise ModelError(f"PredictiveFilterConfig.gamma must lie in (0, 1], got {self.gamma!r}")
        for name in ("ax_bounds", "ay_bounds", "u_x", "u_y"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise ModelError(f"PredictiveFilterConfig.{name} must be finite (lo, hi) with lo <= hi")
        if min(self.weight) <= 0 or self.reg < 0 or self.block < 1 or self.verify_tol <= 0 or self.recovery <= 0:
            raise ModelError("PredictiveFilterConfig: weight, recovery and verify_tol must be positive, "
                             "reg >= 0, block >= 1")


def _boxes(scene: Scene, N: int) -> np.ndarray:
    """(n, q, N, 4) Minkowski boxes (cx, cy, hx, hy) of each other vehicle (q = len(scene.vehicles()):
    every column of ``scene.nearby``) at planned frames 1..N."""
    ego = scene.ego
    k = np.arange(1, N + 1)
    vehicles = scene.vehicles()
    out = np.zeros((scene.n, len(vehicles), N, 4))
    for r, o in enumerate(vehicles):
        hx = 0.5 * (o.width + ego.width)
        hy = 0.5 * (o.length + ego.length)
        cy0 = o.y + 0.5 * (ego.length - o.length)  # centre of [Y - L_o, Y + L_e]
        cx = o.x[:, None] + k * o.vx[:, None]
        cy = cy0[:, None] + k * o.vy[:, None]
        far = ~o.present[:, None]
        out[:, r, :, 0] = np.where(far, ego.x[:, None] + _FAR, cx)
        out[:, r, :, 1] = np.where(far, ego.y[:, None] + _FAR, cy)
        out[:, r, :, 2] = hx[:, None]
        out[:, r, :, 3] = hy[:, None]
    return out


def plan_distances(p0: np.ndarray, V: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(n, 3, N) exact closest-point distances of a plan: ``p0`` (n, 2) the ego's front centre,
    ``V`` (n, N, 2) the planned displacements, ``boxes`` (n, 3, N, 4) from the Minkowski boxes."""
    P = p0[:, None, :] + np.cumsum(V, axis=1)  # (n, N, 2)
    dx = np.maximum(0.0, np.abs(P[:, None, :, 0] - boxes[..., 0]) - boxes[..., 2])
    dy = np.maximum(0.0, np.abs(P[:, None, :, 1] - boxes[..., 1]) - boxes[..., 3])
    return np.hypot(dx, dy)


class _StackedNLP:
    """IPOPT over ``block`` independent copies of the one-merge NLP (casadi ``Function.map``)."""

    def __init__(self, cfg: PredictiveFilterConfig, B: int, nv: int = 3) -> None:
        import casadi as ca

        N = cfg.horizon
        self.N, self.B, self.nv = N, B, nv
        # one block: x = [a (2), u (2(N-1)), n (nv*N*2), t (nv*N*2)];
        # p = [a_bc, p0, boxes (nv*N*4), required distances (nv*N)]
        nx = 2 + 2 * (N - 1) + 4 * nv * N
        npar = 4 + 5 * nv * N
        x = ca.SX.sym("x", nx)
        p = ca.SX.sym("p", npar)
        a = x[0:2]
        u = ca.reshape(x[2 : 2 + 2 * (N - 1)], 2, N - 1) if N > 1 else ca.SX(2, 0)
        nn = ca.reshape(x[2 + 2 * (N - 1) : 2 + 2 * (N - 1) + 2 * nv * N], 2, nv * N)
        tt = ca.reshape(x[2 + 2 * (N - 1) + 2 * nv * N :], 2, nv * N)
        a_bc, p0 = p[0:2], p[2:4]
        bx = ca.reshape(p[4 : 4 + 4 * nv * N], 4, nv * N)  # column o*N + k
        dreq = p[4 + 4 * nv * N :]
        V = [a]
        for k in range(N - 1):
            V.append(V[-1] + u[:, k])
        P, acc = [], p0
        for k in range(N):
            acc = acc + V[k]
            P.append(acc)
        W = np.diag(cfg.weight)
        f = ca.mtimes([(a - a_bc).T, W, (a - a_bc)]) + cfg.reg * ca.sumsqr(u)
        g_sep, g_norm, g_abs = [], [], []
        for o in range(nv):
            for k in range(N):
                col = o * N + k
                n_ok, t_ok, b = nn[:, col], tt[:, col], bx[:, col]
                g_sep.append(ca.dot(n_ok, P[k] - b[0:2]) - b[2] * t_ok[0] - b[3] * t_ok[1] - dreq[col])
                g_norm.append(ca.sumsqr(n_ok))
                g_abs.extend([t_ok[0] - n_ok[0], t_ok[0] + n_ok[0], t_ok[1] - n_ok[1], t_ok[1] + n_ok[1]])
        g_v = [V[k] for k in range(N)]
        g = ca.vertcat(*g_sep, *g_norm, *g_abs, *g_v)
        one_f = ca.Function("f1", [x, p], [f])
        one_g = ca.Function("g1", [x, p], [g])
        X = ca.MX.sym("X", nx, B)
        Pm = ca.MX.sym("P", npar, B)
        F = ca.sum2(one_f.map(B)(X, Pm))
        Gm = one_g.map(B)(X, Pm)
        opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                "ipopt.constr_viol_tol": 1e-9, "ipopt.max_iter": 100}
        opts.update({f"ipopt.{k}": v for k, v in cfg.ipopt.items()})
        self.solver = ca.nlpsol("psf", "ipopt", {"x": ca.vec(X), "p": ca.vec(Pm), "f": F, "g": ca.vec(Gm)}, opts)
        self.nx, self.npar, self.ng = nx, npar, int(g.shape[0])
        inf = np.inf
        n_sep = nv * N
        glo = np.concatenate([np.zeros(n_sep), np.full(n_sep, -inf), np.zeros(4 * n_sep),
                              np.tile([cfg.ax_bounds[0], cfg.ay_bounds[0]], N)])
        ghi = np.concatenate([np.full(n_sep, inf), np.ones(n_sep), np.full(4 * n_sep, inf),
                              np.tile([cfg.ax_bounds[1], cfg.ay_bounds[1]], N)])
        self.lbg, self.ubg = np.tile(glo, B), np.tile(ghi, B)
        xlo = np.concatenate([[cfg.ax_bounds[0], cfg.ay_bounds[0]], np.tile([cfg.u_x[0], cfg.u_y[0]], N - 1),
                              np.full(2 * nv * N, -1.0), np.zeros(2 * nv * N)])
        xhi = np.concatenate([[cfg.ax_bounds[1], cfg.ay_bounds[1]], np.tile([cfg.u_x[1], cfg.u_y[1]], N - 1),
                              np.full(2 * nv * N, 1.0), np.full(2 * nv * N, 1.0)])
        self.lbx, self.ubx = np.tile(xlo, B), np.tile(xhi, B)

    def solve(self, a_bc: np.ndarray, p0: np.ndarray, boxes: np.ndarray, dreq: np.ndarray, V0: np.ndarray):
        """Plans for k <= B merges (``boxes`` (k, nv, N, 4); ``dreq`` (k, nv, N) the required
        distances); returns (V (k, N, 2), ipopt status word)."""
        N, B, nv = self.N, self.B, self.nv
        k = a_bc.shape[0]
        par = np.zeros((B, self.npar))
        par[:, 4 : 4 + 4 * nv * N] = np.tile(np.array([0.0, _FAR, 1.0, 1.0]), nv * N)  # padding: nothing near
        par[:k, 0:2], par[:k, 2:4] = a_bc, p0
        par[:k, 4 : 4 + 4 * nv * N] = boxes.reshape(k, -1)
        par[:k, 4 + 4 * nv * N :] = dreq.reshape(k, -1)
        # initial guess: the given plan, normals from each box towards the planned point
        x0 = np.zeros((B, self.nx))
        Vg = np.zeros((B, N, 2))
        Vg[:k] = V0
        x0[:, 0:2] = Vg[:, 0]
        if N > 1:
            x0[:, 2 : 2 + 2 * (N - 1)] = np.clip(np.diff(Vg, axis=1), self.lbx[2:4], self.ubx[2:4]).reshape(B, -1)
        Pp = par[:, 2:4][:, None, :] + np.cumsum(Vg, axis=1)
        bxs = par[:, 4 : 4 + 4 * nv * N].reshape(B, nv, N, 4)
        d = Pp[:, None, :, :] - bxs[..., 0:2]
        nrm = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        off = 2 + 2 * (N - 1)
        x0[:, off : off + 2 * nv * N] = nrm.reshape(B, -1)
        x0[:, off + 2 * nv * N :] = np.abs(nrm).reshape(B, -1)
        r = self.solver(x0=x0.ravel(), p=par.ravel(), lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        X = np.asarray(r["x"]).reshape(B, self.nx)[:k]
        V = np.zeros((k, N, 2))
        V[:, 0] = X[:, 0:2]
        if N > 1:
            V[:, 1:] = X[:, 0:2][:, None, :] + np.cumsum(X[:, 2 : 2 + 2 * (N - 1)].reshape(k, N - 1, 2), axis=1)
        return V, str(self.solver.stats().get("return_status", ""))


def _now_distance(scene: Scene, o: VehicleBatch) -> np.ndarray:
    """(n,) current closest-point distance of the ego to vehicle batch ``o`` (inf if absent)."""
    e = scene.ego
    lat = np.maximum(0.0, np.abs(e.x - o.x) - 0.5 * (e.width + o.width))
    lon = np.maximum(0.0, np.maximum(o.rear - e.y, e.rear - o.y))
    return np.where(o.present, np.hypot(lat, lon), np.inf)


class PredictiveSafetyFilter(FilterBase):
    """The casadi predictive safety filter, a :class:`~safeopt.merge.filters.base.FilterBase`.

    ``info``: ``mode`` (0 a_bc kept: its constant plan is safe; 1 planned by IPOPT and verified;
    2 the previous verified plan, shifted; 3 the QP filter's action), ``min_plan_distance`` (n,)
    the smallest verified distance of the applied plan (ft; NaN for mode 3), ``ipopt_status`` (a list
    of the step's status words), ``qp_mode`` (the QP filter's modes, on steps that needed it),
    ``solve_time`` (n,) s. ``statistics().counts`` (and :attr:`counts`) count every mode and IPOPT call.
    """

    name = "BC + predictive filter"
    MODES = ("passed", "planned", "shifted", "qp")
    MODE_STATUS = (STATUS_PASSED, STATUS_CORRECTED, STATUS_FALLBACK, STATUS_FALLBACK)
    EXTRA_COUNTS = ("nlp_calls",)

    def __init__(self, config: PredictiveFilterConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else PredictiveFilterConfig()
        self._nlp: dict[tuple[int, int], _StackedNLP] = {}  # (block, vehicles) -> NLP
        self._qp = QPSafetyFilter(self.config.fallback)
        self._plans: np.ndarray | None = None

    def reset_memory(self, n: int) -> None:
        """Forget the stored plans, and the fallback QP filter's memory."""
        self._plans = np.full((n, self.config.horizon, 2), np.nan)
        self._qp.reset(n)

    def select_memory(self, keep: np.ndarray) -> None:
        """Keep the stored plans, and the fallback QP filter's memory, of the merges ``keep``."""
        if self._plans is not None:
            self._plans = self._plans[keep]
        self._qp.select(keep)

    def _verified(self, p0, V, boxes, dreq) -> tuple[np.ndarray, np.ndarray]:
        """(k,) plan within the bounds and every planned distance >= its requirement (to verify_tol);
        (k,) the plan's smallest distance."""
        cfg = self.config
        lo = np.array([cfg.ax_bounds[0], cfg.ay_bounds[0]])
        hi = np.array([cfg.ax_bounds[1], cfg.ay_bounds[1]])
        tol_b = 1e-9 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
        inb = np.all((V >= lo - tol_b) & (V <= hi + tol_b), axis=(1, 2)) & np.all(np.isfinite(V), axis=(1, 2))
        dist = plan_distances(p0, np.nan_to_num(V), boxes)
        return inb & np.all(dist >= dreq - cfg.verify_tol, axis=(1, 2)), dist.min(axis=(1, 2))

    def _required(self, scene: Scene) -> np.ndarray:
        """(n, q, N) the distance required at planned frame k: the barrier envelope
        ``d + (1 - gamma)^k (distance_now - d)`` outside the zone (the QP filter's one-step barrier condition
        compounded over the horizon), a recovery ramp towards d_safe from a closer current distance."""
        cfg = self.config
        now = np.stack([_now_distance(scene, o) for o in scene.vehicles()], axis=1)  # (n, q)
        k = np.arange(1, cfg.horizon + 1)
        ramp = np.minimum(cfg.d_safe, np.maximum(0.0, now[:, :, None] + cfg.recovery * k))
        excess = np.where(np.isfinite(now), now - cfg.d_safe, 0.0)[:, :, None]
        envelope = cfg.d_safe + (1.0 - cfg.gamma) ** k * np.maximum(excess, 0.0)
        return np.where(excess >= 0.0, envelope, ramp)

    def _plan(self, need, a_bc, p0, boxes, dreq, keep, action, mode, plans, min_d) -> list[str]:
        """Plan the merges ``need`` (block by block), writing verified plans (or the shifted previous plan,
        or mode QP) into ``action``, ``mode``, ``plans``, ``min_d`` in place; returns IPOPT's status words."""
        cfg = self.config
        N = cfg.horizon
        lo = np.array([cfg.ax_bounds[0], cfg.ay_bounds[0]])
        hi = np.array([cfg.ax_bounds[1], cfg.ay_bounds[1]])
        statuses: list[str] = []
        for s in range(0, need.size, cfg.block):
            idx = need[s : s + cfg.block]
            guess = np.clip(keep[idx], lo, hi)
            prev = self._plans[idx]
            shifted = np.concatenate([prev[:, 1:], prev[:, -1:]], axis=1)
            has_prev = np.all(np.isfinite(shifted), axis=(1, 2))
            guess[has_prev] = shifted[has_prev]
            size = min(cfg.block, 4 ** int(np.ceil(np.log(idx.size) / np.log(4))) if idx.size > 1 else 1)
            nv = boxes.shape[1]
            if (size, nv) not in self._nlp:
                self._nlp[(size, nv)] = _StackedNLP(cfg, size, nv)
            try:
                V, word = self._nlp[(size, nv)].solve(a_bc[idx], p0[idx], boxes[idx], dreq[idx], guess)
            except RuntimeError as err:  # casadi/IPOPT failure: every plan of the block is unverified
                V, word = np.full((idx.size, N, 2), np.nan), f"error: {err}"
            statuses.append(word)
            ok, dist = self._verified(p0[idx], V, boxes[idx], dreq[idx])
            good = idx[ok]
            action[good], plans[good], mode[good], min_d[good] = V[ok, 0], V[ok], MODE_PLANNED, dist[ok]
            # fallback 1: the previous verified plan, shifted, if it is still safe; else the QP filter
            for j in np.flatnonzero(~ok):
                m = idx[j]
                if has_prev[j]:
                    ok_s, dist_s = self._verified(p0[m : m + 1], shifted[j : j + 1], boxes[m : m + 1],
                                                  dreq[m : m + 1])
                    if ok_s[0]:
                        action[m], plans[m], mode[m], min_d[m] = shifted[j, 0], shifted[j], MODE_SHIFTED, dist_s[0]
                        continue
                mode[m] = MODE_QP
        return statuses

    def decide(self, scene: Scene, a_bc: np.ndarray) -> Decision:
        cfg = self.config
        n, N = scene.n, cfg.horizon
        if self._plans is None or self._plans.shape[0] != n:  # a new batch without reset(n): no plans yet
            self.reset_memory(n)
        p0 = np.stack([scene.ego.x, scene.ego.y], axis=1)
        boxes = _boxes(scene, N)
        dreq = self._required(scene)
        keep = np.repeat(a_bc[:, None, :], N, axis=1)
        ok_keep, d_keep = self._verified(p0, keep, boxes, dreq)
        # an ego past the merge line or the gore has ended its episode (the simulator keeps passing
        # it): no plan is computed for it
        done = (scene.ego.x < cfg.fallback.lane_line_x) | (scene.ego.y >= cfg.gore_y)
        ok_keep |= done
        action = a_bc.copy()
        mode = np.full(n, MODE_PASSED)
        plans = keep.copy()
        min_d = np.where(ok_keep, d_keep, np.nan)
        need = np.flatnonzero(~ok_keep)
        statuses = self._plan(need, a_bc, p0, boxes, dreq, keep, action, mode, plans, min_d) if need.size else []
        info = {"min_plan_distance": min_d, "ipopt_status": statuses}
        if np.any(mode == MODE_QP):
            qp_out = self._qp(scene, a_bc)
            r = mode == MODE_QP
            action[r] = qp_out.action[r]
            plans[r] = np.nan
            min_d[r] = np.nan
            info["qp_mode"] = qp_out.info["mode"]
        else:
            self._qp.remember(action)  # keep its rate-limit memory in step
        self._plans = plans
        return Decision(action=action, mode=mode, info=info, counts={"nlp_calls": len(statuses)})


def predictive_filter_factory(config: PredictiveFilterConfig | None = None) -> PredictiveSafetyFilter:
    """A fresh :class:`PredictiveSafetyFilter` (the registration point for ``safeopt merge``)."""
    return PredictiveSafetyFilter(config)
