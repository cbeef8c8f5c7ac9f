"""Where the time of the default ``safeopt merge`` goes: its stages, one by one, in one process.

The stages are those of the default run (``safeopt merge``: BC training, the human row, BC alone
and BC + rule / qp / qp-assist, in replay and closed traffic, the metrics and the scene GIF), called
through the same library functions: reading the data, building the tracks and each traffic's world,
training the BC network, each policy's rollouts per traffic mode, the per-episode metrics, and
writing the scene animation. Each stage is timed in process CPU seconds (``time.process_time``, the
figure to compare on a shared machine) and wall seconds; the table gives both and each stage's share
of the CPU total. One BLAS thread, as the simulator runs.

    python benchmarks/merge_pipeline.py [--data DIR] [--max-merges N] [--epochs E] [--no-gif]

``--max-merges`` and ``--epochs`` make a smaller run (the shares then differ from the default run's).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


class Stages:
    """Collects (stage, CPU s, wall s) rows."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, float, float]] = []

    @contextmanager
    def time(self, name: str):
        c0, w0 = time.process_time(), time.perf_counter()
        yield
        self.rows.append((name, time.process_time() - c0, time.perf_counter() - w0))
        print(f"  {name}: {self.rows[-1][1]:.2f} s CPU", file=sys.stderr, flush=True)

    def table(self) -> str:
        total = sum(r[1] for r in self.rows)
        lines = [f"{'stage':<34}{'CPU s':>8}{'wall s':>8}{'CPU %':>7}"]
        lines += [f"{n:<34}{c:>8.2f}{w:>8.2f}{100 * c / total:>7.1f}" for n, c, w in self.rows]
        lines.append(f"{'total':<34}{total:>8.2f}{sum(r[2] for r in self.rows):>8.2f}{100.0:>7.1f}")
        return "\n".join(lines)


def _gif(rollout, out: Path) -> None:
    """The scene GIF the CLI writes (one merge, every 2nd frame), as the CLI writes it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import PillowWriter

    from safeopt.merge.scene_figures import scene_animation

    fig, anim = scene_animation(rollout, 0, stride=2)
    fig.canvas.draw_idle = lambda *a, **k: None  # as the CLI: each frame drawn once
    anim.save(out, writer=PillowWriter(fps=5))
    plt.close(fig)


def run(args) -> Stages:
    st = Stages()
    with st.time("imports (numpy, pandas, torch, ...)"):
        import pandas as pd
        import torch  # noqa: F401
        from threadpoolctl import threadpool_limits

        from safeopt.merge.bc import BCConfig, train_bc
        from safeopt.merge.data import load_merges
        from safeopt.merge.filters.base import with_statistics
        from safeopt.merge.filters.registry import DEFAULT_FILTERS, make_filter
        from safeopt.merge.metrics import episode_metrics
        from safeopt.merge.sim import human_rollout, simulate
        from safeopt.merge.world.tracks import build_tracks
        from safeopt.merge.world.traffic import WorldConfig, episode_world
    with threadpool_limits(limits=1, user_api="blas"):
        with st.time("data: read and check the files"):
            merges = load_merges(args.data)
        ids = [m.merge_id for m in merges]
        step = max(1, len(ids) // args.max_merges) if args.max_merges else 1
        index = list(range(len(ids)))[::step][: args.max_merges or None]
        with st.time("world: tracks"):
            tracks = build_tracks(merges)
        with st.time("BC training"):
            bc = train_bc(merges, BCConfig(epochs=args.epochs))
        rollouts = []
        for traffic in ("replay", "closed"):
            with st.time(f"world: {traffic}"):
                world = episode_world(tracks, merges, replace(WorldConfig(), traffic=traffic), merge_index=index)
            if traffic == "replay":
                with st.time("rollouts: human (recorded)"):
                    rollouts.append(human_rollout(world))
            for name in ("bc",) + tuple(DEFAULT_FILTERS):
                flt = None if name == "bc" else with_statistics(make_filter(name))
                label = name if name == "bc" else f"bc+{name}"
                with st.time(f"rollouts: {label} {traffic}"):
                    rollouts.append(simulate(world, bc.policy, safety_filter=flt, name=label))
        with st.time("metrics (every run)"):
            pd.concat([episode_metrics(r) for r in rollouts], ignore_index=True)
    if not args.no_gif:
        with tempfile.TemporaryDirectory() as tmp, st.time("figure: scene GIF"):
            _gif(rollouts[-1], Path(tmp) / "scene.gif")
    return st


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(ROOT.parent / "shared/ngsim/us101-merges"), help="merge data folder")
    ap.add_argument("--max-merges", type=int, default=None, help="simulate only N merges (default: all 280)")
    ap.add_argument("--epochs", type=int, default=85, help="BC epochs at most (default 85, early stopping on)")
    ap.add_argument("--no-gif", action="store_true", help="skip the scene GIF")
    args = ap.parse_args()
    st = run(args)
    print("the default safeopt merge, stage by stage (process CPU and wall seconds, one BLAS thread)")
    print(st.table())


if __name__ == "__main__":
    main()
