"""Gridworld figures: numbers readable on every cell (black on pale, white on dark) and a policy legend."""

from __future__ import annotations

import numpy as np
import pytest

from safeopt.envs import GridWorld
from safeopt.plots.grid import draw_policy, draw_values, new_figure, save_figure, text_colour


@pytest.mark.parametrize("rgba,expect", [((1, 1, 1, 1), "k"), ((0, 0, 0, 1), "w"), ((0.993, 0.906, 0.144, 1), "k"),
                                         ((0.267, 0.005, 0.329, 1), "w"), ((0.95, 0.45, 0.45, 1), "k")])
def test_text_colour_by_luminance(rgba, expect):
    assert text_colour(rgba) == expect


@pytest.mark.parametrize("cmap", ["viridis", "magma", "Reds"])
def test_values_are_dark_on_pale_cells_and_light_on_dark_cells(cmap):
    grid = GridWorld(4, 4)
    values = np.linspace(0.0, 1.0, grid.n_states)
    fig, axes = new_figure(1)
    im = draw_values(axes[0], grid, values, cmap=cmap)
    texts = axes[0].texts
    assert len(texts) == grid.n_states
    for t in texts:
        x, y = t.get_position()
        rgba = im.cmap(im.norm(values[int(y) * grid.n_cols + int(x)]))
        lum = 0.2126 * rgba[0] + 0.7152 * rgba[1] + 0.0722 * rgba[2]
        colour = t.get_color()
        if lum > 0.7:
            assert colour == "k"
        if lum < 0.2:
            assert colour == "w"
    assert {t.get_color() for t in texts} == {"k", "w"}  # both ends of the scale occur


def test_policy_grid_has_a_legend(tmp_path):
    grid = GridWorld(5, 5)
    fig, axes = new_figure(2)
    draw_policy(axes[0], grid, np.zeros(grid.n_states, dtype=int), title="deterministic")
    marked = np.zeros(grid.n_states, dtype=bool)
    marked[3] = True
    draw_policy(axes[1], grid, np.full((grid.n_states, 5), 0.2), title="stochastic", marked=marked,
                marked_label="unsafe")
    labels0 = [t.get_text() for t in axes[0].get_legend().get_texts()]
    labels1 = [t.get_text() for t in axes[1].get_legend().get_texts()]
    assert labels0 == ["action", "stay", "forbidden", "terminal"]
    assert labels1 == ["most likely action", "stay", "forbidden", "terminal", "unsafe"]
    assert axes[1].get_title() == "stochastic"
    path = save_figure(fig, tmp_path / "p.png")
    assert path.stat().st_size > 0
