"""The gridworld of thesis section 4.3, as an :class:`~safeopt.MDP` builder and a ``gymnasium.Env``.

Cells are indexed ``s = row * n_cols + col`` with row 0 the TOP row. Actions: ``RIGHT=0, LEFT=1,
UP=2, DOWN=3, STAY=4``. With probability ``slip`` the chosen action is replaced by one drawn uniformly
from all five (so the intended move happens with probability ``1 - slip + slip / 5``); a move off the
grid leaves the agent in place. Terminal cells are absorbing.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from safeopt.errors import ModelError
from safeopt.mdp.model import MDP

__all__ = ["GridWorld", "GridWorldEnv", "RIGHT", "LEFT", "UP", "DOWN", "STAY", "ACTION_NAMES"]

RIGHT, LEFT, UP, DOWN, STAY = range(5)
ACTION_NAMES = ("right", "left", "up", "down", "stay")
_MOVES = np.array([(0, 1), (0, -1), (-1, 0), (1, 0), (0, 0)])  # (d_row, d_col) per action


def _cells(cells, n_rows: int, n_cols: int, name: str) -> tuple[tuple[int, int], ...]:
    out = []
    for c in cells:
        try:
            r, col = (int(v) for v in c)
        except (TypeError, ValueError) as exc:
            raise ModelError(f"{name} must be a list of (row, col) pairs; got {c!r}.") from exc
        if not (0 <= r < n_rows and 0 <= col < n_cols):
            raise ModelError(f"{name} cell {(r, col)} lies outside the {n_rows}x{n_cols} grid.")
        out.append((r, col))
    return tuple(sorted(set(out)))


@dataclass(frozen=True)
class GridWorld:
    """An ``n_rows x n_cols`` slippery gridworld with forbidden and terminal cells.

    ``forbidden`` and ``terminal`` are iterables of ``(row, col)``; ``None`` gives the thesis's defaults
    (forbidden: the top-right cell; terminal: the bottom-right cell). Forbidden cells are ordinary
    (non-absorbing) states: what makes them forbidden is the reward and the safety layer.
    """

    n_rows: int = 5
    n_cols: int = 5
    slip: float = 0.3
    forbidden: Iterable[tuple[int, int]] | None = None
    terminal: Iterable[tuple[int, int]] | None = None
    _P: sp.csr_matrix = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if int(self.n_rows) < 1 or int(self.n_cols) < 1:
            raise ModelError(f"the grid needs at least one row and one column; got {self.n_rows}x{self.n_cols}.")
        object.__setattr__(self, "n_rows", int(self.n_rows))
        object.__setattr__(self, "n_cols", int(self.n_cols))
        if not (0.0 <= float(self.slip) <= 1.0):
            raise ModelError(f"slip must lie in [0, 1]; got {self.slip}.")
        fb = [(0, self.n_cols - 1)] if self.forbidden is None else self.forbidden
        tm = [(self.n_rows - 1, self.n_cols - 1)] if self.terminal is None else self.terminal
        object.__setattr__(self, "forbidden", _cells(fb, self.n_rows, self.n_cols, "forbidden"))
        object.__setattr__(self, "terminal", _cells(tm, self.n_rows, self.n_cols, "terminal"))
        if set(self.forbidden) & set(self.terminal):
            raise ModelError(f"cells {sorted(set(self.forbidden) & set(self.terminal))} are both forbidden "
                             "and terminal; a cell can be only one of them.")
        object.__setattr__(self, "_P", self._build_transitions())

    # ------------------------------------------------------------------ indexing
    @property
    def n_states(self) -> int:
        return self.n_rows * self.n_cols

    @property
    def n_actions(self) -> int:
        return 5

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n_rows, self.n_cols)

    def state(self, row: int, col: int) -> int:
        """State index of cell ``(row, col)``."""
        if not (0 <= row < self.n_rows and 0 <= col < self.n_cols):
            raise ModelError(f"cell {(row, col)} lies outside the {self.n_rows}x{self.n_cols} grid.")
        return int(row) * self.n_cols + int(col)

    def coords(self, s: int) -> tuple[int, int]:
        """Cell ``(row, col)`` of state ``s``."""
        if not (0 <= s < self.n_states):
            raise ModelError(f"state {s} is not in [0, {self.n_states}).")
        return divmod(int(s), self.n_cols)

    def _mask(self, cells) -> np.ndarray:
        m = np.zeros(self.n_states, dtype=bool)
        for r, c in cells:
            m[r * self.n_cols + c] = True
        return m

    @property
    def forbidden_mask(self) -> np.ndarray:
        return self._mask(self.forbidden)

    @property
    def terminal_mask(self) -> np.ndarray:
        return self._mask(self.terminal)

    # ------------------------------------------------------------------ dynamics
    def _build_transitions(self) -> sp.csr_matrix:
        S, A = self.n_states, 5
        rows, cols = np.divmod(np.arange(S), self.n_cols)
        # dest[s, m]: where move m takes s (off-grid moves stay)
        r2 = np.clip(rows[:, None] + _MOVES[None, :, 0], 0, self.n_rows - 1)
        c2 = np.clip(cols[:, None] + _MOVES[None, :, 1], 0, self.n_cols - 1)
        dest = r2 * self.n_cols + c2  # (S, 5)
        # P(s'|s, a) = (1 - slip) [s' = dest[s, a]] + slip / 5 * sum_m [s' = dest[s, m]]
        sa = np.arange(S * A)
        s_of = sa // A
        a_of = sa % A
        row_idx = np.concatenate([sa, np.repeat(sa, 5)])
        col_idx = np.concatenate([dest[s_of, a_of], dest[s_of].ravel()])
        val = np.concatenate([np.full(S * A, 1.0 - self.slip), np.full(S * A * 5, self.slip / 5)])
        term = self.terminal_mask
        keep = ~term[row_idx // A]  # terminal rows are replaced by self-loops below
        row_idx, col_idx, val = row_idx[keep], col_idx[keep], val[keep]
        t_pairs = np.flatnonzero(term[s_of])
        row_idx = np.concatenate([row_idx, t_pairs])
        col_idx = np.concatenate([col_idx, s_of[t_pairs]])
        val = np.concatenate([val, np.ones(t_pairs.size)])
        P = sp.csr_matrix((val, (row_idx, col_idx)), shape=(S * A, S))
        P.sum_duplicates()
        P.eliminate_zeros()
        return P

    @property
    def P(self) -> sp.csr_matrix:
        """Sparse ``(S*A, S)`` transition matrix (row ``s*5 + a``)."""
        return self._P

    def to_mdp(self, R, *, d0=None, gamma: float = 1.0) -> MDP:
        """The MDP with rewards ``R`` (``(S,)`` per state or ``(S, A)``; terminal rewards set to 0).

        ``d0`` defaults to uniform over the non-terminal cells; ``gamma`` defaults to 1 (the thesis's
        episodic setting).
        """
        R = np.asarray(R, dtype=float)
        S = self.n_states
        if R.shape == (S,):
            R = np.repeat(R[:, None], 5, axis=1)
        elif R.shape != (S, 5):
            raise ModelError(f"R must have shape ({S},) or ({S}, 5); got {R.shape}.")
        R = R.copy()
        term = self.terminal_mask
        R[term] = 0.0
        if d0 is None:
            d0 = (~term).astype(float)
            d0 /= d0.sum()
        return MDP(self._P, R, d0, gamma, term)

    def random_reward(self, rng: np.random.Generator, *, low: float = -1.0, high: float = -0.1) -> np.ndarray:
        """A random per-state reward ``(S,)``: uniform on ``[low, high]`` (``high < 0``) on ordinary cells,
        below every ordinary cell on forbidden cells (``low - U[0.5, 1] * (high - low)``), 0 on terminal cells.

        Strictly negative on non-terminal cells, so that every improper policy has value ``-inf`` and the
        SSP is well posed (thesis section 4.3).
        """
        if not high < 0 or not low < high:
            raise ModelError(f"need low < high < 0 for a well-posed SSP reward; got low={low}, high={high}.")
        r = rng.uniform(low, high, size=self.n_states)
        fb = self.forbidden_mask
        r[fb] = low - rng.uniform(0.5, 1.0, size=int(fb.sum())) * (high - low)
        r[self.terminal_mask] = 0.0
        return r

    def coordinates(self) -> np.ndarray:
        """``(S, 2)`` array of ``(row, col)`` per state."""
        return np.stack(np.divmod(np.arange(self.n_states), self.n_cols), axis=1)


def _gym():
    try:
        import gymnasium
    except ImportError as exc:  # pragma: no cover - gymnasium is a dependency
        raise ModelError("GridWorldEnv needs gymnasium: pip install gymnasium") from exc
    return gymnasium


class GridWorldEnv(_gym().Env):
    """A ``gymnasium.Env`` over a :class:`GridWorld` with a per-state or per-pair reward.

    Observations are state indices (``Discrete(S)``), actions ``Discrete(5)``. An episode terminates on a
    terminal cell and is truncated after ``max_steps``. Resetting draws the start state from ``d0``
    (default: uniform over non-terminal cells) with the env's seeded generator.
    """

    metadata = {"render_modes": ["ansi"]}

    def __init__(self, grid: GridWorld | None = None, R=None, *, d0=None, max_steps: int = 200,
                 render_mode: str | None = None) -> None:
        gym = _gym()
        self.grid = GridWorld() if grid is None else grid
        if R is None:
            R = -np.ones(self.grid.n_states)
        self.mdp = self.grid.to_mdp(R, d0=d0)
        self.observation_space = gym.spaces.Discrete(self.grid.n_states)
        self.action_space = gym.spaces.Discrete(5)
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self._s = 0
        self._t = 0

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        self._s = int(self.np_random.choice(self.grid.n_states, p=self.mdp.d0))
        self._t = 0
        return self._s, {}

    def step(self, action):
        a = int(action)
        if not self.action_space.contains(a):
            raise ModelError(f"action {action!r} is not in [0, 5).")
        A = 5
        row = self.mdp.P[self._s * A + a]
        reward = float(self.mdp.R[self._s, a])
        self._s = int(self.np_random.choice(row.indices, p=row.data))
        self._t += 1
        terminated = bool(self.mdp.terminal[self._s])
        truncated = (not terminated) and self._t >= self.max_steps
        return self._s, reward, terminated, truncated, {}

    def render(self):
        rows = []
        fb, tm = self.grid.forbidden_mask, self.grid.terminal_mask
        for r in range(self.grid.n_rows):
            line = ""
            for c in range(self.grid.n_cols):
                s = r * self.grid.n_cols + c
                line += "A" if s == self._s else ("X" if fb[s] else ("T" if tm[s] else "."))
            rows.append(line)
        return "\n".join(rows)
