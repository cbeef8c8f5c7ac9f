"""``safeopt merge``: the chapter-5 experiment on the real NGSIM US-101 merges.

Trains the thesis's BC network (or, re-run with ``--force`` into the same ``--out``, reuses the network
saved there when its config, its checksum and the data match),
then runs all merges for the recorded human drivers, BC alone, BC + the rule-based safety filter
(thesis eqs. 5.3-5.5), BC + the QP safety filter (``qp``: never changes a safe BC action) and BC + the
QP filter with the merge assist (``qp-assist``: after a stall, 4 s of lateral reference), by default;
``--filters`` chooses, and adds the predictive filter; in replayed traffic (every vehicle where it was
recorded) and in closed traffic (vehicles enter at the upstream edge and drive by IDM past their
recording and where they react; an episode runs until the ego merges, collides or reaches the gore).
Every vehicle of the files is in the world as one track (``docs/merging.md``).
Writes into ``--out``:
``episodes.csv``, ``summary.csv``, ``summary.md`` (every aggregate over all merges and over the
held-out test merges alone, beside the thesis's figures), ``bc_state.pt`` + ``bc_config.json`` (the
network), figures (``activation_bars.png``, ``comparison_bars_all.png``, ``comparison_bars_test.png``,
``scene_<merge>.png``, ``scene_<merge>.gif``; with ``--filters`` including qp or qp-assist: ``goals.csv`` and
``goal_misses.csv`` (the QP filters' goals against the rule-based filter and every merge that misses one,
per QP filter, also in summary.md),
``missed_<merge>.png`` (one merge that misses a goal) and, with rule too, ``paired_rule_qp_<traffic>.png``
and ``paired_rule_qp_assist_<traffic>.png``)
and, with ``--save-trajectories``, ``trajectories.csv``; and the run manifest ``run.json`` (version,
commit, command line, seeds, data checksums, time). A folder that holds files is replaced only with
``--force``, and only when the run ends.

The data is found via ``--data``, ``SAFEOPT_DATA``, the user cache (``safeopt data fetch``), or
``../shared/ngsim/us101-merges`` beside the repository or the working folder (``safeopt data where``
shows which).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from safeopt.cli.args import nonnegative_int, positive_int
from safeopt.merge.filters.registry import DEFAULT_FILTERS, FILTERS, make_filter, resolve

FULL_EPOCHS = 85
QUICK_EPOCHS = 10
#: The QP filters whose goals summary.md and goals.csv check (against the rule-based filter where it runs).
QP_FILTERS = ("qp", "qp-assist")


def register(sub) -> None:
    p = sub.add_parser("merge", help="BC + safety filters on the 280 real NGSIM merges (thesis chapter 5)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("results/merge"), help="output folder (default: results/merge)")
    p.add_argument("--data", type=Path, default=None, help="folder with df1.csv, df2.csv, df3.csv")
    p.add_argument("--epochs", type=positive_int, default=None, help=f"BC training epochs (default {FULL_EPOCHS})")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the split and the training (default 0)")
    p.add_argument("--retrain", action="store_true", help="train even if --out holds a matching network")
    p.add_argument("--force", action="store_true", help="replace what --out holds with this run's results")
    p.add_argument("--traffic", nargs="+", choices=("replay", "closed"), default=["replay", "closed"],
                   help="traffic modes (default: replay closed): replay moves every vehicle as recorded; closed "
                   "lets vehicles enter at the upstream edge and drive by IDM past their recording and where they "
                   "react to the ego, until the ego merges, collides or reaches the gore")
    p.add_argument("--filters", nargs="+", choices=tuple(FILTERS), default=list(DEFAULT_FILTERS),
                   help="safety filters to compare (default: rule qp qp-assist; qp never changes a safe BC "
                   "action, qp-assist keeps a lateral reference for 4 s after a stall; predictive, the "
                   "casadi/IPOPT filter, takes minutes per traffic mode)")
    p.add_argument("--filter", action="append", default=[], metavar="SPEC", dest="user_filters",
                   help="one more safety filter, a registered name or your own as 'package.module:Factory' (a "
                   "class or function of no argument returning a filter: name, reset(n), __call__(scene, a_bc)); "
                   "repeatable (default: none)")
    p.add_argument("--policy", default=None, metavar="SPEC",
                   help="your own policy instead of the BC network, as 'package.module:name': a callable "
                   "features (n, 10) -> displacements (n, 2) ft/frame, or a class of no argument returning one "
                   "(default: train or reuse the BC network)")
    p.add_argument("--extra-frames", type=positive_int, default=20, metavar="K",
                   help="replay: frames an episode may run past the human's recording before it is unresolved "
                   "(default 20 = 2 s)")
    p.add_argument("--closed-frames", type=positive_int, default=400, metavar="K",
                   help="closed: frames an episode may run past the human's recording before it is unresolved "
                   "(default 400 = 40 s; the gore ends nearly every episode before)")
    p.add_argument("--traffic-fill", choices=("none", "measured"), default="measured",
                   help="closed: synthetic lane-5 vehicles for the traffic the files never recorded, entering "
                   "upstream with speeds and time gaps measured in the same file where the recorded tracks (their "
                   "lead-ins included) leave room at IDM spacing (default measured; none: the recorded tracks "
                   "alone). summary.md reports closed traffic with the fill off beside it, and a density audit")
    p.add_argument("--fill-seeds", nargs="+", type=nonnegative_int, default=[0], metavar="S",
                   help="seeds of the synthetic traffic (default 0): the first gives the main tables; with closed "
                   "traffic and the fill on, summary.md also reports closed traffic with the fill off and with "
                   "every seed given (e.g. --fill-seeds 0 1 2: about 20 s of CPU and one closed run per extra seed)")
    p.add_argument("--quick", action="store_true", help=f"{QUICK_EPOCHS} epochs and every 2nd merge (smoke run)")
    p.add_argument("--max-merges", type=positive_int, default=None, metavar="N",
                   help="simulate only N merges spread over the three files (a smoke run; training uses all)")
    p.add_argument("--save-trajectories", action="store_true", help="also write trajectories.csv (per step)")
    p.add_argument("--merge-id", default=None, help="merge drawn in the scene figures (default: a test merge "
                   "on which the filter acted most)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress reports (default: a bar on a terminal, plain lines every 1.5 s otherwise)")
    p.set_defaults(func=run)


def _atomic(path: Path, write) -> None:
    """``write(tmp)`` into a temporary file beside ``path``, then move it into place."""
    from safeopt.files import atomic_path

    with atomic_path(path) as tmp:
        write(tmp)


def _write_text(path: Path, text: str) -> None:
    _atomic(path, lambda tmp: Path(tmp).write_text(text))


def _train_or_load(merges, folder: Path, config, *, retrain: bool, checksums: dict, progress: bool,
                   previous: Path | None = None):
    """The network saved in ``previous`` (an earlier run) if it matches, else a new one; saved into ``folder``."""
    import json

    from safeopt.errors import DataError
    from safeopt.merge.bc import CONFIG_FILE, load_bc, save_bc, train_bc

    if not retrain and previous is not None and (previous / CONFIG_FILE).is_file():
        try:
            cached = load_bc(previous)
            meta = json.loads((previous / CONFIG_FILE).read_text())
            if cached.config == config and meta.get("data_checksums") == checksums:
                save_bc(cached, folder, data_checksums=checksums)
                print(f"BC network: loaded from {previous} (same config and data)")
                return cached
        except (DataError, OSError, ValueError) as exc:
            print(f"BC network: cached copy unusable ({exc}); training again")
    print(f"BC network: training ({config.epochs} epochs at most, patience {config.patience})", flush=True)
    result = train_bc(merges, config, progress=progress)
    save_bc(result, folder, data_checksums=checksums)
    ran = len(result.history["train_loss"])
    print(f"BC network: trained in {result.train_seconds:.1f} s (best epoch {result.best_epoch}; stopped after "
          f"{ran} of {config.epochs} epochs, patience {config.patience})")
    return result


def _frames(name: str):
    """An animation's ``progress_callback``: a plain line every 1.5 s while its frames are written."""
    import time

    last = [time.perf_counter()]

    def report(i: int, n: int) -> None:
        if time.perf_counter() - last[0] >= 1.5:
            print(f"figure: {name} frame {i + 1}/{n}", flush=True)
            last[0] = time.perf_counter()

    return report


