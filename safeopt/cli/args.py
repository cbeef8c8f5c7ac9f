"""Argument types of the ``safeopt`` command line: numbers are checked when the arguments are parsed.

Each function takes the text of one argument and returns its value, or raises
``argparse.ArgumentTypeError``, which argparse reports as ``safeopt CMD: error: argument --x: ...``
with the usage line (exit code 2) before anything runs. No value silently means "the default".
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

__all__ = ["positive_int", "nonnegative_int", "probability", "open_probability", "positive_float",
           "finite_float", "int_in_range"]


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """A whole number >= 1 (a count: epochs, demonstrations, merges, grid size, frames)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """A whole number >= 0 (a seed)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {value}")
    return value


def int_in_range(low: int, high: int, *, hint: str = ""):
    """The type of a whole number in [low, high] (``hint`` is appended to the error)."""

    def parse(text: str) -> int:
        value = _int(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be a whole number from {low} to {high}, got {value}{hint}")
        return value

    parse.__name__ = f"int_{low}_{high}"
    return parse


def probability(text: str) -> float:
    """A number in [0, 1]."""
    value = _float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {value:g}")
    return value


def open_probability(text: str) -> float:
    """A number in (0, 1)."""
    value = _float(text)
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"must lie strictly between 0 and 1, got {value:g}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _float(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {value:g}")
    return value


def finite_float(text: str) -> float:
    """Any finite number."""
    return _float(text)


def add_output_options(p: argparse.ArgumentParser, default_out: str) -> None:
    """``--out`` (the output folder, default ``default_out``) and ``--force`` (replace what it holds), the
    same for every command that writes a results folder."""
    p.add_argument("--out", type=Path, default=Path(default_out), help=f"output folder (default: {default_out})")
    p.add_argument("--force", action="store_true", help="replace what --out holds with this run's results")
