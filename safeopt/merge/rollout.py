"""What a simulation run records: the :class:`Rollout` of n episodes, and its recorder.

Shapes: n episodes, H + 1 states (H actions), k nearby vehicles per state (the filter's scene), K
vehicles in each episode's world. Positions in ft (front centres), displacements in ft/frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeopt.merge.data import GORE_Y_FT, MERGE_X_FT
from safeopt.merge.geometry import box_distance, time_to_collision
from safeopt.merge.scene import Scene, VehicleBatch

__all__ = ["Rollout", "RolloutRecorder", "NEAR_FIELDS", "ROLES", "GHOST_TOLERANCE_FT"]

#: Per-state fields of the nearby vehicles a rollout keeps, each (n, k, H + 1).
NEAR_FIELDS: tuple[str, ...] = ("track", "x", "y", "vx", "vy", "length", "width", "present")
#: The ego's roles whose track ids a rollout keeps per state.
ROLES: tuple[str, ...] = ("front", "back", "leader", "follower")
#: A world vehicle within this distance (x and y) of the human's recorded car at a recorded frame
#: would be that car itself (a "ghost"), ft.
GHOST_TOLERANCE_FT = 1.0


@dataclass(frozen=True, eq=False)
class Rollout:
    """The result of simulating (or replaying) n episodes.

    ``steps`` (n,): actions taken, states 0..steps exist. ``outcome`` (n,) in
    :data:`~safeopt.merge.sim.OUTCOMES`; ``reason`` (n,): "merged", "gore", "collision",
    "recording_end" (replay), "time_limit" (closed). ``ego_x``, ``ego_y`` (n, H + 1), NaN after
    ``steps``; ``ego_length``, ``ego_width`` (n,). ``action_bc``, ``action_filter``, ``action`` (n, H, 2):
    the policy's, the filter's and the applied (admissible) displacement, NaN past ``steps``;
    ``status`` (n, H) int8 filter status (-1 past ``steps``); ``modified``, ``saturated`` (n, H) bool;
    ``correction`` (n, H) ``||action_filter - action_bc||``. ``near[f]`` (n, k, H + 1) for f in
    :data:`NEAR_FIELDS`: the filter's scene at each state (track -1 and present False for padding);
    ``role_track[r]`` (n, H + 1): the track in each role (-1 none). ``collided_track`` (n,) the track hit
    (-1 none) and ``collided_step`` (n,) the state it was first met at; ``collided_from_behind`` (n,)
    its front was behind the ego's. ``human_collided`` (n,):
    overlaps in the recorded human row (which never ends an episode). World vehicles, (n, K):
    ``world_track``, ``world_kind``, ``entry_state`` (-1 never present before the end), ``entry_distance``
    (ft) and ``entry_ttc`` (s): the ego's distance and TTC when it first was present (its velocity
    then the ego's last displacement), ``boundary_entry``, ``driven`` (closed: drove
    by IDM at some point), ``world_saturated`` (closed: its IDM steps that the vehicle limits changed,
    :func:`~safeopt.merge.world.idm.idm_step`). ``ghost_frames`` (n,): recorded frames at which a world
    vehicle's track sat on the human's own car (0 when every ghost was recognised; closed traffic: its planned state).
    ``start_conflict`` (n,): a box overlapped at state 0. ``human_x``, ``human_y`` (n, H + 1).
    """

    merge_ids: tuple[str, ...]
    policy: str
    traffic: str
    filter: str
    steps: np.ndarray
    outcome: np.ndarray
    reason: np.ndarray
    ego_x: np.ndarray
    ego_y: np.ndarray
    ego_length: np.ndarray
    ego_width: np.ndarray
    action_bc: np.ndarray
    action_filter: np.ndarray
    action: np.ndarray
    status: np.ndarray
    modified: np.ndarray
    saturated: np.ndarray
    correction: np.ndarray
    near: dict
    role_track: dict
    collided_track: np.ndarray
    collided_step: np.ndarray
    collided_from_behind: np.ndarray
    human_collided: np.ndarray
    world_track: np.ndarray
    world_kind: np.ndarray
    entry_state: np.ndarray
    entry_distance: np.ndarray
    entry_ttc: np.ndarray
    boundary_entry: np.ndarray
    driven: np.ndarray
    ghost_frames: np.ndarray
    start_conflict: np.ndarray
    human_x: np.ndarray
    human_y: np.ndarray
    wall_seconds: float = 0.0
    world_saturated: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of episodes."""
        return int(self.steps.shape[0])

    @property
    def saturated_steps(self) -> np.ndarray:
        """(n,) steps whose motion the vehicle limits changed."""
        return self.saturated.sum(axis=1)

    def near_batch(self) -> VehicleBatch:
        """The nearby vehicles of every state as one (n, k * (H + 1)) batch (state-major per merge
        row: column ``j * (H + 1) + t``)."""
        n = self.n
        return VehicleBatch(**{f: self.near[f].reshape(n, -1) for f in NEAR_FIELDS if f != "track"})


