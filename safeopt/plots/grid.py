"""Gridworld figures: value heat maps and policies drawn as arrows, with marked cells."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["draw_values", "draw_policy", "new_figure", "save_figure", "text_colour"]

#: Relative luminance above which a cell is pale and its number is printed black (else white).
PALE = 0.5
_FORBIDDEN = (0.95, 0.45, 0.45)
_TERMINAL = (0.55, 0.85, 0.55)
_MARKED = (1.0, 0.93, 0.45)

# (d_col, d_row) arrow directions per action RIGHT, LEFT, UP, DOWN (row 0 at the top)
_ARROWS = {0: (1, 0), 1: (-1, 0), 2: (0, -1), 3: (0, 1)}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def text_colour(rgba) -> str:
    """``"k"`` on a pale cell colour, ``"w"`` on a dark one, by relative luminance
    ``0.2126 R + 0.7152 G + 0.0722 B`` (sRGB components in ``[0, 1]``, gamma-decoded)."""
    rgb = np.clip(np.asarray(rgba, dtype=float)[:3], 0.0, 1.0)
    lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    lum = float(lin @ np.array([0.2126, 0.7152, 0.0722]))
    return "k" if lum > PALE**2.2 else "w"


def draw_values(ax, grid, values, *, title: str = "", cmap: str = "viridis", annotate: bool | None = None):
    """Heat map of a per-state array ``values`` of shape ``(S,)`` on ``grid`` (row 0 at the top).

    With ``annotate`` (default: grids of at most 100 cells) each cell shows its value, in black on pale
    cells and white on dark ones (:func:`text_colour`).
    """
    V = np.asarray(values, dtype=float).reshape(grid.n_rows, grid.n_cols)
    im = ax.imshow(V, cmap=cmap)
    if annotate is None:
        annotate = grid.n_states <= 100
    if annotate:
        for (r, c), v in np.ndenumerate(V):
            colour = text_colour(im.cmap(im.norm(v))) if np.isfinite(v) else "k"
            ax.text(c, r, f"{v:.2f}", ha="center", va="center", fontsize=7, color=colour)
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    return im


def draw_policy(ax, grid, policy, *, title: str = "", marked=None, marked_label: str = "unsafe"):
    """Arrows for a deterministic ``(S,)`` or stochastic ``(S, A)`` policy (the most likely action).

    ``marked``: optional boolean mask ``(S,)`` of cells shaded yellow (for example the unsafe set),
    named ``marked_label`` in the legend. Forbidden cells are drawn red, terminal cells green; "stay" is
    drawn as a dot. A legend below the grid names the colours and symbols.
    """
    pi = np.asarray(policy)
    act = pi if pi.ndim == 1 else np.argmax(pi, axis=1)
    shade = np.ones((grid.n_rows, grid.n_cols, 3))
    if marked is not None:
        shade[np.asarray(marked).reshape(grid.n_rows, grid.n_cols)] = _MARKED
    shade[grid.forbidden_mask.reshape(grid.n_rows, grid.n_cols)] = _FORBIDDEN
    shade[grid.terminal_mask.reshape(grid.n_rows, grid.n_cols)] = _TERMINAL
    ax.imshow(shade)
    cols, rows = np.meshgrid(np.arange(grid.n_cols), np.arange(grid.n_rows))
    a = act.reshape(grid.n_rows, grid.n_cols)
    dx = np.vectorize(lambda k: _ARROWS.get(int(k), (0, 0))[0])(a).astype(float)
    dy = np.vectorize(lambda k: _ARROWS.get(int(k), (0, 0))[1])(a).astype(float)
    show = ~grid.terminal_mask.reshape(grid.n_rows, grid.n_cols)
    moving = show & ((dx != 0) | (dy != 0))
    ax.quiver(cols[moving], rows[moving], dx[moving], dy[moving], angles="xy", scale_units="xy",
              scale=2.2, pivot="middle", width=0.006)
    stay = show & ~moving
    ax.plot(cols[stay], rows[stay], "k.", markersize=4)
    ax.set_xlim(-0.5, grid.n_cols - 0.5)
    ax.set_ylim(grid.n_rows - 0.5, -0.5)
    ax.tick_params(which="both", length=0)
    ax.set_xticks(np.arange(-0.5, grid.n_cols, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, grid.n_rows, 1), minor=True)
    ax.grid(which="minor", color="0.7", linewidth=0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title)
    _policy_legend(ax, marked_label if marked is not None else None, pi.ndim == 2)


def _policy_legend(ax, marked_label: str | None, stochastic: bool) -> None:
    """Legend below a policy grid: cell colours, the arrow and the dot."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    arrow = "most likely action" if stochastic else "action"
    handles = [Line2D([], [], marker=r"$\rightarrow$", color="k", linestyle="none", markersize=10, label=arrow),
               Line2D([], [], marker=".", color="k", linestyle="none", markersize=6, label="stay"),
               Patch(facecolor=_FORBIDDEN, edgecolor="0.5", label="forbidden"),
               Patch(facecolor=_TERMINAL, edgecolor="0.5", label="terminal")]
    if marked_label is not None:
        handles.append(Patch(facecolor=_MARKED, edgecolor="0.5", label=marked_label))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=3, fontsize=7,
              frameon=False, handletextpad=0.4, columnspacing=1.0)


def save_figure(fig, path: Path, *, dpi: int = 120, tight: bool = True) -> Path:
    """Write ``fig`` as PNG atomically (temp file in the same folder, then rename) and close it.

    The one way safeopt saves a figure: ``dpi`` dots per inch; ``tight`` crops the margins
    (``bbox_inches="tight"``).
    """
    from safeopt.files import atomic_path

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight" if tight else None, format="png")
    finally:
        _pyplot().close(fig)
    return Path(path)


def new_figure(n_panels: int, *, size: float = 4.0):
    """A figure with ``n_panels`` axes in a row."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, n_panels, figsize=(size * n_panels, size))
    return fig, np.atleast_1d(axes)
