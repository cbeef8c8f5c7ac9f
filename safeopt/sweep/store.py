"""The results store of a sweep: a folder that a sweep fills one trial at a time and resumes.

* ``store.json``: the config (canonical form) and its hash; a store is only ever added to by the same
  config (:class:`~safeopt.errors.ModelError` otherwise, naming both hashes);
* ``trials.csv``: one row per finished trial, sorted by trial: ``trial``, ``config`` (the overrides as
  JSON, ``{}`` = the defaults), one column per swept key (``param.<key>``), the metrics per subset and
  traffic mode (``train.closed.failed``, ``fold0.replay.collided``, ...), ``wall_s`` and ``cpu_s``
  (:data:`TIMING`: the trial's wall and CPU seconds, the only columns that differ between runs),
  ``version``, ``seed``;
* ``episodes/trial-NNNN.csv``: the per-merge episodes of each trial.

Every file is written atomically (:mod:`safeopt.files`), the episodes before the row that points to them:
a trial is either in the store whole or not at all.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd

from safeopt.errors import ModelError
from safeopt.files import atomic_path, write_text_atomic

__all__ = ["Store", "STORE_FILE", "TRIALS_FILE", "TIMING"]

STORE_FILE = "store.json"
TRIALS_FILE = "trials.csv"
FORMAT = "safeopt-sweep-store-1"
#: The columns of a trial's row that are measured, not computed: they differ from run to run.
TIMING = ("wall_s", "cpu_s")


class Store:
    """The store at ``path`` for ``config`` (created if the folder is new or empty)."""

    def __init__(self, path: str | os.PathLike, config) -> None:
        self.path = Path(path)
        self.config = config
        meta_file = self.path / STORE_FILE
        if self.path.exists() and not self.path.is_dir():
            raise ModelError(f"sweep store {self.path} is a file; give a folder")
        if meta_file.is_file():
            try:
                meta = json.loads(meta_file.read_text())
            except (OSError, ValueError) as exc:
                raise ModelError(f"sweep store {self.path}: {STORE_FILE} is unreadable ({exc}); "
                                 "use a new folder") from exc
            if meta.get("config_hash") != config.hash:
                raise ModelError(f"sweep store {self.path} was made from a different config (hash "
                                 f"{meta.get('config_hash')}, this config {config.hash}); give a new --out folder, "
                                 "or the config it was made from")
        elif self.path.is_dir() and any(self.path.iterdir()):
            raise ModelError(f"sweep store {self.path} holds files but no {STORE_FILE}, so it is not a sweep's folder; "
                             "give an empty or new folder")
        else:
            write_text_atomic(meta_file, json.dumps({"format": FORMAT, "config_hash": config.hash,
                                                     "config": config.as_dict()}, indent=2) + "\n")
        self._rows = self._read()

    def _read(self) -> dict[int, dict]:
        file = self.path / TRIALS_FILE
        if not file.is_file():
            return {}
        frame = self._csv(file)
        return {int(r["trial"]): r for r in frame.to_dict("records")
                if (self.episodes_file(int(r["trial"]))).is_file()}

    def _csv(self, file: Path) -> pd.DataFrame:
        text = {"config": str, **{f"param.{p.key}": str for p in self.config.space}}
        return pd.read_csv(file, dtype=text, keep_default_na=False, na_values=[""])

    def episodes_file(self, trial: int) -> Path:
        return self.path / "episodes" / f"trial-{trial:04d}.csv"

    def done(self) -> dict[int, dict]:
        """Finished trials: trial -> row."""
        return dict(self._rows)

    def add(self, trial: int, overrides: dict, metrics: dict, episodes: pd.DataFrame) -> None:
        """Store one finished trial (episodes first, then its row; both atomically)."""
        from safeopt import __version__

        with atomic_path(self.episodes_file(trial)) as tmp:
            episodes.to_csv(tmp, index=False)
        row = {"trial": trial, "config": json.dumps(overrides, sort_keys=True)}
        row.update({f"param.{p.key}": _cell(overrides.get(p.key)) for p in self.config.space})
        row.update(metrics)
        row.update({"version": __version__, "seed": self.config.seed})
        self._rows[trial] = row
        self._write()
        self._rows = self._read()  # as the file holds it, so a resumed sweep's rows are the same

    def _write(self) -> None:
        frame = pd.DataFrame([self._rows[k] for k in sorted(self._rows)])
        with atomic_path(self.path / TRIALS_FILE) as tmp:
            frame.to_csv(tmp, index=False)

    def frame(self) -> pd.DataFrame:
        """Every finished trial, one row each, sorted by trial (as ``trials.csv`` holds them)."""
        return pd.DataFrame([self._rows[k] for k in sorted(self._rows)])

    def episodes(self, trial: int) -> pd.DataFrame:
        return pd.read_csv(self.episodes_file(trial))


def _cell(value):
    if value is None:
        return "default"
    return json.dumps(list(value) if isinstance(value, tuple) else value)
