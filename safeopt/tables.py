"""The one Markdown table formatter of safeopt's reports (``planning.md``, ``summary.md``, ...).

:func:`markdown_table` turns rows (a DataFrame, or dicts with the given columns) into a Markdown
table; how numbers are shown is one of three named styles, so that each report keeps its look while
no table is formatted anywhere else.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

__all__ = ["NUMBER_STYLES", "markdown_table", "format_value"]


def _fixed(v):
    """Fixed 4 decimals; scientific below 1e-3 or from 1e5; ``nan`` as ``-``."""
    if isinstance(v, float):
        if v != v:
            return "-"
        return f"{v:.3e}" if (v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5)) else f"{v:.4f}"
    return str(v)


def _general(v):
    """4 significant digits (2 in scientific notation below 1e-3); booleans as yes / no."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return str(v)


def _short(v):
    """3 significant digits below 1, 2 decimals from 1; ``nan`` as ``-``, infinities as ``inf``."""
    if isinstance(v, (float, np.floating)):
        return "-" if np.isnan(v) else "inf" if np.isinf(v) else f"{v:.3g}" if abs(v) < 1 else f"{v:.2f}"
    return str(v)


#: Number styles by name: ``fixed`` (the planning and imitation tables), ``general`` (the gridworld
#: safety table) and ``short`` (the merge reports).
NUMBER_STYLES: Mapping[str, Callable[[object], str]] = {"fixed": _fixed, "general": _general, "short": _short}


def format_value(value, style: str = "fixed") -> str:
    """One cell as :func:`markdown_table` writes it in ``style`` (a key of :data:`NUMBER_STYLES`)."""
    return _style(style)(value)


def _style(style: str) -> Callable[[object], str]:
    if style not in NUMBER_STYLES:
        from safeopt.errors import ModelError

        raise ModelError(f"unknown number style {style!r}; choose from {', '.join(NUMBER_STYLES)}")
    return NUMBER_STYLES[style]


def markdown_table(rows, columns: Sequence[str] | None = None, *, style: str = "fixed") -> str:
    """A Markdown table: a header, a rule and one line per row.

    Parameters
    ----------
    rows:
        A ``pandas.DataFrame`` (its columns, or ``columns`` of it) or an iterable of mappings
        (``columns`` required) or of sequences in the order of ``columns``.
    style:
        How numbers are written: a key of :data:`NUMBER_STYLES`.
    """
    if hasattr(rows, "itertuples"):  # a DataFrame
        frame = rows if columns is None else rows[list(columns)]
        columns = [str(c) for c in frame.columns]
        body: Iterable[Sequence] = frame.itertuples(index=False)
    else:
        if columns is None:
            from safeopt.errors import ModelError

            raise ModelError("markdown_table: give the columns of rows that are not a DataFrame")
        body = ([r[c] for c in columns] if isinstance(r, Mapping) else r for r in rows)
    fmt = _style(style)
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in body]
    return "\n".join(lines)