def _filters(specs) -> dict:
    """name -> a fresh filter for each spec (registered name or 'module:Factory'), in order, once each."""
    from safeopt.errors import ModelError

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


def _user_policy(spec: str):
    """(policy, name) for ``--policy module:name``: the callable itself, or an instance of a class."""
    from safeopt.errors import ModelError
    from safeopt.merge.checks import validate_policy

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


def _goals(episodes, out: Path, args, pname: str):
    """The QP filters' goals (goals.csv, goal_misses.csv): (markdown or None, a missed merge or None, the
    QP filters checked)."""
    import pandas as pd

    from safeopt.merge import goals as goal_report

    checked = [f for f in QP_FILTERS if f in args.filters]
    if not checked:
        return None, None, checked
    rule = f"{pname}+rule"
    goals = pd.concat([goal_report.filter_goals(episodes, qp=f"{pname}+{f}", rule=rule).assign(policy=f"{pname}+{f}")
                       for f in checked], ignore_index=True)
    misses = pd.concat([goal_report.goal_misses(episodes, qp=f"{pname}+{f}", rule=rule).assign(policy=f"{pname}+{f}")
                        for f in checked], ignore_index=True)
    _atomic(out / "goals.csv", lambda tmp: goals.to_csv(tmp, index=False))
    _atomic(out / "goal_misses.csv", lambda tmp: misses.to_csv(tmp, index=False))
    missed = goal_report.pick_missed_merge(episodes, policy=f"{pname}+{checked[0]}", traffic=args.traffic[0], rule=rule)
    fig_name = None if (missed is None or args.no_figures) else f"missed_{missed.replace(':', '_')}.png"
    md = "\n".join(goal_report.goals_markdown(episodes, qp=f"{pname}+{f}", rule=rule,
                                              figure=fig_name if i == 0 else None) for i, f in enumerate(checked))
    return md, missed, checked


