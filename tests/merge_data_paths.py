"""Where the merge tests find the real NGSIM data (../shared beside the clone; never copied here)."""

from pathlib import Path

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared/ngsim/us101-merges"
