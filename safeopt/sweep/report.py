"""The sweep's report: the selected configuration against the defaults and BC alone on the held-out test
merges (once, after the selection; mean [min, max] over the BC seeds), the k-fold estimate, and the
front figure (failed vs unsafe vs correction)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from safeopt.sweep.config import METRICS
from safeopt.sweep.heldout import seed_spread
from safeopt.sweep.select import value

__all__ = ["report_markdown", "front_figure"]


def _table(rows: list[list], header: list[str]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _fmt(v: float) -> str:
    if not np.isfinite(v):
        return "n/a"
    return f"{v:.4g}" if v != int(v) else str(int(v))


def _spread(spread: pd.DataFrame, metric: str, which: str) -> str:
    r = spread[(spread.metric == metric) & (spread.which == which)].iloc[0]
    if r["min"] == r["max"]:
        return _fmt(r["mean"])
    return f"{_fmt(r['mean'])} [{_fmt(r['min'])}, {_fmt(r['max'])}]"


def report_markdown(config, frame: pd.DataFrame, selected: int, test: pd.DataFrame, context, *, kfold=None,
                    front=None) -> str:
    """Markdown: what was swept, the selection (on the training merges), and the test-merge report.
    ``test``: the rows of :func:`~safeopt.sweep.heldout.held_out` (one per role and BC seed)."""
    traffic = config.traffic
    records = {int(r["trial"]): r for r in frame.to_dict("records")}
    sel = json.loads(records[selected]["config"])
    spread = seed_spread(test, traffic)
    seeds = sorted(set(int(s) for s in test.seed))
    n_seeds = len(seeds)
    objective = ", then ".join(str(o) for o in config.objective)
    out = [
        f"# Sweep of {config.filter} (config {config.hash})", "",
        f"{len(frame)} trials (trial 0: the current defaults) over {len(context.train_ids)} selection merges "
        f"(the training and validation merges of the split by merge, seed {config.split_seed}), traffic "
        f"{', '.join(traffic)}; BC trained once ({config.epochs} epochs, seed {config.seed}) and shared by "
        "every trial.",
        f"Objective (lexicographic, on the selection merges only): {objective}.", "",
        *([f"Cost: {frame.cpu_s.mean():.1f} CPU s per trial (mean; {frame.cpu_s.sum():.0f} CPU s in all, "
           f"{frame.wall_s.sum():.0f} s of trial wall time).", ""] if "cpu_s" in frame else []),
        f"## Selected: trial {selected}", "", "```json", json.dumps(sel, indent=2, sort_keys=True), "```", "",
        "### On the selection merges", "",
        _table([[m, _fmt(value(records[0], m, traffic)), _fmt(value(records[selected], m, traffic))]
                for m in METRICS], ["metric (sum over traffic; means averaged)", "defaults", "selected"]), "",
        f"## Held-out test merges ({len(context.test_ids)}, never used for choosing)", "",
        f"Run once, after the selection, with BC retrained on each of {n_seeds} seed(s) "
        f"({', '.join(str(s) for s in seeds)}; the selection used seed {config.seed}): mean [min, max] over "
        "the seeds; each seed's row is in `test.csv`.", "",
        _table([[m, *(_spread(spread, m, w) for w in ("default", "selected", "bc"))] for m in METRICS],
               ["metric (sum over traffic; means averaged)", "defaults", "selected", "BC alone"]), "",
    ]
    if kfold is not None:
        out += [f"## {len(kfold)}-fold by merge (within the selection merges)", "",
                "Each fold held out in turn: the trial selected on the others, scored on it.", "",
                _table([[_fmt(v) if isinstance(v, float) else v for v in r] for r in kfold.values.tolist()],
                       list(kfold.columns)), ""]
    if front is not None:
        out += ["## Front", "", f"{int(front.pareto.sum())} of {len(front)} trials are Pareto-optimal in "
                "(failed, unsafe_distance, mean_correction) on the selection merges: `front.png`, `front.csv`.", ""]
    return "\n".join(out)


def front_figure(front: pd.DataFrame, selected: int):
    """Failed vs unsafe merges, coloured by the mean correction; Pareto points ringed, the selected trial
    and the defaults (trial 0) marked."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    sc = ax.scatter(front.failed, front.unsafe_distance, c=front.mean_correction, cmap="viridis", s=30, zorder=2)
    fig.colorbar(sc, ax=ax, label="mean correction (ft/frame)")
    p = front[front.pareto]
    ax.scatter(p.failed, p.unsafe_distance, s=120, facecolors="none", edgecolors="red", label="Pareto", zorder=3)
    for trial, marker, label in ((0, "s", "defaults"), (selected, "*", "selected")):
        r = front[front.trial == trial]
        ax.scatter(r.failed, r.unsafe_distance, marker=marker, s=180, facecolors="none", edgecolors="black",
                   label=label, zorder=4)
    ax.set_xlabel("failed merges (selection merges, all traffic modes)")
    ax.set_ylabel("unsafe merges (distance < 3.3 ft)")
    ax.legend(loc="best")
    ax.set_title("sweep front: failed vs unsafe vs correction")
    fig.tight_layout()
    return fig
