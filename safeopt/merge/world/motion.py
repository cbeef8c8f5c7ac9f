"""How the world's vehicles move from one state to the next, in both traffic modes.

- ``replay``: every vehicle takes its planned state (:meth:`~safeopt.merge.world.traffic.EpisodeWorld.planned`).
- ``closed``: a vehicle takes its planned state until it is **driven**, and from then on it drives by
  IDM (:mod:`safeopt.merge.world.idm`) with lane keeping. Its plan runs past its records on its
  **lead-out** (:mod:`safeopt.merge.world.past`), planned within the vehicle limits, and a car whose
  lead-out ends leaves there (past the study area, or its lead-out was dropped: the recording shows no
  room for it); one past its records at state 0 starts on its lead-out. A vehicle becomes driven when
  its plan ends otherwise (a synthetic car at the end of its run), or when it **reacts**: its leader (the
  nearest vehicle ahead in its lane by lane occupancy: its box overlaps the car's laterally or reaches
  into the car's lane strip, :func:`~safeopt.merge.world.nearby.leaders`) is the ego or a driven
  vehicle, closer than IDM's desired gap, **and closer than the recording puts it**: a driven leader
  that is itself still on its records (it reacted) and whose rear is no nearer than its recorded rear,
  or the ego no nearer than its human's recorded rear while the human's recording runs, leaves the car
  as the recording had it (congested drivers keep gaps far below IDM's desired one; reacting to that alone
  turned the lane behind one reacting car into a model-driven queue). Lane keeping
  (:func:`~safeopt.merge.world.traffic.lane_keeping`): a driven
  vehicle moves towards the centre of the lane it is in by at most
  :data:`~safeopt.merge.world.traffic.LANE_KEEP_STEP_FT` per frame, or towards the centre of the lane
  it is changing into where it moves away from its own lane's centre, so a merging car whose records
  stop on the lane line, or a target-lane car leaving for the auxiliary lane, completes its lane
  change. The ego is a leader like any other vehicle, so a
  car that has the ego ahead of it sees it. The driven vehicles follow the ACC model (IIDM + CAH,
  :mod:`~safeopt.merge.world.idm`) with the free-road desired speed ``IDMParams.v0`` and their leader's
  acceleration over the last frame (the ego's included; 0 at state 0).

States are dicts of (n, K) arrays ``x``, ``y``, ``vx``, ``vy`` (ft, ft/frame) and ``present``, with
the plan of the same state: ``plan_y`` (ft) and ``in_plan``.
"""

from __future__ import annotations

import numpy as np

from safeopt.merge.scene import VehicleBatch
from safeopt.merge.world.idm import IDMParams, idm_step
from safeopt.merge.world.nearby import leaders
from safeopt.merge.world.past import leaves_at_end
from safeopt.merge.world.traffic import EXIT_Y_FT, EpisodeWorld, lane_keeping

__all__ = ["initial_state", "advance"]

_DT = 0.1
#: A reacting leader within this distance of its recorded rear counts as on its records, ft.
_ON_RECORD_FT = 1e-6


def initial_state(world: EpisodeWorld, plan: dict | None = None) -> dict[str, np.ndarray]:
    """The vehicles at state 0, with ``driven`` (n, K) False: every vehicle follows its plan (in closed
    traffic those past their records at state 0, ``world.start_past``, follow their lead-outs);
    ``vy_prev`` (n, K) and ``ego_vy`` (n,) the displacements into the previous state (ft/frame; at
    state 0 the current ones: no acceleration), from which the leaders' accelerations come; ``plan``:
    ``world.planned(0)`` if the caller has it already (it is not modified)."""
    p = world.planned(0) if plan is None else plan
    state = {k: p[k] for k in ("x", "y", "vx", "vy", "present", "in_plan")}
    state["plan_y"] = p["y"]
    state["driven"] = np.zeros(p["x"].shape, bool)
    state["saturated"] = np.zeros(p["x"].shape, int)
    state["vy_prev"] = p["vy"]
    state["ego_vy"] = None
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
    nxt["driven"] = state["driven"].copy()
    nxt["saturated"] = state["saturated"].copy()
    nxt["vy_prev"] = state["vy"]
    nxt["plan_y"], nxt["in_plan"] = plan["y"], plan["in_plan"]
    nxt["ego_vy"] = np.asarray(ego.vy, float).copy()
    if not closed:
        return nxt
    ego_vy_prev = ego.vy if state["ego_vy"] is None else state["ego_vy"]
    ego_acc = (np.asarray(ego.vy, float) - ego_vy_prev)[live] / _DT**2
    now = {k: state[k][live] for k in ("x", "y", "vx", "vy", "present", "driven", "saturated", "vy_prev", "plan_y",
                                        "in_plan")}
    sub = _closed_step(world, t, now, {k: v[live] for k, v in plan.items()}, ego.take(live), ego_acc, idm, live)
    for k, v in sub.items():
        nxt[k][live] = v
    return nxt


