"""How the world's vehicles move from one state to the next, in both traffic modes.

- ``replay``: every vehicle takes its planned state (:meth:`~safeopt.merge.world.traffic.EpisodeWorld.planned`).
- ``closed``: a vehicle takes its planned state until it is **driven**, and from then on it drives by
  IDM (:mod:`safeopt.merge.world.idm`) with lane keeping. A vehicle becomes driven when its records
  are over (one past its records at state 0 is driven from state 0, on its lead-out,
  :mod:`safeopt.merge.world.past`), or when it **reacts**: its leader (the nearest vehicle ahead in
  its lane by lane occupancy: its box overlaps the car's laterally or reaches into the car's lane
  strip, :func:`~safeopt.merge.world.nearby.leaders`) is the ego or a driven vehicle, closer than
  IDM's desired gap. Lane keeping: a driven vehicle moves towards the centre of the lane it is in
  (:func:`~safeopt.merge.world.traffic.lane_centre`) by at most
  :data:`~safeopt.merge.world.traffic.LANE_KEEP_STEP_FT` per frame, so a merging car whose records
  stop on the lane line completes its lane change. The ego is a leader like any other vehicle, so a
  car that has the ego ahead of it sees it. A driven vehicle's desired speed is its speed when it
  became driven (at least 1 ft/s) unless :class:`IDMParams` fixes one.

States are dicts of (n, K) arrays ``x``, ``y``, ``vx``, ``vy`` (ft, ft/frame) and ``present``.
"""

from __future__ import annotations

import numpy as np

from safeopt.merge.scene import VehicleBatch
from safeopt.merge.world.idm import IDMParams, idm_step
from safeopt.merge.world.nearby import leaders
from safeopt.merge.world.traffic import EXIT_Y_FT, LANE_KEEP_STEP_FT, EpisodeWorld, lane_centre

__all__ = ["initial_state", "advance"]

_DT = 0.1


def initial_state(world: EpisodeWorld, plan: dict | None = None) -> dict[str, np.ndarray]:
    """The vehicles at state 0, with ``driven`` (n, K) and ``v0`` (n, K) desired speeds (ft/s): in
    closed traffic the vehicles past their records at state 0 (``world.start_past``, on their
    lead-outs) are driven from state 0 at their last recorded speed, every other one follows its
    plan; ``plan``: ``world.planned(0)`` if the caller has it already (it is not modified)."""
    p = world.planned(0) if plan is None else plan
    state = {k: p[k] for k in ("x", "y", "vx", "vy", "present")}
    state["driven"] = world.start_past.copy()
    state["v0"] = np.where(world.start_past, world.start_v0, 0.0)
    state["saturated"] = np.zeros(p["x"].shape, int)
    return state


def advance(world: EpisodeWorld, t: int, state: dict, ego: VehicleBatch, idm: IDMParams,
            plan: dict | None = None) -> dict:
    """The vehicles at state t + 1 from those at t (``state``) and the ego at t (see the module
    docstring). Episodes whose ego has ended (``ego.present`` False) only follow their plan.
    ``plan``: ``world.planned(t + 1)`` if the caller has it already (it is not modified)."""
    plan = world.planned(t + 1) if plan is None else plan
    live = np.flatnonzero(ego.present)
    closed = world.config.closed and live.size > 0
    # closed traffic overwrites the driven vehicles' states: copy the plan's arrays first
    nxt = {k: plan[k].copy() if closed else plan[k] for k in ("x", "y", "vx", "vy", "present")}
    nxt["driven"], nxt["v0"] = state["driven"].copy(), state["v0"].copy()
    nxt["saturated"] = state["saturated"].copy()
    if not closed:
        return nxt
    sub = _closed_step(world, t, {k: v[live] for k, v in state.items()}, {k: v[live] for k, v in plan.items()},
                       ego.take(live), idm, live)
    for k, v in sub.items():
        nxt[k][live] = v
    return nxt


def _closed_step(world: EpisodeWorld, t: int, state: dict, plan: dict, ego: VehicleBatch, idm: IDMParams,
                 rows_in_world: np.ndarray) -> dict:
    """:func:`advance` in closed traffic for the live episodes (every array restricted to them)."""
    nxt = {k: plan[k].copy() for k in ("x", "y", "vx", "vy", "present")}
    length, width_w = world.length[rows_in_world], world.width[rows_in_world]
    last = world.last[rows_in_world]
    n, K = state["x"].shape
    cat = {k: np.concatenate([state[k], getattr(ego, k)[:, None]], axis=1) for k in ("x", "y", "present")}
    length_all = np.concatenate([length, ego.length[:, None]], axis=1)
    width = np.concatenate([width_w, ego.width[:, None]], axis=1)
    vy = np.concatenate([state["vy"], ego.vy[:, None]], axis=1) / _DT
    lead, gap = leaders(cat["x"], cat["y"], length_all, width, cat["present"])
    lead, gap = lead[:, :K], gap[:, :K]
    rows = np.arange(n)[:, None]
    has = lead >= 0
    lj = np.maximum(lead, 0)
    v = state["vy"] / _DT
    v_lead = np.where(has, vy[rows, lj], v)
    driven_all = np.concatenate([state["driven"], np.ones((n, 1), bool)], axis=1)
    lead_moves_freely = has & driven_all[rows, lj]
    cur = state["present"]
    react = cur & lead_moves_freely & (gap < idm.desired_gap(np.maximum(v, 0.0), v - v_lead))
    newly = cur & ~state["driven"] & (react | ~plan["in_plan"])
    v0 = np.where(newly, np.maximum(v, 1.0) if idm.desired_speed_ft_s is None else idm.desired_speed_ft_s,
                  state["v0"])
    if idm.limits is not None:
        v0 = np.minimum(v0, idm.limits.max_speed)
    driven = state["driven"] | newly
    # IDM with lane keeping, held to the vehicle limits (idm_step), for the driven vehicles present
    d = np.flatnonzero((driven & cur).ravel())
    saturated = np.zeros(driven.shape, bool)
    if d.size:
        x, y = state["x"].ravel()[d], state["y"].ravel()[d]
        to_centre = np.clip(lane_centre(x) - x, -LANE_KEEP_STEP_FT, LANE_KEEP_STEP_FT)
        prev = np.stack([state["vx"].ravel()[d], state["vy"].ravel()[d]], axis=1)
        step, sat = idm_step(idm, prev, to_centre, v0.ravel()[d], np.where(has, gap, np.inf).ravel()[d],
                             v_lead.ravel()[d])
        np.put(saturated, d, sat)
        for k, base, s in (("x", x, step[:, 0]), ("y", y, step[:, 1]), ("vx", 0.0, step[:, 0]),
                           ("vy", 0.0, step[:, 1])):
            np.put(nxt[k], d, base + s)
    leave = nxt["y"] - length >= EXIT_Y_FT
    nxt["present"] = np.where(driven, cur & ~leave & (t + 1 <= last[:, None]), nxt["present"])
    nxt["driven"], nxt["v0"] = driven, v0
    nxt["saturated"] = state["saturated"] + saturated
    return nxt
