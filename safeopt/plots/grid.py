"""Gridworld figures: value heat maps and policies drawn as arrows, with marked cells."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["draw_values", "draw_policy", "new_figure", "save_figure"]

# (d_col, d_row) arrow directions per action RIGHT, LEFT, UP, DOWN (row 0 at the top)
_ARROWS = {0: (1, 0), 1: (-1, 0), 2: (0, -1), 3: (0, 1)}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def draw_values(ax, grid, values, *, title: str = "", cmap: str = "viridis", annotate: bool | None = None):
    """Heat map of a per-state array ``values`` of shape ``(S,)`` on ``grid`` (row 0 at the top)."""
    V = np.asarray(values, dtype=float).reshape(grid.n_rows, grid.n_cols)
    im = ax.imshow(V, cmap=cmap)
    if annotate is None:
        annotate = grid.n_states <= 100
    if annotate:
        for (r, c), v in np.ndenumerate(V):
            ax.text(c, r, f"{v:.2f}", ha="center", va="center", fontsize=7, color="w")
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    return im


def draw_policy(ax, grid, policy, *, title: str = "", marked=None, marked_label: str = "unsafe"):
    """Arrows for a deterministic ``(S,)`` or stochastic ``(S, A)`` policy (the most likely action).

    ``marked``: optional boolean mask ``(S,)`` of cells shaded yellow (for example the unsafe set).
    Forbidden cells are drawn red, terminal cells green; "stay" is drawn as a dot.
    """
    pi = np.asarray(policy)
    act = pi if pi.ndim == 1 else np.argmax(pi, axis=1)
    shade = np.ones((grid.n_rows, grid.n_cols, 3))
    if marked is not None:
        shade[np.asarray(marked).reshape(grid.n_rows, grid.n_cols)] = (1.0, 0.93, 0.45)
    shade[grid.forbidden_mask.reshape(grid.n_rows, grid.n_cols)] = (0.95, 0.45, 0.45)
    shade[grid.terminal_mask.reshape(grid.n_rows, grid.n_cols)] = (0.55, 0.85, 0.55)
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
    ax.set_title(title + (f" (yellow: {marked_label})" if marked is not None else ""))


def save_figure(fig, path: Path) -> Path:
    """Write ``fig`` as PNG atomically (temp file in the same folder, then rename) and close it."""
    from safeopt.files import atomic_path

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
    finally:
        _pyplot().close(fig)
    return Path(path)


def new_figure(n_panels: int, *, size: float = 4.0):
    """A figure with ``n_panels`` axes in a row."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, n_panels, figsize=(size * n_panels, size))
    return fig, np.atleast_1d(axes)
