"""The held-out report's runs: the selected configuration, the defaults and BC alone on the test merges,
once per BC training seed, and the spread over the seeds.

The selection uses one BC network (the config's ``seed``); the report retrains BC with each seed of
``bc_seeds`` (cached in the store: ``bc/`` for the selection's seed, ``bc-seed-<s>/`` for the others,
so a resumed sweep trains none again) and runs each on the test merges, so that a reader sees how much
of a difference between the selected configuration and the defaults is the network's seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from safeopt.sweep.config import METRICS
from safeopt.sweep.select import value

__all__ = ["bc_folder", "bc_policies", "held_out", "seed_spread", "ROLES"]

#: The rows of the held-out report, in order: (name in test.csv, what it runs).
ROLES = (("selected", "the selected trial"), ("default", "the current defaults (trial 0)"), ("bc", "BC alone"))


def bc_folder(store_path: Path, config, seed: int) -> Path:
    """Where the store keeps the network trained with ``seed``."""
    return store_path / ("bc" if seed == config.seed else f"bc-seed-{seed}")


def bc_policies(merges, store_path: Path, config, seeds: Sequence[int], *, checksums: dict | None = None,
                log=print) -> dict:
    """seed -> BC policy: loaded from the store where it is there, else trained (``config.epochs``,
    the split's fractions) and saved there first."""
    from safeopt.merge.bc import CONFIG_FILE, BCConfig, load_bc, save_bc, train_bc

    out = {}
    for seed in dict.fromkeys(int(s) for s in seeds):
        folder = bc_folder(store_path, config, seed)
        if (folder / CONFIG_FILE).is_file():
            out[seed] = load_bc(folder).policy
            continue
        log(f"training BC, seed {seed} ({config.epochs} epochs) -> {folder}")
        bc = train_bc(merges, BCConfig(epochs=config.epochs, seed=seed, fractions=config.fractions))
        save_bc(bc, folder, data_checksums=checksums)
        out[seed] = bc.policy
    return out


def held_out(context, selected: int, overrides: dict, policies: dict, *, executor=None, log=print) -> pd.DataFrame:
    """One row per (role of :data:`ROLES`, seed): ``which``, ``seed``, ``trial`` (-1 for BC alone) and the
    metrics ``test.<traffic>.<metric>`` on the held-out test merges. Every (role, seed, traffic mode) is
    one task on ``executor`` (default: here, one after the other), so the workers share the report's runs."""
    from safeopt.sweep.executors import SerialExecutor
    from safeopt.sweep.trial import parts_of, run_part, test_result

    runs = {"selected": (selected, overrides, True), "default": (0, {}, True), "bc": (-1, {}, False)}
    parts = [p for seed, policy in policies.items() for which, _ in ROLES
             for p in parts_of((which, seed), runs[which][1], context.traffic, test=True, policy=policy,
                               filtered=runs[which][2])]
    log(f"held-out test merges ({len(context.test_ids)}), BC seeds {', '.join(map(str, policies))}: selected, "
        f"defaults, BC alone ({len(parts)} runs)")
    results: dict = {}
    for result in (executor or SerialExecutor()).map(run_part, context, parts):
        results.setdefault(result[0].key, []).append(result)
    rows = [{"which": which, "seed": seed, "trial": runs[which][0], **test_result(context, results[(which, seed)])[0]}
            for seed in policies for which, _ in ROLES]
    return pd.DataFrame(rows)


def seed_spread(test: pd.DataFrame, traffic: Sequence[str]) -> pd.DataFrame:
    """Per (metric, role): the mean, min and max over the seeds of the metric (summed over the traffic
    modes; means averaged, as the selection counts them). Columns: ``metric``, ``which``, ``mean``,
    ``min``, ``max``, ``seeds``."""
    rows = []
    for metric in METRICS:
        for which, _ in ROLES:
            part = test[test.which == which]
            vals = pd.Series([value(r, metric, traffic, "test") for r in part.to_dict("records")], dtype=float)
            rows.append({"metric": metric, "which": which, "mean": vals.mean(), "min": vals.min(),
                         "max": vals.max(), "seeds": len(vals)})
    return pd.DataFrame(rows)
