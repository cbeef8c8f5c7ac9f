"""The chapter-5 experiment on the real NGSIM US-101 merges (``safeopt merge``).

The BC network is trained (or an earlier run's network reused, when its config and data checksums
match), then every merge is run for the recorded human drivers, the policy alone and the policy + each
safety filter, in each traffic mode (:func:`run_comparison`); :func:`run` returns the report: the
episodes, the summaries, the QP filters' goals, the synthetic-traffic comparison, ``summary.md`` and
the figures.

:func:`run_comparison` is the stable entry point that :mod:`safeopt.sweep` calls:
``run_comparison(merges, policy, *, test_ids, filters, traffics=("replay", "closed"), world=None,
sim=None, simulate_ids=None, progress=False, policy_name="bc") -> ComparisonResult``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from safeopt.errors import DataError, ModelError
from safeopt.experiments import merge_steps as steps
from safeopt.experiments.comparison import ComparisonResult, fill_comparison, run_comparison
from safeopt.experiments.report import Animation, Figure, Report
from safeopt.merge.filters.registry import DEFAULT_FILTERS
from safeopt.progress import heartbeat

__all__ = ["ComparisonResult", "fill_comparison", "run_comparison", "MergeConfig", "run", "FULL_EPOCHS",
           "QUICK_EPOCHS", "PRINTED_COLUMNS"]

FULL_EPOCHS = 85
QUICK_EPOCHS = 10
#: The summary columns printed on the terminal at the end of a run.
PRINTED_COLUMNS = ["subset", "policy", "traffic", "merged", "failed", "unresolved", "collided", "unsafe_distance",
                   "unsafe_ttc", "saturated_steps", "mean_correction"]


@dataclass(frozen=True)
class MergeConfig:
    """Everything ``safeopt merge`` runs (its options, one field each).

    ``data``: folder of df1-3.csv (None: the lookup of :func:`~safeopt.merge.data.locate_data`);
    ``epochs``: BC epochs (None: 85, or 10 with ``quick``); ``seed``: the split and the training;
    ``retrain``: train even if an earlier network matches; ``traffic``: "replay" and/or "closed";
    ``filters``: registered filter names; ``user_filters``: more, as names or 'module:Factory';
    ``policy``: a user's policy 'module:name' instead of BC; ``extra_frames`` / ``closed_frames``:
    frames an episode may run past the human's recording (replay / closed); ``traffic_fill``: "none"
    or "measured" synthetic lane-5 traffic; ``fill_seeds``: its seeds; ``quick``: 10 epochs and every
    2nd merge; ``max_merges``: simulate at most that many; ``save_trajectories``: add
    trajectories.csv; ``merge_id``: the merge of the scene figures (None: a showcase test merge);
    ``figures``: draw the figures; ``progress``: progress reports of training and simulation.
    """

    data: Path | None = None
    epochs: int | None = None
    seed: int = 0
    retrain: bool = False
    traffic: Sequence[str] = ("replay", "closed")
    filters: Sequence[str] = DEFAULT_FILTERS
    user_filters: Sequence[str] = ()
    policy: str | None = None
    extra_frames: int = 20
    closed_frames: int = 400
    traffic_fill: str = "measured"
    fill_seeds: Sequence[int] = (0,)
    quick: bool = False
    max_merges: int | None = None
    save_trajectories: bool = False
    merge_id: str | None = None
    figures: bool = True
    progress: bool = True

    def __post_init__(self):
        if not self.traffic or set(self.traffic) - {"replay", "closed"}:
            raise ModelError(f"traffic must be 'replay' and/or 'closed', got {list(self.traffic)}")
        if self.traffic_fill not in ("none", "measured"):
            raise ModelError(f"traffic_fill must be 'none' or 'measured', got {self.traffic_fill!r}")
        if not self.fill_seeds:
            raise ModelError("fill_seeds must hold at least one seed")
        for name in ("epochs", "max_merges"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ModelError(f"{name} must be a whole number >= 1 or None, got {value}")
        if self.extra_frames < 1 or self.closed_frames < 1:
            raise ModelError("extra_frames and closed_frames must be whole numbers >= 1")

    @property
    def training_epochs(self) -> int:
        """``epochs``, or 10 with ``quick`` and 85 without."""
        return self.epochs if self.epochs is not None else (QUICK_EPOCHS if self.quick else FULL_EPOCHS)


def run(config: MergeConfig, *, previous: Path | None = None, log: Callable[[str], None] = print) -> Report:
    """Run the experiment of ``config``; ``previous``: an earlier run's folder whose network is reused
    when it matches; ``log``: progress lines. The report's files are those listed by ``safeopt merge
    --help``; its ``record`` holds the data folder and checksums."""
    from safeopt.merge import report, world_report
    from safeopt.merge.world.traffic import WorldConfig

    log("safeopt merge: loading")
    data = steps.load_data(config.data, quick=config.quick, max_merges=config.max_merges,
                           merge_id=config.merge_id, log=log)
    filters = steps.make_filters(list(config.filters) + list(config.user_filters))
    choice = steps.choose_policy(data.merges, policy_spec=config.policy, epochs=config.training_epochs,
                                 seed=config.seed, retrain=config.retrain, checksums=data.checksums,
                                 progress=config.progress, previous=previous, log=log)
    world = WorldConfig(extra_frames=config.extra_frames, closed_extra_frames=config.closed_frames,
                        fill=config.traffic_fill, fill_seed=config.fill_seeds[0])
    res = run_comparison(data.merges, choice.policy, test_ids=choice.split.test, filters=filters,
                         policy_name=choice.name, traffics=tuple(config.traffic), world=world,
                         simulate_ids=[m.merge_id for m in data.simulated], progress=config.progress)
    log("writing the tables")
    n_test = int(res.episodes[res.episodes.policy == "human"].test_merge.sum())
    notes = steps.merge_notes(config, n_simulated=len(data.simulated), n_merges=len(data.merges), n_test=n_test,
                              epochs=choice.epochs, pname=choice.name)
    tables = {"episodes.csv": res.episodes, "summary.csv": res.summary}
    with heartbeat("the goal tables", enabled=config.progress):
        goal_tables, goals_md, missed, checked = steps.goal_tables(res.episodes, filters=config.filters,
                                                                   traffic=config.traffic[0], pname=choice.name,
                                                                   figures=config.figures)
    tables.update(goal_tables)
    fill_md, filled = None, None  # filled: the density figure's maker
    if "closed" in config.traffic:
        fill_tables, fill_md, filled, note = steps.fill_tables(config, data, choice, filters, world, res, log=log)
        tables.update(fill_tables)
        if note:
            notes.append(note)
    human = world_report.human_collisions(res.rollouts[("human", "recorded")], res.tracks)
    like_for_like = (len(data.simulated) == len(data.merges) == 280 and "replay" in config.traffic
                     and choice.epochs == FULL_EPOCHS)
    summary_md = report.summary_markdown(
        res.summary, bc_errors=choice.errors, sim_seconds=res.sim_seconds, notes=notes, goals=goals_md,
        audit=world_report.world_audit_markdown(res.summary, res.tracks.audit, res.world_overlaps),
        human="\n\n".join(b for b in (world_report.human_collisions_markdown(human), fill_md) if b),
        like_for_like=like_for_like)
    if config.save_trajectories:
        tables["trajectories.csv"] = pd.concat([report.trajectories_frame(r) for r in res.rollouts.values()],
                                               ignore_index=True)
    figures, animations = (_figures(config, data, choice, res, filters, missed, checked, filled)
                           if config.figures else ({}, {}))
    artefacts = {"bc_state.pt": steps.bc_artefact(choice.bc, data.checksums)} if choice.bc is not None else {}
    return Report(tables=tables, texts={"summary.md": summary_md}, figures=figures, animations=animations,
                  artefacts=artefacts, printed=res.summary[PRINTED_COLUMNS].to_string(index=False),
                  record={"data": {"folder": str(data.folder), "checksums": data.checksums}})


def _figures(config: MergeConfig, data, choice, res, filters, missed, checked, filled):
    """``(figures, animations)`` of the report, drawn when it is written."""
    from safeopt.merge import report, scene_figures

    pname, first = choice.name, config.traffic[0]
    figures = {"activation_bars.png": Figure(lambda: report.activation_bars(res.summary), dpi=110, tight=False)}
    if filled is not None:
        figures["lane5_density.png"] = Figure(filled, dpi=110, tight=False)
    if missed is not None:
        ro_q = res.rollouts[(f"{pname}+{checked[0]}", first)]
        figures[f"missed_{missed.replace(':', '_')}.png"] = Figure(
            lambda: scene_figures.scene_snapshot(ro_q, ro_q.merge_ids.index(missed)), dpi=110, tight=False)
    if "rule" in config.filters:
        for f in (f for f in steps.QP_FILTERS if f in config.filters):
            for traffic in config.traffic:
                figures[f"paired_rule_{f.replace('-', '_')}_{traffic}.png"] = Figure(
                    lambda f=f, traffic=traffic: report.paired_filter_figure(
                        res.episodes, traffic=traffic, a=f"{pname}+rule", b=f"{pname}+{f}"), dpi=110, tight=False)
    for sub in ("all", "test"):
        figures[f"comparison_bars_{sub}.png"] = Figure(lambda sub=sub: report.comparison_bars(res.summary, subset=sub),
                                                       dpi=110, tight=False)
    shown = f"{pname}+{next(iter(filters))}" if filters else pname
    mid = config.merge_id or report.pick_showcase_merge(res.episodes, policy=shown, traffic=first,
                                                        test_ids=choice.split.test)
    ro = res.rollouts[(shown, first)]
    if mid not in ro.merge_ids:
        raise DataError(f"--merge-id {mid!r} is not among the simulated merges (e.g. {ro.merge_ids[0]!r})")
    i = ro.merge_ids.index(mid)
    tag = mid.replace(":", "_")
    figures[f"scene_{tag}.png"] = Figure(lambda: scene_figures.scene_snapshot(ro, i), dpi=110, tight=False)
    animations = {f"scene_{tag}.gif": Animation(lambda: scene_figures.scene_animation(ro, i, stride=2), fps=5)}
    return figures, animations
