"""What an experiment returns, and the one place where it is written: :class:`Report` and
:func:`write_report`.

A report holds tables (``pandas.DataFrame``, written as CSV), texts (Markdown and the like), figures
(callables that draw a matplotlib figure, saved as PNG), animations (callables that build a matplotlib
animation, saved as GIF) and artefacts (callables that write a file or folder themselves, such as a
trained network), each under its file name, plus the text the command line prints. Nothing is drawn or
written until :func:`write_report` runs, which writes each file atomically (a temporary file beside
it, then a rename); the command line calls it on a staging folder that replaces ``--out`` when the
run ends (:func:`safeopt.cli.output.run_folder`), so ``--out`` never holds half a report.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

__all__ = ["Figure", "Animation", "Report", "write_report"]


@dataclass(frozen=True)
class Figure:
    """A figure to be drawn when the report is written: ``draw()`` returns a matplotlib figure,
    saved as PNG at ``dpi`` dots per inch, cropped to its content with ``tight``."""

    draw: Callable[[], object]
    dpi: int = 120
    tight: bool = True


@dataclass(frozen=True)
class Animation:
    """An animation to be drawn when the report is written: ``draw()`` returns ``(figure,
    matplotlib.animation.Animation)``, saved as GIF at ``fps`` frames per second."""

    draw: Callable[[], tuple[object, object]]
    fps: int = 5


@dataclass(frozen=True, eq=False)
class Report:
    """An experiment's results, by output file name (see the module docstring).

    ``printed``: the text shown on the terminal after the files are written (for example the main
    table); ``record``: entries for the run manifest ``run.json`` (for example the data's checksums);
    ``na_rep``: how the CSV tables write a missing number (pandas' default, an empty cell, or ``"nan"``).
    The files are written in this order: artefacts, tables, texts, figures, animations.
    """

    tables: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    texts: Mapping[str, str] = field(default_factory=dict)
    figures: Mapping[str, Figure] = field(default_factory=dict)
    animations: Mapping[str, Animation] = field(default_factory=dict)
    artefacts: Mapping[str, Callable[[Path], None]] = field(default_factory=dict)
    printed: str = ""
    record: Mapping[str, object] = field(default_factory=dict)
    na_rep: str = ""

    @property
    def files(self) -> list[str]:
        """Every file name the report writes, in writing order (an artefact may write more)."""
        return [*self.artefacts, *self.tables, *self.texts, *self.figures, *self.animations]


def _frames(name: str, log: Callable[[str], None]):
    """An animation's ``progress_callback``: a plain line every 1.5 s while its frames are written."""
    import time

    last = [time.perf_counter()]

    def report(i: int, n: int) -> None:
        if time.perf_counter() - last[0] >= 1.5:
            log(f"figure: {name} frame {i + 1}/{n}")
            last[0] = time.perf_counter()

    return report


def write_report(report: Report, folder: Path, *, log: Callable[[str], None] | None = None) -> list[Path]:
    """Write every file of ``report`` into ``folder`` (which must exist), each atomically; returns the
    paths of the files named in the report, in writing order. ``log`` (for example ``print``) gets one
    line per figure as it is drawn."""
    from safeopt.files import atomic_path, write_text_atomic
    from safeopt.plots.grid import save_figure

    folder = Path(folder)
    say = log or (lambda line: None)
    paths = []
    for name, write in report.artefacts.items():
        write(folder)
        paths.append(folder / name)
    for name, table in report.tables.items():
        with atomic_path(folder / name) as tmp:
            table.to_csv(tmp, index=False, na_rep=report.na_rep)
        paths.append(folder / name)
    for name, text in report.texts.items():
        paths.append(write_text_atomic(folder / name, text))
    for name, fig in report.figures.items():
        say(f"figure: {name}")
        paths.append(save_figure(fig.draw(), folder / name, dpi=fig.dpi, tight=fig.tight))
    for name, anim in report.animations.items():
        paths.append(_save_animation(anim, folder / name, say, progress=log is not None))
    return paths


def _save_animation(anim: Animation, path: Path, say: Callable[[str], None], *, progress: bool = False) -> Path:
    """Draw and save ``anim`` as a GIF at ``path`` (atomically); with ``progress``, plain lines while its
    frames are drawn and while the GIF is encoded (PillowWriter encodes every frame at the end)."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import PillowWriter

    from safeopt.files import atomic_path
    from safeopt.progress import heartbeat

    say(f"figure: {path.name}")
    fig, animation = anim.draw()
    # the writer renders each frame itself (savefig); skip the second full draw matplotlib's save loop
    # requests per frame (draw_idle), which drew every frame twice (the same pixels)
    fig.canvas.draw_idle = lambda *a, **k: None
    try:
        with atomic_path(path) as tmp, heartbeat(f"figure: {path.name}", enabled=progress):
            animation.save(tmp, writer=PillowWriter(fps=anim.fps), progress_callback=_frames(path.name, say))
    finally:
        plt.close(fig)
    return path
