"""Paths the tests read, resolved from this file so that no test depends on its own depth in ``tests/``."""

from __future__ import annotations

from pathlib import Path

#: the repository root (the folder holding ``pyproject.toml``, ``examples/``, ``proofs/``)
ROOT = Path(__file__).resolve().parents[2]
#: the NGSIM US-101 merge data (read-only, beside the repository; feet, 0.1 s frames)
DATA_DIR = ROOT.parent / "shared/ngsim/us101-merges"
#: the runnable examples
EXAMPLES = ROOT / "examples"
