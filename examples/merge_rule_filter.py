"""Train the thesis's BC network on the NGSIM merges and compare it with and without the rule filter.

Run from the repository root (the data is read from ../shared/ngsim/us101-merges, SAFEOPT_DATA or
the user cache; `safeopt data fetch` downloads it)::

    python examples/merge_rule_filter.py
"""

from pathlib import Path

from safeopt.merge.bc import BCConfig, train_bc
from safeopt.merge.data import load_merges
from safeopt.merge.filters.rule import RuleBasedFilter
from safeopt.merge.metrics import episode_metrics, summarize
from safeopt.merge.sim import SimConfig, recorded_traffic, simulate

merges = load_merges(extra=[Path.cwd().parent / "shared/ngsim/us101-merges"])
bc = train_bc(merges, BCConfig(epochs=30))
print("test RMSE (ft/frame):", {k: round(v["rmse"], 4) for k, v in bc.errors["test"].items()})

traffic = recorded_traffic(merges)  # built once, reused by every run
episodes = []
for mode in ("replay", "reactive"):
    config = SimConfig(traffic=mode)
    episodes.append(episode_metrics(simulate(traffic, bc.policy, config=config, name="bc")))
    episodes.append(episode_metrics(simulate(traffic, bc.policy, safety_filter=RuleBasedFilter(),
                                             config=config, name="bc+rule")))

import pandas as pd  # noqa: E402

table = summarize(pd.concat(episodes), subsets={"all": [m.merge_id for m in merges], "test": bc.split.test})
print(table[["subset", "policy", "traffic", "merged", "failed", "collided", "unsafe_distance", "activations"]])