def _cut(near: np.ndarray, after: np.ndarray) -> np.ndarray:
    """A recorded (H1, n, k) scene field as the rollout's (n, k, H1), blank (0, False, -1 for tracks)
    at the states after each episode's end (``after`` (n, H1)): the same whatever batch it ran in."""
    out = np.ascontiguousarray(near.transpose(1, 2, 0))
    out[np.broadcast_to(after[:, None, :], out.shape)] = -1 if out.dtype.kind == "i" else 0
    return out


class RolloutRecorder:
    """Collects one run of :func:`~safeopt.merge.sim.simulate` state by state (mutable; the loop's
    bookkeeping in one place).

    The loop may drop the episodes that have ended from its batch (:meth:`select`): every method then
    takes arrays over the episodes still in the batch, ``rows`` ((m,) indices into ``world``'s n) says
    which they are, and ``view`` is their world (``world.take(rows)``)."""

    def __init__(self, world, k: int) -> None:
        n, H = world.n, world.horizon
        self.world = self.view = world
        self.rows = np.arange(n)
        self.ego_x, self.ego_y = np.full((n, H + 1), np.nan), np.full((n, H + 1), np.nan)
        self.steps = np.zeros(n, int)
        self.outcome = np.full(n, "", dtype=object)
        self.reason = np.full(n, "", dtype=object)
        self.actions = {k_: np.full((n, H, 2), np.nan) for k_ in ("action_bc", "action_filter", "action")}
        self.status = np.full((n, H), -1, np.int8)
        self.modified = np.zeros((n, H), bool)
        self.saturated = np.zeros((n, H), bool)
        self.correction = np.zeros((n, H))
        # time-major (H + 1, n, k) while recording (each state's write is contiguous); the
        # rollout's (n, k, H + 1) arrays are made once at the end
        self.near = {f: (np.full((H + 1, n, k), -1) if f == "track" else np.zeros((H + 1, n, k), bool)
                         if f == "present" else np.zeros((H + 1, n, k))) for f in NEAR_FIELDS}
        self.role_track = {r: np.full((n, H + 1), -1) for r in ROLES}
        self.collided_track = np.full(n, -1)
        self.collided_step = np.full(n, -1)
        self.collided_from_behind = np.zeros(n, bool)
        self.human_collided = np.zeros(n, bool)
        K = world.k
        self.entry_state = np.full((n, K), -1)
        self.entry_distance = np.full((n, K), np.inf)
        self.entry_ttc = np.full((n, K), np.inf)
        self.driven = np.zeros((n, K), bool)
        self.world_saturated = np.zeros((n, K), int)
        self.ghost_frames = np.zeros(n, int)
        self.start_conflict = np.zeros(n, bool)

    def select(self, keep: np.ndarray, view) -> None:
        """The batch keeps only its episodes ``keep`` ((m,) indices into the current batch), whose world is
        ``view``."""
        self.rows, self.view = self.rows[keep], view

    def record_world(self, driven: np.ndarray, saturated: np.ndarray) -> None:
        """The world's IDM bookkeeping of the batch's episodes, (m, K): which vehicles were driven, and
        their saturated steps."""
        self.driven[self.rows], self.world_saturated[self.rows] = driven, saturated

    def record_entries(self, t: int, ego: VehicleBatch, veh: VehicleBatch) -> None:
        """First presence of every world vehicle, and the ego's distance to it then (computed for
        the new pairs only: a few of the n x K)."""
        new = veh.present & (self.entry_state[self.rows] < 0) & ego.present[:, None]
        if new.any():
            i, j = np.nonzero(new)
            a, b = ego.take(i), veh.at(i, j)
            g = self.rows[i]
            self.entry_distance[g, j] = box_distance(a, b)
            with np.errstate(over="ignore"):
                self.entry_ttc[g, j] = time_to_collision(a, b)
            self.entry_state[g, j] = t

    def check_ghosts(self, t: int, veh: VehicleBatch, plan: dict | None = None) -> None:
        """Count recorded frames at which a world vehicle's track sits on the human's own car. The
        question is one of identity, so in closed traffic the vehicles' planned (recorded) states are
        checked: an IDM-driven car may pass where the human was recorded, the simulated ego being
        elsewhere (``plan``: ``world.planned(t)`` if the caller has it already)."""
        w = self.view
        if t >= int(w.n_frames.max()):
            return
        hx, hy = w.human_x[:, t:t + 1], w.human_y[:, t:t + 1]
        if w.config.closed:
            plan = w.planned(t) if plan is None else plan
            veh = VehicleBatch(x=plan["x"], y=plan["y"], vx=plan["vx"], vy=plan["vy"], length=w.length,
                               width=w.width, present=plan["present"])
        with np.errstate(invalid="ignore"):
            on = veh.present & (np.abs(veh.x - hx) < GHOST_TOLERANCE_FT) & (np.abs(veh.y - hy) < GHOST_TOLERANCE_FT)
        self.ghost_frames[self.rows] += on.any(axis=1)

    def outcomes(self, t: int, ex, ey, hit, behind, active, *, human: bool) -> np.ndarray:
        """Record state t of the active episodes, end those resolved at t; returns the new active mask.

        ``hit`` (n, K): the ego met world vehicle j during the last frame; ``behind`` (n, K): vehicle
        j's front is behind the ego's."""
        g, w = self.rows, self.view
        self.ego_x[g[active], t], self.ego_y[g[active], t] = ex[active], ey[active]
        collided = active & hit.any(axis=1)
        if collided.any():
            j = np.argmax(hit, axis=1)
            rows = np.flatnonzero(collided & (self.collided_track[g] < 0))
            self.collided_track[g[rows]] = w.track[rows, j[rows]]
            self.collided_step[g[rows]] = t
        if human:
            self.human_collided[g] |= collided
            ends = [(active & (t >= w.n_frames - 1), "merged", "merged")]
        else:
            rows = np.arange(hit.shape[0])
            self.collided_from_behind[g] |= collided & behind[rows, np.argmax(hit, axis=1)]
            last_reason = "time_limit" if w.config.closed else "recording_end"
            ends = [(collided, "collided", "collision"), (ex < MERGE_X_FT, "merged", "merged"),
                    (ey >= GORE_Y_FT, "failed", "gore"), (t >= w.last, "unresolved", last_reason)]
        for mask, out, why in ends:
            end = active & mask
            self.outcome[g[end]], self.reason[g[end]], self.steps[g[end]] = out, why, t
            active = active & ~end
        return active

    def record_step(self, t: int, scene: Scene, cols, roles, active, *, a_bc, a_filter, a, status, modified,
                    correction, saturated) -> None:
        """The scene at state t (every episode running at t) and the action taken from it (the
        episodes still ``active`` after the outcome checks)."""
        act, g = active, self.rows[active]
        for key, val in (("action_bc", a_bc), ("action_filter", a_filter), ("action", a)):
            self.actions[key][g, t] = val[act]
        self.status[g, t], self.modified[g, t] = status[act], modified[act]
        self.correction[g, t], self.saturated[g, t] = correction[act], saturated[act]
        self.record_scene(t, scene, roles)

    def record_scene(self, t: int, scene: Scene, roles) -> None:
        """The filter's scene and the ego's roles at state t (every episode running at t)."""
        nb, g = scene.nearby, self.rows
        self.near["track"][t, g] = scene.track
        for f in ("x", "y", "vx", "vy", "length", "width", "present"):
            self.near[f][t, g] = getattr(nb, f)
        rows = np.arange(scene.n)
        shown = scene.ego.present
        for r in ROLES:
            j = roles[r]
            self.role_track[r][g, t] = np.where((j >= 0) & shown, self.view.track[rows, np.maximum(j, 0)], -1)

    def rollout(self, *, policy: str, filter: str, wall_seconds: float, traffic: str | None = None) -> Rollout:
        """The finished :class:`Rollout` (arrays cut at the last state any episode reached)."""
        w = self.world
        H1 = int(self.steps.max()) + 1
        steps = self.steps
        after = np.arange(H1)[None, :] > steps[:, None]
        ex, ey = self.ego_x[:, :H1].copy(), self.ego_y[:, :H1].copy()
        ex[after], ey[after] = np.nan, np.nan
        seen = (self.entry_state >= 0) & (self.entry_state <= steps[:, None])
        return Rollout(
            merge_ids=w.merge_ids, policy=policy, traffic=traffic or w.config.traffic, filter=filter,
            steps=steps.copy(), outcome=self.outcome.astype(str), reason=self.reason.astype(str),
            ego_x=ex, ego_y=ey, ego_length=w.ego_length, ego_width=w.ego_width,
            **{k: v[:, : max(H1 - 1, 1)] for k, v in self.actions.items()},
            status=self.status[:, : max(H1 - 1, 1)], modified=self.modified[:, : max(H1 - 1, 1)],
            saturated=self.saturated[:, : max(H1 - 1, 1)], correction=self.correction[:, : max(H1 - 1, 1)],
            near={f: _cut(a[:H1], after) for f, a in self.near.items()},
            role_track={r: a[:, :H1] for r, a in self.role_track.items()},
            collided_track=self.collided_track, collided_step=self.collided_step,
            collided_from_behind=self.collided_from_behind,
            human_collided=self.human_collided, world_track=w.track, world_kind=w.kind,
            entry_state=np.where(seen, self.entry_state, -1),
            entry_distance=np.where(seen, self.entry_distance, np.inf),
            entry_ttc=np.where(seen, self.entry_ttc, np.inf),
            boundary_entry=seen & (self.entry_state > 0), driven=self.driven & seen,
            ghost_frames=self.ghost_frames, start_conflict=self.start_conflict,
            human_x=w.human_x[:, :H1], human_y=w.human_y[:, :H1], wall_seconds=wall_seconds,
            world_saturated=np.where(seen, self.world_saturated, 0),
        )
