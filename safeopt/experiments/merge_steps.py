"""The steps of the merge experiment (:mod:`safeopt.experiments.merge`) that are not the comparison
itself: the data, the policy (the BC network, trained or reused, or the user's own), the filters, the
QP filters' goals, the synthetic-traffic comparison and the notes of ``summary.md``.

Each step computes and returns; none writes a file (the network is handed back as an artefact of the
report). ``log`` is where a step's progress lines go (``print`` on the command line).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from safeopt.errors import DataError, ModelError

__all__ = ["MergeData", "PolicyChoice", "load_data", "train_or_load", "bc_artefact", "choose_policy",
           "make_filters", "user_policy", "goal_tables", "fill_tables", "merge_notes", "QP_FILTERS"]

#: The QP filters whose goals summary.md and goals.csv check (against the rule-based filter where it runs).
QP_FILTERS = ("qp", "qp-assist", "qp-merge")

Log = Callable[[str], None]


@dataclass(frozen=True, eq=False)
class MergeData:
    """The merges read (``merges``), those simulated (``simulated``), the folder and its checksums."""

    folder: Path
    merges: list
    simulated: list
    checksums: dict


def load_data(data: Path | None, *, quick: bool, max_merges: int | None, merge_id: str | None,
              log: Log) -> MergeData:
    """Find and read the merges (:func:`~safeopt.merge.data.locate_data`); pick the simulated ones:
    every 2nd with ``quick``, then ``max_merges`` spread over the three files."""
    from safeopt.merge.data import data_checksums, load_merges, locate_data

    folder = locate_data(data)
    log(f"data: reading and checking {folder}")
    merges = load_merges(folder)
    checksums = data_checksums(folder)
    log(f"data: {len(merges)} merges from {folder}")
    sim = merges[::2] if quick else merges
    if max_merges is not None:
        step = max(1, len(sim) // max_merges)
        sim = sim[::step][:max_merges]
    if merge_id is not None and merge_id not in {m.merge_id for m in sim}:
        raise DataError(f"--merge-id {merge_id!r} is not among the simulated merges (e.g. {sim[0].merge_id!r})")
    return MergeData(folder=folder, merges=merges, simulated=sim, checksums=checksums)


def train_or_load(merges, config, *, retrain: bool, checksums: dict, progress: bool, previous: Path | None = None,
                  log: Log = print):
    """The network saved in ``previous`` (an earlier run's folder) if its config and data checksums
    match ``config`` and ``checksums``, else a newly trained one (:func:`~safeopt.merge.bc.train_bc`)."""
    from safeopt.merge.bc import CONFIG_FILE, load_bc, train_bc

    if not retrain and previous is not None and (previous / CONFIG_FILE).is_file():
        try:
            cached = load_bc(previous)
            meta = json.loads((previous / CONFIG_FILE).read_text())
            if cached.config == config and meta.get("data_checksums") == checksums:
                log(f"BC network: loaded from {previous} (same config and data)")
                return cached
        except (DataError, OSError, ValueError) as exc:
            log(f"BC network: cached copy unusable ({exc}); training again")
    log(f"BC network: training ({config.epochs} epochs at most, patience {config.patience})")
    result = train_bc(merges, config, progress=progress)
    ran = len(result.history["train_loss"])
    log(f"BC network: trained in {result.train_seconds:.1f} s (best epoch {result.best_epoch}; stopped after "
        f"{ran} of {config.epochs} epochs, patience {config.patience})")
    return result


def bc_artefact(bc, checksums: dict) -> Callable[[Path], None]:
    """The report artefact that saves ``bc`` (``bc_state.pt`` + ``bc_config.json``) into a folder."""
    from safeopt.merge.bc import save_bc

    return lambda folder: save_bc(bc, folder, data_checksums=checksums)


@dataclass(frozen=True, eq=False)
class PolicyChoice:
    """The policy that runs: ``policy`` (features (n, 10) -> ft/frame (n, 2)) named ``name``; the
    by-merge ``split``; ``bc`` the network (None for a user's policy), ``errors`` its RMSEs, ``epochs``
    its training epochs (0 for a user's policy)."""

    policy: Callable
    name: str
    split: object
    bc: object | None
    errors: dict | None
    epochs: int


def choose_policy(merges, *, policy_spec: str | None, epochs: int, seed: int, retrain: bool, checksums: dict,
                  progress: bool, previous: Path | None, log: Log) -> PolicyChoice:
    """The user's policy (``policy_spec``, 'module:name'; the split by ``seed``) or the BC network."""
    from safeopt.merge.bc import BCConfig, split_by_merge

    if policy_spec:
        policy, name = user_policy(policy_spec)
        log(f"policy: {name} ({policy_spec}); no BC training")
        return PolicyChoice(policy, name, split_by_merge([m.merge_id for m in merges], seed=seed), None, None, 0)
    log("BC network: looking for a saved one that matches")
    bc = train_or_load(merges, BCConfig(epochs=epochs, seed=seed), retrain=retrain, checksums=checksums,
                       progress=progress, previous=previous, log=log)
    for side in ("train", "validation", "test"):
        e = bc.errors[side]
        log(f"  {side:10s} RMSE step_x {e['step_x']['rmse']:.4f}, step_y {e['step_y']['rmse']:.4f} ft/frame")
    return PolicyChoice(bc.policy, "bc", bc.split, bc, bc.errors, epochs)


def make_filters(specs: Sequence[str]) -> dict:
    """name -> a fresh filter for each spec (registered name or 'module:Factory'), in order, once each."""
    from safeopt.merge.filters.registry import FILTERS, make_filter

    filters = {}
    for spec in specs:
        flt = make_filter(spec)
        name = spec if spec in FILTERS else str(getattr(flt, "name", spec.split(":")[-1]))
        if name in filters:
            if spec in FILTERS:
                continue
            raise ModelError(f"two safety filters are named {name!r} ({spec}); give each filter its own name")
        filters[name] = flt
    return filters


def user_policy(spec: str):
    """(policy, name) for ``--policy module:name``: the callable itself, or an instance of a class."""
    from safeopt.merge.checks import validate_policy
    from safeopt.merge.filters.registry import resolve

    obj = resolve(spec, what="policy")
    if isinstance(obj, type):
        try:
            obj = obj()
        except TypeError as exc:
            raise ModelError(f"the policy class {spec!r} must be callable with no argument ({exc})") from exc
    if not callable(obj):
        raise ModelError(f"the policy {spec!r} is not callable; give a function features (n, 10) -> (n, 2)")
    validate_policy(obj)
    name = str(getattr(obj, "name", None) or spec.split(":")[-1])
    return obj, name


def goal_tables(episodes: pd.DataFrame, *, filters: Sequence[str], traffic: str, pname: str, figures: bool):
    """The QP filters' goals against the rule-based filter: ``(tables, markdown or None, a missed merge
    or None, the QP filters checked)``; ``tables`` holds goals.csv and goal_misses.csv (if any QP filter)."""
    from safeopt.merge import goals as goal_report

    checked = [f for f in QP_FILTERS if f in filters]
    if not checked:
        return {}, None, None, checked
    rule = f"{pname}+rule"
    goals = pd.concat([goal_report.filter_goals(episodes, qp=f"{pname}+{f}", rule=rule).assign(policy=f"{pname}+{f}")
                       for f in checked], ignore_index=True)
    misses = pd.concat([goal_report.goal_misses(episodes, qp=f"{pname}+{f}", rule=rule).assign(policy=f"{pname}+{f}")
                        for f in checked], ignore_index=True)
    missed = goal_report.pick_missed_merge(episodes, policy=f"{pname}+{checked[0]}", traffic=traffic, rule=rule)
    fig_name = None if (missed is None or not figures) else f"missed_{missed.replace(':', '_')}.png"
    md = "\n".join(goal_report.goals_markdown(episodes, qp=f"{pname}+{f}", rule=rule,
                                              figure=fig_name if i == 0 else None) for i, f in enumerate(checked))
    return {"goals.csv": goals, "goal_misses.csv": misses}, md, missed, checked


def fill_tables(config, data: MergeData, choice: PolicyChoice, filters: dict, world, res, log=print):
    """The closed world's lane-5 density audit and, with the fill on, closed traffic with the fill off and
    per fill seed: ``(tables, markdown, density figure maker, note or None)``; ``tables`` holds
    lane5_density.csv and, with the fill on, traffic_fill.csv."""
    from dataclasses import replace

    from safeopt.experiments.comparison import fill_comparison
    from safeopt.merge import world_report
    from safeopt.merge.world.density import density_figure, density_table, episode_density
    from safeopt.merge.world.fill import cached_fill
    from safeopt.merge.world.traffic import episode_world
    from safeopt.progress import heartbeat

    merges = data.merges
    fill_on = config.traffic_fill != "none"
    log("density audit: the closed episodes of every merge, fill off" + (" and on" if fill_on else ""))
    with heartbeat("density audit", enabled=config.progress):
        off = cached_fill(res.tracks, merges, "none", idm=world.idm)
        on = None if not fill_on else cached_fill(res.tracks, merges, config.traffic_fill,
                                                  seed=config.fill_seeds[0], idm=world.idm)
        closed = replace(world, traffic="closed")
        ep_off = episode_density(episode_world(res.tracks, merges, replace(closed, fill="none")))
        ep_on = None if on is None else episode_density(episode_world(res.tracks, merges, closed))
    density = density_table(off, merges, on, episodes_off=ep_off, episodes_on=ep_on)
    tables = {"lane5_density.csv": density}
    blocks = [world_report.lane5_density_markdown(density, figure="lane5_density.png" if config.figures else None)]
    note = None
    if on is not None:
        log("closed traffic with the fill off" + (f" and fill seeds {list(config.fill_seeds[1:])}"
                                                   if len(config.fill_seeds) > 1 else ""))
        fills = fill_comparison(merges, choice.policy, test_ids=choice.split.test, filters=filters, world=world,
                                seeds=config.fill_seeds, simulate_ids=[m.merge_id for m in data.simulated], done=res,
                                progress=config.progress)
        tables["traffic_fill.csv"] = fills
        blocks.append(world_report.traffic_fill_markdown(fills))
        note = (f"closed traffic: synthetic lane-5 fill '{config.traffic_fill}' (fill seed {config.fill_seeds[0]} "
                "in the main tables; the fill seeds are the synthetic traffic's own, the split and training "
                f"keep seed {config.seed}); synthetic vehicles are flagged near*_synthetic in trajectories.csv.")
    return tables, "\n\n".join(blocks), (lambda: density_figure(off, merges, on, episodes_off=ep_off,
                                                                  episodes_on=ep_on)), note


def merge_notes(config, *, n_simulated: int, n_merges: int, n_test: int, epochs: int, pname: str) -> list[str]:
    """The notes of ``summary.md``: what ran, and how every outcome and metric is defined."""
    from safeopt.merge.filters.rule import RuleFilterParams
    from safeopt.merge.metrics import DRAC_CONFLICT_FT_S2, UNSAFE_DISTANCE_FT, UNSAFE_TTC_S
    from safeopt.merge.world.idm import IDMParams

    rule = RuleFilterParams()  # the rule filter's parameters (make_filter("rule") uses these defaults)
    return [
        f"{n_simulated} merges simulated" + (" (a subset: --quick or --max-merges)" if n_simulated < n_merges else "")
        + (f"; {epochs} epochs" if epochs else f"; policy {pname} ({config.policy})")
        + f"; {n_test} of them are held-out test merges (split by merge, seed {config.seed}).",
        "merged: ego front centre left of Local_X 57.15 ft; failed: reached the gore (Local_Y 1344.5 ft) unmerged; "
        f"unresolved: the replayed recording stopped ({config.extra_frames} frames past the human's) or the closed "
        f"world's time limit ({config.closed_frames} frames past it) came first, reported apart, never as failed; "
        "collided: the ego's box met another vehicle's at some instant of a frame (continuous check, every "
        "vehicle of the world, hits from behind included: collided_from_behind).",
        "the world: every vehicle of the files as one track with one size (merging cars from their own rows, "
        "target-lane cars linked across frames and merges; 15 ft x 6 ft where the files give no size); the ego "
        "replaces its own car, which is never an obstacle. Filters see up to 8 vehicles within 100 ft.",
        "vehicle limits: every policy's motion is the nearest admissible one (docs/merging.md); saturated_steps "
        "counts the steps where that changed the filter's action.",
        f"unsafe_distance: closest-point distance to any car < {UNSAFE_DISTANCE_FT} ft at some frame; "
        f"unsafe_ttc: constant-velocity TTC < {UNSAFE_TTC_S} s (only pairs whose boxes would overlap in both axes "
        "within 10 s; velocities from Savitzky-Golay-smoothed positions, human and simulated alike).",
        f"DRAC conflicts: deceleration to avoid a crash > 3.4 m/s^2 = {DRAC_CONFLICT_FT_S2:.2f} ft/s^2.",
        "activations: merges with at least one step modified by the filter; modified_steps_pct: share of steps.",
        "human row: the recording as it is (traffic 'recorded'); its overlaps come partly from position noise and "
        "assumed sizes of the other cars; its outcome is 'merged' by construction of the data.",
        f"rule filter parameters: {dataclasses.asdict(rule)}.",
        "closed traffic: the ACC model (IIDM + CAH, Kesting, Treiber & Helbing 2010) "
        f"{dataclasses.asdict(IDMParams())} (Treiber, Hennecke & Helbing 2000, Table I; the free-road "
        "desired speed = US-101's 65 mph), lane keeping (completing a lane change the last records show).",
        "conflicts created vs appeared (the *_created columns): a conflict is 'appeared' when its vehicle "
        "came into the world already below the threshold, 'created' otherwise. fallback_steps: steps with "
        "status FALLBACK; filter_ms_per_step: filter wall time per simulated step of the running merges at once.",
    ]