def _as_recorded(state: dict, lead: np.ndarray, gap: np.ndarray, length: np.ndarray, ego_y: np.ndarray,
                 ego_length: np.ndarray) -> np.ndarray:
    """(n, K) the car's leader (``lead``, a column of the world's K, or K for the ego) is no closer than the
    recording puts it: ``gap`` (ft) at least the gap from the car to the leader's recorded rear, where
    the leader is a world vehicle on its plan or the ego while the human's recording runs (``ego_y`` (n,),
    the human's recorded front at this state, NaN past it; ``ego_length`` (n,)). Such a car keeps its
    records (see the module docstring)."""
    n, K = state["y"].shape
    rows = np.arange(n)[:, None]
    j = np.clip(lead, 0, K - 1)
    planned_rear = np.where(lead == K, (ego_y - ego_length)[:, None], state["plan_y"][rows, j] - length[rows, j])
    planned = np.where(lead == K, np.isfinite(ego_y)[:, None], state["in_plan"][rows, j]) & (lead >= 0)
    with np.errstate(invalid="ignore"):
        planned_gap = planned_rear - state["y"]
        # to within _ON_RECORD_FT: a leader on its records to the rounding of a batch keeps the same answer
        return planned & (planned_gap > 0.0) & (gap >= planned_gap - _ON_RECORD_FT)


def _closed_step(world: EpisodeWorld, t: int, state: dict, plan: dict, ego: VehicleBatch, ego_acc: np.ndarray,
                 idm: IDMParams, rows_in_world: np.ndarray) -> dict:
    """:func:`advance` in closed traffic for the live episodes (every array restricted to them; ``ego_acc``
    (n,) the ego's longitudinal acceleration into state t, ft/s^2)."""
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
    acc = np.concatenate([(state["vy"] - state["vy_prev"]) / _DT**2, ego_acc[:, None]], axis=1)
    a_lead = np.where(has, acc[rows, lj], 0.0)
    driven_all = np.concatenate([state["driven"], np.ones((n, 1), bool)], axis=1)
    lead_moves_freely = has & driven_all[rows, lj]
    cur = state["present"]
    react = cur & lead_moves_freely & (gap < idm.desired_gap(np.maximum(v, 0.0), v - v_lead)) & \
        ~_as_recorded(state, lead, gap, length, world.human_y[rows_in_world, t], ego.length)
    # a car whose plan ends becomes driven, unless it leaves where its lead-out ends (past the study area,
    # or the lead-out was dropped: past.py); a lead-out is planned within the vehicle limits from the
    # displacement into the last record, which is the state's, so a car on its plan needs no check
    ended = ~plan["in_plan"] & ~leaves_at_end(world.out_end[rows_in_world])
    newly = cur & ~state["driven"] & (react | ended)
    driven = state["driven"] | newly
    # IDM with lane keeping, held to the vehicle limits (idm_step), for the driven vehicles present
    d = np.flatnonzero((driven & cur).ravel())
    saturated = np.zeros(driven.shape, bool)
    if d.size:
        x, y = state["x"].ravel()[d], state["y"].ravel()[d]
        to_centre = lane_keeping(x, state["vx"].ravel()[d])
        prev = np.stack([state["vx"].ravel()[d], state["vy"].ravel()[d]], axis=1)
        step, sat = idm_step(idm, prev, to_centre, np.full(d.size, idm.v0), np.where(has, gap, np.inf).ravel()[d],
                             v_lead.ravel()[d], a_lead=a_lead.ravel()[d])
        np.put(saturated, d, sat)
        for k, base, s in (("x", x, step[:, 0]), ("y", y, step[:, 1]), ("vx", 0.0, step[:, 0]),
                           ("vy", 0.0, step[:, 1])):
            np.put(nxt[k], d, base + s)
    leave = nxt["y"] - length >= EXIT_Y_FT
    nxt["present"] = np.where(driven, cur & ~leave & (t + 1 <= last[:, None]), nxt["present"])
    nxt["driven"] = driven
    nxt["saturated"] = state["saturated"] + saturated
    return nxt
