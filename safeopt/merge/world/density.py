"""The density audit of the closed world's target lane: lane-5 vehicles in the merge region per frame.

The density is measured the way the closed world realises it: on the runs of
:func:`~safeopt.merge.world.lane5.simulate_file` (every vehicle of one file moved by the closed
world's rules, no ego), counting per NGSIM frame the vehicles whose front is in lane 5 (Local_X <
58.7 ft, the lane line, and right of 46.7 ft; merged cars included) with Local_Y in
:data:`~safeopt.merge.world.lane5.REGION_FT`, over the frames of the file's merges. It is compared
with the **implied** density of the spacing around the mergers (the region's length over the median
of ``front_gap + front length``) and with the count on the records alone (a lane-5 car counts only
at the frames it was recorded)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from safeopt.merge.data import Merge
from safeopt.merge.world.fill import Fill, is_synthetic, measured_samples
from safeopt.merge.world.lane5 import LANE5_MAX_X_FT, LANE5_MIN_X_FT, REGION_FT, FileRun
from safeopt.merge.world.tracks import Tracks

__all__ = ["records_density", "density_table", "density_figure", "episode_density"]


def _window(merges: Sequence[Merge], source: str) -> tuple[int, int]:
    """First and last NGSIM frame of the file's merges."""
    own = [m for m in merges if m.source == source]
    return min(int(m.frame[0]) for m in own), max(int(m.frame[-1]) for m in own)


def records_density(tracks: Tracks, source: str, frames: np.ndarray) -> np.ndarray:
    """(F,) recorded vehicles of ``source`` in lane 5 in the region at each of ``frames``
    (consecutive), counting a vehicle only at its recorded frames."""
    t = tracks.track_of_record
    m = ((tracks.source[t] == source) & ~is_synthetic(tracks.kind[t])
         & (tracks.x >= LANE5_MIN_X_FT) & (tracks.x < LANE5_MAX_X_FT)
         & (tracks.y >= REGION_FT[0]) & (tracks.y <= REGION_FT[1]))
    k = tracks.frame[m] - frames[0]
    k = k[(k >= 0) & (k < frames.size)]
    return np.bincount(k, minlength=frames.size).astype(float)


def _stats(run: FileRun, w: np.ndarray, count: np.ndarray) -> tuple[float, float, float]:
    c = count[w]
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.where(run.count[w] > 0, run.speed_sum[w] / run.count[w], np.nan)
    return float(np.median(c)), float(np.quantile(c, 0.9)), float(np.nanmedian(speed))