def run(args) -> int:
    from safeopt.cli.output import run_folder

    with run_folder(args.out, force=args.force, command="merge", args=args, argv=getattr(args, "argv", None),
                    previous=getattr(args, "previous", None)) as run_dir:
        return _run(args, run_dir)


def _run(args, run_dir) -> int:
    print("safeopt merge: loading", flush=True)
    import dataclasses

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from safeopt.errors import DataError
    from safeopt.merge import report, scene_figures
    from safeopt.merge.bc import BCConfig, split_by_merge
    from safeopt.merge.data import data_checksums, load_merges, locate_data
    from safeopt.merge.experiment import run_comparison
    from safeopt.merge.filters.rule import RuleFilterParams
    from safeopt.merge.metrics import DRAC_CONFLICT_FT_S2, UNSAFE_DISTANCE_FT, UNSAFE_TTC_S
    from safeopt.merge.world.idm import IDMParams
    from safeopt.merge.world.traffic import WorldConfig

    out: Path = run_dir.path
    progress = not args.no_progress
    folder = locate_data(args.data)
    print(f"data: reading and checking {folder}", flush=True)
    merges = load_merges(folder)
    checksums = data_checksums(folder)
    run_dir.record["data"] = {"folder": str(folder), "checksums": checksums}
    print(f"data: {len(merges)} merges from {folder}")
    sim_merges = merges[::2] if args.quick else merges
    if args.max_merges is not None:
        step = max(1, len(sim_merges) // args.max_merges)
        sim_merges = sim_merges[::step][: args.max_merges]
    if args.merge_id is not None and args.merge_id not in {m.merge_id for m in sim_merges}:
        raise DataError(f"--merge-id {args.merge_id!r} is not among the simulated merges (e.g. "
                        f"{sim_merges[0].merge_id!r})")
    epochs = args.epochs if args.epochs is not None else (QUICK_EPOCHS if args.quick else FULL_EPOCHS)
    filters = _filters(list(args.filters) + list(getattr(args, "user_filters", None) or []))
    if getattr(args, "policy", None):
        policy, pname = _user_policy(args.policy)
        split, bc_errors, epochs = split_by_merge([m.merge_id for m in merges], seed=args.seed), None, 0
        print(f"policy: {pname} ({args.policy}); no BC training")
    else:
        print("BC network: looking for a saved one that matches", flush=True)
        bc = _train_or_load(merges, out, BCConfig(epochs=epochs, seed=args.seed), retrain=args.retrain,
                            checksums=checksums, progress=progress, previous=run_dir.previous)
        for side in ("train", "validation", "test"):
            e = bc.errors[side]
            print(f"  {side:10s} RMSE step_x {e['step_x']['rmse']:.4f}, step_y {e['step_y']['rmse']:.4f} ft/frame")
        policy, pname, split, bc_errors = bc.policy, "bc", bc.split, bc.errors
    rule = RuleFilterParams()  # the rule filter's parameters (make_filter("rule") uses these defaults)
    world = WorldConfig(extra_frames=args.extra_frames, closed_extra_frames=args.closed_frames,
                        fill=args.traffic_fill, fill_seed=args.fill_seeds[0])
    res = run_comparison(merges, policy, test_ids=split.test, filters=filters, policy_name=pname,
                         traffics=tuple(args.traffic), world=world,
                         simulate_ids=[m.merge_id for m in sim_merges], progress=progress)
    print("writing the tables", flush=True)
    n_test = int(res.episodes[res.episodes.policy == "human"].test_merge.sum())
    notes = [
        f"{len(sim_merges)} merges simulated" + (" (a subset: --quick or --max-merges)"
                                                  if len(sim_merges) < len(merges) else "")
        + (f"; {epochs} epochs" if epochs else f"; policy {pname} ({args.policy})")
        + f"; {n_test} of them are held-out test merges (split by merge, seed {args.seed}).",
        "merged: ego front centre left of Local_X 57.15 ft; failed: reached the gore (Local_Y 1344.5 ft) unmerged; "
        f"unresolved: the replayed recording stopped ({args.extra_frames} frames past the human's) or the closed "
        f"world's time limit ({args.closed_frames} frames past it) came first, reported apart, never as failed; "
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
        f"closed traffic: IDM {dataclasses.asdict(IDMParams())} (Treiber, Hennecke & Helbing 2000, Table I; "
        "desired speed = the car's speed when it starts driving by IDM), lane keeping.",
        "conflicts created vs appeared (the *_created columns): a conflict is 'appeared' when its vehicle "
        "came into the world already below the threshold, 'created' otherwise. fallback_steps: steps with "
        "status FALLBACK; filter_ms_per_step: filter wall time per simulated step of all merges at once.",
    ]
    _atomic(out / "episodes.csv", lambda tmp: res.episodes.to_csv(tmp, index=False))
    _atomic(out / "summary.csv", lambda tmp: res.summary.to_csv(tmp, index=False))
    goals_md, missed, checked = _goals(res.episodes, out, args, pname)
    fill_md, density_fig = None, None
    if "closed" in args.traffic:
        fill_md, density_fig = _traffic_fill(args, out, merges, sim_merges, policy, split, filters, world, res, notes)
    human = report.human_collisions(res.rollouts[("human", "recorded")], res.tracks)
    _write_text(out / "summary.md", report.summary_markdown(
        res.summary, bc_errors=bc_errors, sim_seconds=res.sim_seconds, notes=notes, goals=goals_md,
        audit=report.world_audit_markdown(res.summary, res.tracks.audit, res.world_overlaps),
        human="\n\n".join(b for b in (report.human_collisions_markdown(human), fill_md) if b),
        like_for_like=(len(sim_merges) == len(merges) == 280 and "replay" in args.traffic and epochs == FULL_EPOCHS)))
    if args.save_trajectories:
        import pandas as pd

        traj = pd.concat([report.trajectories_frame(r) for r in res.rollouts.values()], ignore_index=True)
        _atomic(out / "trajectories.csv", lambda tmp: traj.to_csv(tmp, index=False))
    if not args.no_figures:
        def save(fig, name):
            print(f"figure: {name}", flush=True)
            _atomic(out / name, lambda tmp: fig.savefig(tmp, dpi=110))
            plt.close(fig)

        save(report.activation_bars(res.summary), "activation_bars.png")
        if density_fig is not None:
            save(density_fig(), "lane5_density.png")
        if missed is not None:
            ro_q = res.rollouts[(f"{pname}+{checked[0]}", args.traffic[0])]
            save(scene_figures.scene_snapshot(ro_q, ro_q.merge_ids.index(missed)),
                 f"missed_{missed.replace(':', '_')}.png")
        if "rule" in args.filters:
            for f in (f for f in ("qp", "qp-assist") if f in args.filters):
                for traffic in args.traffic:
                    save(report.paired_filter_figure(res.episodes, traffic=traffic, a=f"{pname}+rule",
                                                     b=f"{pname}+{f}"),
                         f"paired_rule_{f.replace('-', '_')}_{traffic}.png")
        for sub in ("all", "test"):
            save(report.comparison_bars(res.summary, subset=sub), f"comparison_bars_{sub}.png")
        traffic = args.traffic[0]
        shown = f"{pname}+{next(iter(filters))}" if filters else pname
        mid = args.merge_id or report.pick_showcase_merge(res.episodes, policy=shown, traffic=traffic,
                                                          test_ids=split.test)
        ro = res.rollouts[(shown, traffic)]
        if mid not in ro.merge_ids:
            raise DataError(f"--merge-id {mid!r} is not among the simulated merges (e.g. {ro.merge_ids[0]!r})")
        i = ro.merge_ids.index(mid)
        tag = mid.replace(":", "_")
        save(scene_figures.scene_snapshot(ro, i), f"scene_{tag}.png")
        fig, anim = scene_figures.scene_animation(ro, i, stride=2)
        from matplotlib.animation import PillowWriter

        print(f"figure: scene_{tag}.gif", flush=True)
        _atomic(out / f"scene_{tag}.gif", lambda tmp: anim.save(tmp, writer=PillowWriter(fps=5),
                                                                progress_callback=_frames(f"scene_{tag}.gif")))
        plt.close(fig)
    cols = ["subset", "policy", "traffic", "merged", "failed", "unresolved", "collided", "unsafe_distance",
            "unsafe_ttc", "saturated_steps", "mean_correction"]
    print(res.summary[cols].to_string(index=False))
    print(f"results in {run_dir.final}/ (summary.md, summary.csv, episodes.csv, run.json)")
    return 0


def _traffic_fill(args, out: Path, merges, sim_merges, policy, split, filters, world, res, notes: list[str]):
    """The closed world's lane-5 density audit (lane5_density.csv) and, with the fill on, closed traffic
    with the fill off and per fill seed (traffic_fill.csv); returns (markdown, a figure maker)."""
    from safeopt.merge import report
    from safeopt.merge.world.density import density_figure, density_table, episode_density
    from safeopt.merge.world.fill import cached_fill
    from safeopt.merge.world.traffic import episode_world

    off = cached_fill(res.tracks, merges, "none", idm=world.idm)
    on = None if args.traffic_fill == "none" else cached_fill(res.tracks, merges, args.traffic_fill,
                                                              seed=args.fill_seeds[0], idm=world.idm)
    closed = replace(world, traffic="closed")
    print("density audit: the closed episodes of every merge, fill off" + ("" if on is None else " and on"),
          flush=True)
    ep_off = episode_density(episode_world(res.tracks, merges, replace(closed, fill="none")))
    ep_on = None if on is None else episode_density(episode_world(res.tracks, merges, closed))
    density = density_table(off, merges, on, episodes_off=ep_off, episodes_on=ep_on)
    _atomic(out / "lane5_density.csv", lambda tmp: density.to_csv(tmp, index=False))
    blocks = [report.lane5_density_markdown(density, figure=None if args.no_figures else "lane5_density.png")]
    if on is not None:
        from safeopt.merge.experiment import fill_comparison

        fills = fill_comparison(merges, policy, test_ids=split.test, filters=filters, world=world,
                                seeds=args.fill_seeds, simulate_ids=[m.merge_id for m in sim_merges], done=res)
        _atomic(out / "traffic_fill.csv", lambda tmp: fills.to_csv(tmp, index=False))
        blocks.append(report.traffic_fill_markdown(fills))
        notes.append(f"closed traffic: synthetic lane-5 fill '{args.traffic_fill}' (fill seed {args.fill_seeds[0]} "
                     "in the main tables; the fill seeds are the synthetic traffic's own, the split and training "
                     f"keep seed {args.seed}); synthetic vehicles are flagged near*_synthetic in trajectories.csv.")
    return "\n\n".join(blocks), (lambda: density_figure(off, merges, on, episodes_off=ep_off, episodes_on=ep_on))


def reproduce_stage(out_dir: Path, *, quick: bool, previous: Path | None = None, argv=None) -> None:
    """Stage of ``safeopt reproduce``: the chapter-5 comparison into the new folder ``out_dir`` if the data is
    found (reusing the network of ``previous``, the earlier run's merge folder, when it matches)."""
    from safeopt.errors import DataError
    from safeopt.merge.data import locate_data

    try:
        folder = locate_data(None)
    except DataError as exc:
        print(f"merging stage skipped: the NGSIM data is missing. {exc}")
        print("Run `safeopt data fetch` (or set SAFEOPT_DATA to a folder holding df1.csv, df2.csv, df3.csv).")
        return
    args = argparse.Namespace(
        out=Path(out_dir), data=folder, epochs=None, seed=0, retrain=False, force=False, previous=previous, argv=argv,
        traffic=["replay", "closed"], filters=list(DEFAULT_FILTERS), quick=quick, max_merges=None, extra_frames=20,
        closed_frames=400, user_filters=[], policy=None, traffic_fill="measured", fill_seeds=[0],
        save_trajectories=False,
        merge_id=None, no_figures=False, no_progress=False,
    )
    run(args)
