"""The closed loop over the world: policy -> optional safety filter -> vehicle limits -> everyone moves.

All episodes of a batch are stepped at once (numpy over the n merges; finished episodes are masked, and
dropped from the batch once a third of it has ended, where the filter can follow: :class:`ClosedLoop`).
The world (:mod:`safeopt.merge.world`) holds every vehicle near each merge as a track with an
identity; the ego replaces its own recorded car. At every state t, in this order:

1. outcome checks: **collided** (the ego's box meets any vehicle's box at some instant of the last
   frame, :func:`~safeopt.merge.geometry.swept_overlap`; a pair already overlapping at state 0, a
   recording artefact, is ignored until it first separates, and the episode is flagged
   ``start_conflict``), **merged** (ego Local_X < 57.15 ft), **failed** (the ego's front reached the
   gore, Local_Y 1344.5 ft, without merging), **unresolved** (the episode's last state: in
   ``replay`` the recording stops, in ``closed`` the time limit; reported apart, never as failed);
2. the scene (:class:`~safeopt.merge.scene.Scene`: the ego and up to ``scene_size`` vehicles within
   ``scene_radius_ft``, the target-lane front/back cars and the own-lane leader/follower always among
   them) and the BC features (front and back from the whole world) -> ``policy`` -> ``filter`` ->
   the nearest admissible motion (:mod:`safeopt.merge.world.limits`; steps where it differs from the
   filter's are ``saturated``) -> the ego moves;
3. the other vehicles move (:mod:`safeopt.merge.world.motion`: replayed, or closed-world IDM).

The simulator knows nothing of torch: ``policy`` is any callable ``features (n, 10) -> (n, 2)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from safeopt.errors import ModelError
from safeopt.merge.checks import check_filter_output, check_policy_actions, validate_filter, validate_policy
from safeopt.merge.features import ACC_LIMIT, ACC_WINDOW, bc_inputs
from safeopt.merge.geometry import FRAME_S, boxes_overlap, swept_overlap
from safeopt.merge.rollout import Rollout, RolloutRecorder
from safeopt.merge.scene import STATUS_PASSED, SafetyFilter, Scene, VehicleBatch, selector
from safeopt.merge.world.idm import IDMParams
from safeopt.merge.world.limits import VehicleLimits, admissible_step
from safeopt.merge.world.motion import advance, initial_state
from safeopt.merge.world.nearby import ego_roles, select_nearby
from safeopt.merge.world.traffic import LANE5_RIGHT_LINE_FT, EpisodeWorld

__all__ = ["SimConfig", "OUTCOMES", "ClosedLoop", "simulate", "human_rollout", "lane_of"]

#: Episode outcomes.
OUTCOMES: tuple[str, ...] = ("merged", "failed", "collided", "unresolved")


@dataclass(frozen=True)
class SimConfig:
    """Simulator options: ``limits`` (every policy's motion is held to them); ``scene_size`` and
    ``scene_radius_ft``: at most this many vehicles, within this box distance of the ego, are given to
    the filter (the role vehicles always); ``ramp_end_y_ft``: where :func:`lane_of` switches from lane
    7 (ramp) to 6 (auxiliary)."""

    limits: VehicleLimits = field(default_factory=VehicleLimits)
    scene_size: int = 8
    scene_radius_ft: float = 100.0
    ramp_end_y_ft: float = 640.0

    def __post_init__(self) -> None:
        if isinstance(self.scene_size, bool) or not isinstance(self.scene_size, (int, np.integer)) \
                or self.scene_size < 4:
            raise ModelError(f"SimConfig.scene_size must be an integer >= 4 (the four role vehicles), "
                             f"got {self.scene_size!r}")
        if not (np.isfinite(self.scene_radius_ft) and self.scene_radius_ft > 0):
            raise ModelError(f"SimConfig.scene_radius_ft must be a positive number, got {self.scene_radius_ft!r}")


def lane_of(x: np.ndarray, y: np.ndarray, *, ramp_end_y_ft: float = 640.0) -> np.ndarray:
    """(n,) approximate lane id from position: 5 left of the lane line at
    :data:`~safeopt.merge.world.traffic.LANE5_RIGHT_LINE_FT` (58.7 ft), else 7 before ``ramp_end_y_ft``
    (the on-ramp) and 6 after (the auxiliary lane)."""
    return np.where(np.asarray(x) < LANE5_RIGHT_LINE_FT, 5, np.where(np.asarray(y) < ramp_end_y_ft, 7, 6)).astype(int)


def _vehicles(world: EpisodeWorld, state: dict) -> VehicleBatch:
    return VehicleBatch(x=state["x"], y=state["y"], vx=state["vx"], vy=state["vy"], length=world.length,
                        width=world.width, present=state["present"])


def _scene(world: EpisodeWorld, ego: VehicleBatch, veh: VehicleBatch, active, t: int, config: SimConfig):
    """The filter's scene and the ego's roles (columns of the world) at state t."""
    roles = ego_roles(ego, veh)
    cols, dist = select_nearby(ego, veh, roles, k=config.scene_size, radius_ft=config.scene_radius_ft)
    n = world.n
    rows = np.arange(n)[:, None]
    c = np.maximum(cols, 0)
    shown = (cols >= 0) & active[:, None]
    nearby = VehicleBatch(x=veh.x[rows, c], y=veh.y[rows, c], vx=veh.vx[rows, c], vy=veh.vy[rows, c],
                          length=veh.length[rows, c], width=veh.width[rows, c], present=veh.present[rows, c] & shown)
    index = {}
    for role, j in roles.items():
        hit = (cols == j[:, None]) & (j[:, None] >= 0)
        index[role] = np.where(hit.any(axis=1) & active, np.argmax(hit, axis=1), -1)
    scene = Scene(ego=ego, nearby=nearby, track=np.where(shown, world.track[rows, c], -1),
                  front_index=index["front"], back_index=index["back"], leader_index=index["leader"],
                  follower_index=index["follower"], lane=lane_of(ego.x, ego.y, ramp_end_y_ft=config.ramp_end_y_ft),
                  frame=np.full(n, t))
    return scene, roles, cols, dist


def _hits(ego0: VehicleBatch, ego1: VehicleBatch, veh0: VehicleBatch, veh1: VehicleBatch, now: np.ndarray,
          ignore: np.ndarray) -> np.ndarray:
    """(n, K) the ego met vehicle j during the frame from veh0/ego0 to veh1/ego1: the swept check
    (:func:`~safeopt.merge.geometry.swept_overlap`) where j was present at both ends, the overlap
    ``now`` where it just appeared; never where ``ignore`` (a start conflict) or j is gone. The swept
    check runs on those pairs only (a few of the n x K)."""
    was = veh0.present
    hit = now & ~was
    i, j = np.nonzero(was & veh1.present & ~ignore & ego0.present[:, None])
    if i.size:
        hit[i, j] = swept_overlap(ego0.take(i), ego1.take(i), veh0.at(i, j), veh1.at(i, j))
    return hit & ~ignore & veh1.present


def _without_ended(scene: Scene, active: np.ndarray) -> Scene:
    """``scene`` with no nearby vehicle (and no role) in the episodes that are not ``active``."""
    nb = scene.nearby
    gone = ~active
    if not gone.any():
        return scene
    nearby = VehicleBatch(x=nb.x, y=nb.y, vx=nb.vx, vy=nb.vy, length=nb.length, width=nb.width,
                          present=nb.present & active[:, None])
    roles = {r: np.where(active, getattr(scene, r), -1) for r in
             ("front_index", "back_index", "leader_index", "follower_index")}
    return Scene(ego=scene.ego, nearby=nearby, track=np.where(active[:, None], scene.track, -1), lane=scene.lane,
                 frame=scene.frame, **roles)


def _features(ego, veh, roles, speed_hist, acc_src, t):
    """(n, 10) BC inputs at state t (front and back cars from the whole world)."""
    past = speed_hist[:, t - ACC_WINDOW] if t >= ACC_WINDOW else speed_hist[:, 0]
    acc = np.clip((speed_hist[:, t] - past) / (FRAME_S * ACC_WINDOW), -ACC_LIMIT, ACC_LIMIT)
    f, b = veh.gather(roles["front"]), veh.gather(roles["back"])
    back_acc = np.take_along_axis(acc_src, np.maximum(roles["back"], 0)[:, None], axis=1)[:, 0]
    return bc_inputs(x=ego.x, y=ego.y, speed=speed_hist[:, t], acc=acc, back_x=b.x, back_y=b.y,
                          back_acc=back_acc, back_present=b.present, front_x=f.x, front_rear_y=f.rear,
                          front_present=f.present)


class ClosedLoop:
    """The loop of the module docstring, one state at a time: the single step shared by
    :func:`simulate` (all episodes at once) and :class:`safeopt.envs.merge_env.MergeEnv` (one episode).

    :meth:`observe` runs the outcome checks at the current state t and returns the filter's scene,
    the (n, 10) BC features and the (n,) mask of episodes still running; :meth:`apply` takes the
    decision for state t (the filter's action, the policy's, status, modified, correction; each over
    the n episodes, ft/frame), holds it to the vehicle limits, records it and moves everyone to t + 1.
    ``done`` is set once no episode runs (or the horizon is reached); ``rec`` is the recorder.

    ``compact``: once at least a third of the batch's episodes have ended, :meth:`observe` drops them from
    the batch (the world, the vehicles' states, the recorder's rows; ``on_select(keep)`` is called with the
    (m,) indices kept, e.g. a filter's ``select``), so that later steps cost what the running episodes
    cost. ``rows`` ((m,) indices into ``world``'s n) are the episodes in the batch; every array that
    :meth:`observe` returns and :meth:`apply` takes is over them. An episode's result does not depend on
    its batch, so compacting changes none (tests compare)."""

    #: The share of the batch's episodes that must have ended before they leave it (``compact``).
    ENDED_SHARE = 1.0 / 3.0

    def __init__(self, world: EpisodeWorld, *, config: SimConfig, idm: IDMParams, human: bool,
                 compact: bool = False, on_select: Callable[[np.ndarray], None] | None = None) -> None:
        n, H = world.n, world.horizon
        self.world, self.config, self.idm, self.human = world, config, idm, human
        self.compact, self.on_select = compact, on_select
        self.rows = np.arange(n)
        self.rec = RolloutRecorder(world, config.scene_size)
        self.plan = world.planned(0)  # the vehicles' planned states at t (advance and the ghost check share it)
        self.state = initial_state(world, self.plan)
        self.ex, self.ey = world.ego_x0.copy(), world.ego_y0.copy()
        self.prev = np.stack([np.nan_to_num(world.human_x[:, 1] - world.human_x[:, 0]), world.ego_speed0 * FRAME_S],
                             axis=1)
        self.speed = np.zeros((n, H + 1))
        self.speed[:, 0] = world.ego_speed0
        self.active = np.ones(n, bool)
        self.ignore = None
        self.last_ego = self.last_veh = None
        self.prev_vy = self.state["vy"].copy()
        self.t = 0
        self.done = False
        self._seen = None

    def observe(self) -> tuple[Scene, np.ndarray, np.ndarray]:
        """Outcome checks at state t, then ``(scene, features, active)`` (``done`` when none runs)."""
        if self.compact and int((~self.active).sum()) >= self.ENDED_SHARE * self.active.size and self.active.any():
            self._select(np.flatnonzero(self.active))
        t, world, rec = self.t, self.world, self.rec
        ex, ey, active = self.ex, self.ey, self.active
        ego = VehicleBatch(x=ex, y=ey, vx=self.prev[:, 0], vy=self.prev[:, 1], length=world.ego_length,
                           width=world.ego_width, present=active.copy())
        veh = _vehicles(world, self.state)
        now = np.zeros(veh.x.shape, bool)
        i, j = np.nonzero(veh.present & ego.present[:, None])
        now[i, j] = boxes_overlap(ego.take(i), veh.at(i, j))
        if t == 0:
            self.ignore = now.copy()
            rec.start_conflict[:] = now.any(axis=1)
            hit = np.zeros_like(now)
        else:
            hit = _hits(self.last_ego, ego, self.last_veh, veh, now, self.ignore)
            self.ignore &= now
        rec.record_entries(t, ego, veh)
        rec.check_ghosts(t, veh, self.plan)
        active = self.active = rec.outcomes(t, ex, ey, hit, veh.y < ey[:, None], active, human=self.human)
        self.done = not active.any()
        # the scene at t is recorded for every episode running at t (its last state included); the
        # filter sees no vehicle in episodes that have just ended (their action is discarded)
        shown, roles, cols, dist = _scene(world, ego, veh, ego.present, t, self.config)
        scene = _without_ended(shown, active)
        acc_src = np.clip((self.state["vy"] - self.prev_vy) / FRAME_S**2, -ACC_LIMIT, ACC_LIMIT)
        feats = _features(ego, veh, roles, self.speed, acc_src, t)
        self._seen = (ego, veh, shown, roles, cols)
        if self.done:  # the last episodes ended at t: their last scene counts, as in a larger batch
            rec.record_scene(t, shown, roles)
        return scene, feats, active

    def _select(self, keep: np.ndarray) -> None:
        """Keep only the episodes ``keep`` (indices into the batch) in the batch."""
        self.rec.record_world(self.state["driven"], self.state["saturated"])  # the dropped ones' final counts
        self.world = self.world.take(keep)
        self.rows = self.rows[keep]
        self.rec.select(keep, self.world)
        self.plan = {k: v[keep] for k, v in self.plan.items()}
        self.state = {k: (None if v is None else v[keep]) for k, v in self.state.items()}
        for name in ("ex", "ey", "prev", "speed", "active", "ignore", "prev_vy"):
            setattr(self, name, getattr(self, name)[keep])
        self.last_ego, self.last_veh = self.last_ego.take(keep), self.last_veh.take(keep)
        if self.on_select is not None:
            self.on_select(keep)

    def apply(self, a_f, a_bc, status, modified, correction) -> None:
        """Hold the decision for state t to the limits, record it, and move everyone to state t + 1."""
        t, active = self.t, self.active
        ego, veh, shown, roles, cols = self._seen
        a, saturated = (a_f, np.zeros(self.world.n, bool)) if self.human else \
            admissible_step(self.prev, a_f, self.config.limits)
        self.rec.record_step(t, shown, cols, roles, active, a_bc=a_bc, a_filter=a_f, a=a, status=status,
                             modified=modified, correction=correction, saturated=saturated)
        if t + 1 > self.world.horizon:
            self.done = True
            return
        self.last_ego, self.last_veh = ego, veh
        self.prev_vy = self.state["vy"]
        counted, driven = self.state["saturated"], self.state["driven"]
        self.plan = self.world.planned(t + 1)
        self.state = advance(self.world, t, self.state, ego, self.idm, self.plan)
        # the world's saturated steps and driven vehicles count while the episode runs (an episode that
        # ended at t is moved on with the batch but would not be alone)
        self.state["saturated"] = np.where(active[:, None], self.state["saturated"], counted)
        self.state["driven"] = np.where(active[:, None], self.state["driven"], driven)
        self.ex = np.where(active, self.ex + a[:, 0], self.ex)
        self.ey = np.where(active, self.ey + a[:, 1], self.ey)
        self.prev = np.where(active[:, None], a, self.prev)
        self.speed[:, t + 1] = np.where(active, np.hypot(a[:, 0], a[:, 1]) / FRAME_S, self.speed[:, t])
        self.t = t + 1

    def finish(self) -> RolloutRecorder:
        """The recorder, with the world's IDM bookkeeping copied in (call once the loop is done)."""
        self.rec.record_world(self.state["driven"], self.state["saturated"])
        return self.rec


def _run(world: EpisodeWorld, act: Callable, *, config: SimConfig, idm: IDMParams, human: bool,
         progress: bool, label: str, on_select: Callable | None = None, compact: bool = False) -> RolloutRecorder:
    """The loop of the module docstring; ``act(t, scene, features, active) -> (a, a_bc, status,
    modified, correction)`` decides the ego's displacement (before the limits), over the episodes in the
    batch (``compact``: the loop drops ended ones, calling ``on_select``; see :class:`ClosedLoop`)."""
    loop = ClosedLoop(world, config=config, idm=idm, human=human, compact=compact, on_select=on_select)
    states = range(world.horizon + 1)
    if progress:
        from safeopt.progress import progress as report

        print(f"{label}: {world.n} episodes, at most {world.horizon} steps", flush=True)
        states = report(states, desc=label, unit="step")
    for t in states:
        scene, feats, active = loop.observe()
        if loop.done:
            break
        loop.apply(*act(t, scene, feats, active))
        if loop.done:
            break
    return loop.finish()


def simulate(world: EpisodeWorld, policy: Callable[[np.ndarray], np.ndarray], *,
             safety_filter: SafetyFilter | None = None, config: SimConfig = SimConfig(),
             progress: bool = False, name: str | None = None) -> Rollout:
    """Run ``policy`` (optionally through ``safety_filter``) on every episode of ``world`` at once; see
    the module docstring. ``policy``: ``features (n, 10) -> (n, 2)`` ft/frame."""
    t_start = time.perf_counter()
    validate_policy(policy)
    if safety_filter is not None:
        validate_filter(safety_filter)
        safety_filter.reset(world.n)

    def act(t, scene, feats, active):
        n = scene.n
        a_bc = check_policy_actions(policy(feats), n)
        if safety_filter is None:
            return a_bc, a_bc, np.full(n, STATUS_PASSED, np.int8), np.zeros(n, bool), np.zeros(n)
        fo = check_filter_output(safety_filter(scene, a_bc), n)
        return fo.action, a_bc, fo.status, fo.modified, fo.correction

    label = name or getattr(policy, "name", "policy")
    # the ended episodes leave the batch where the filter can follow them (its select; see selector)
    select = None if safety_filter is None else selector(safety_filter)
    compact = safety_filter is None or select is not None
    # every product in the loop is small (n x 64 at most): BLAS threads only contend with each other
    with threadpool_limits(limits=1, user_api="blas"):
        rec = _run(world, act, config=config, idm=world.config.idm, human=False, progress=progress, label=label,
                   on_select=select, compact=compact)
    return rec.rollout(policy=label, filter="" if safety_filter is None else safety_filter.name,
                       wall_seconds=time.perf_counter() - t_start)


def human_rollout(world: EpisodeWorld, *, config: SimConfig = SimConfig()) -> Rollout:
    """The recorded human merges in :class:`Rollout` form, in ``world``'s traffic (``replay`` for the
    thesis's human row): the ego follows its recorded positions (no limits applied); every outcome
    is "merged" (each recorded merge completed one frame after its last row), and overlaps with other
    vehicles are reported by the metrics as they are, without ending the episode."""
    if world.config.closed:
        raise ModelError("the human row replays the recording: build its world with WorldConfig(traffic='replay')")
    hx, hy = world.human_x, world.human_y

    def act(t, scene, feats, active):
        n = world.n
        nxt = t + 1 if t + 1 < hx.shape[1] else t
        a = np.stack([np.nan_to_num(hx[:, nxt] - hx[:, t]), np.nan_to_num(hy[:, nxt] - hy[:, t])], axis=1)
        return a, a, np.full(n, STATUS_PASSED, np.int8), np.zeros(n, bool), np.zeros(n)

    rec = _run(world, act, config=config, idm=world.config.idm, human=True, progress=False, label="human")
    return rec.rollout(policy="human", filter="", wall_seconds=0.0, traffic="recorded")