def density_table(off: Fill, merges: Sequence[Merge], on: Fill | None = None, *,
                  episodes_off: pd.DataFrame | None = None, episodes_on: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per file: lane-5 vehicles in the merge region per frame (median, p90) and their median speed
    (ft/s), over the frames of the file's merges, on the records alone (``records_``), in the file's
    closed run of the recorded tracks (``recorded_``, from ``off``: with the mean counts on lead-ins,
    records and past them) and, given ``on``, with the fill (``filled_``, with ``synthetic_mean``);
    given :func:`episode_density` frames, as the closed episodes realise it without and with the fill
    (``episodes_recorded_``, ``episodes_filled_``: median, mean, speed, and ``file_run_mean``: the
    file run's mean count at the same frames, the ground the episodes start from); the recorded lane-5 speed
    (median), the merge spacing, the implied density and the ratios to it (``*_vs_implied``)."""
    rows = []
    length = REGION_FT[1] - REGION_FT[0]
    for source, run in off.runs.items():
        f_lo, f_hi = _window(merges, source)
        w = (run.frames >= f_lo) & (run.frames <= f_hi)
        s = measured_samples(off.tracks, merges, source)
        rec = records_density(off.tracks, source, run.frames)
        row = {"file": source, "records_median": float(np.median(rec[w])),
               "records_p90": float(np.quantile(rec[w], 0.9))}
        row["recorded_median"], row["recorded_p90"], row["recorded_speed_ft_s"] = _stats(run, w, run.count)
        for name in ("lead_in", "records", "past"):
            row[f"recorded_{name}_mean"] = float(np.mean(getattr(run, f"count_{name}")[w]))
        if on is not None:
            r_on = on.runs[source]
            w_on = (r_on.frames >= f_lo) & (r_on.frames <= f_hi)
            row["filled_median"], row["filled_p90"], row["filled_speed_ft_s"] = _stats(r_on, w_on, r_on.count)
            row["synthetic_mean"] = float(np.mean(r_on.count_synthetic[w_on]))
            row["synthetic_vehicles"] = int(r_on.entered.sum())
            row["synthetic_removed"] = int(on.removed[source])
        row["lane5_speed_ft_s"] = float(np.median(s["speed"]))
        row["spacing_ft"] = float(np.median(s["spacing_ft"]))
        row["implied"] = length / row["spacing_ft"]
        row["recorded_vs_implied"] = row["recorded_median"] / row["implied"] - 1.0
        if on is not None:
            row["filled_vs_implied"] = row["filled_median"] / row["implied"] - 1.0
        for name, ep, r in (("recorded", episodes_off, run), ("filled", episodes_on, on.runs[source] if on else None)):
            if ep is not None and r is not None:
                g = ep[ep.file == source]
                k = np.clip(g.frame.to_numpy() - r.frames[0], 0, r.frames.size - 1)
                row[f"episodes_{name}_file_run_mean"] = float(r.count[k].mean())
                row[f"episodes_{name}_median"] = float(g["count"].median())
                row[f"episodes_{name}_mean"] = float(g["count"].mean())
                row[f"episodes_{name}_speed_ft_s"] = float(g.speed_ft_s.median())
                row[f"episodes_{name}_vs_implied"] = row[f"episodes_{name}_median"] / row["implied"] - 1.0
        rows.append(row)
    return pd.DataFrame(rows)


def _nan_smooth(c: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Moving mean of ``c`` ignoring NaN (NaN where the window holds none)."""
    ok = ~np.isnan(c)
    num = np.convolve(np.where(ok, c, 0.0), kernel, mode="same")
    den = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0.5 * kernel.sum(), num / den, np.nan)


def density_figure(off: Fill, merges: Sequence[Merge], on: Fill | None = None, *,
                   episodes_off: pd.DataFrame | None = None, episodes_on: pd.DataFrame | None = None):
    """Lane-5 vehicles in the merge region over time per file (5 s means): on the records, in the
    file's closed run of the recorded tracks and with the fill, in the closed episodes (mean over the
    episodes at each frame, :func:`episode_density`), with the implied density; returns the
    matplotlib figure."""
    import matplotlib.pyplot as plt

    table = density_table(off, merges, on).set_index("file")
    files = list(table.index)
    fig, axes = plt.subplots(len(files), 1, figsize=(10, 2.8 * len(files)), squeeze=False)
    kernel = np.ones(50) / 50
    for ax, source in zip(axes[:, 0], files):
        run = off.runs[source]
        f_lo, f_hi = _window(merges, source)
        series = [("records alone", run.frames, records_density(off.tracks, source, run.frames), "0.6"),
                  ("file run (planned, no ego), fill off", run.frames, run.count, "goldenrod")]
        if on is not None:
            r_on = on.runs[source]
            series.append((f"file run, fill on (seed {on.seed})", r_on.frames, r_on.count, "tab:purple"))
        for label, ep, colour in (("episodes, fill off", episodes_off, "tab:orange"),
                                  ("episodes, fill on", episodes_on, "tab:green")):
            if ep is not None and (ep.file == source).any():
                g = ep[ep.file == source].groupby("frame")["count"].mean()
                grid = np.arange(f_lo, f_hi + 1)
                c = g.reindex(grid).to_numpy()
                series.append((label, grid, c, colour))
        for label, fr, c, colour in series:
            w = (fr >= f_lo) & (fr <= f_hi)
            smooth = _nan_smooth(c, kernel)
            ax.plot((fr[w] - f_lo) / 600.0, smooth[w], color=colour, lw=1, label=label)
        ax.axhline(table.loc[source, "implied"], color="k", ls="--", lw=1, label="implied by the merge spacing")
        ax.set_title(f"{source}: lane-5 vehicles in Local_Y {REGION_FT[0]:.0f}-{REGION_FT[1]:.0f} ft (5 s means)")
        ax.set_ylabel("vehicles")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("minutes since the file's first merge")
    fig.tight_layout()
    return fig


def episode_density(world) -> pd.DataFrame:
    """The lane-5 density as the episodes of ``world`` (a closed
    :class:`~safeopt.merge.world.traffic.EpisodeWorld`) realise it, with the ego driving the
    human's recorded positions (the world reacts to it as to any ego): one row per episode and
    state of the human's recording, with ``merge_id``, ``file``, ``frame`` (NGSIM), ``count``
    (lane-5 vehicles in the region, the ego included), ``synthetic`` (of them) and ``speed_ft_s``
    (their mean speed, NaN with none)."""
    from safeopt.merge.scene import VehicleBatch
    from safeopt.merge.world.motion import advance, initial_state

    state = initial_state(world)
    n, T = world.n, int(world.n_frames.max())
    hx, hy = np.nan_to_num(world.human_x), np.nan_to_num(world.human_y)
    syn = is_synthetic(world.kind)
    count, n_syn, v_sum = np.zeros((n, T)), np.zeros((n, T)), np.zeros((n, T))
    for t in range(T):
        live = t < world.n_frames
        step = np.stack([hx[:, t + 1] - hx[:, t], hy[:, t + 1] - hy[:, t]], axis=1) if t + 1 < hx.shape[1] \
            else np.zeros((n, 2))
        ego = VehicleBatch(x=hx[:, t], y=hy[:, t], vx=step[:, 0], vy=step[:, 1], length=world.ego_length,
                           width=world.ego_width, present=live)
        m = (state["present"] & (state["x"] >= LANE5_MIN_X_FT) & (state["x"] < LANE5_MAX_X_FT)
             & (state["y"] >= REGION_FT[0])
             & (state["y"] <= REGION_FT[1]))
        e = (live & (hx[:, t] >= LANE5_MIN_X_FT) & (hx[:, t] < LANE5_MAX_X_FT) & (hy[:, t] >= REGION_FT[0])
             & (hy[:, t] <= REGION_FT[1]))
        count[:, t] = m.sum(axis=1) + e
        n_syn[:, t] = (m & syn).sum(axis=1)
        v_sum[:, t] = np.where(m, 10.0 * state["vy"], 0.0).sum(axis=1) + np.where(e, 10.0 * step[:, 1], 0.0)
        if t + 1 < T:
            state = advance(world, t, state, ego, world.config.idm)
    i, t = np.nonzero(np.arange(T)[None, :] < world.n_frames[:, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.where(count[i, t] > 0, v_sum[i, t] / count[i, t], np.nan)
    ids = np.array(world.merge_ids)[i]
    return pd.DataFrame({"merge_id": ids, "file": [m.split(":")[0] + ".csv" for m in ids],
                         "frame": world.frame0[i] + t, "count": count[i, t], "synthetic": n_syn[i, t],
                         "speed_ft_s": speed})
