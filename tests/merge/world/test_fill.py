"""The closed world's synthetic lane-5 traffic: measured inflow, placed against the recorded tracks as
the closed world moves them (lead-ins and lead-outs included), seeded; the episodes as dense as the
planned ground they start from."""

import numpy as np
import pytest

from safeopt.errors import ModelError
from safeopt.merge.data import DEFAULT_OTHER_LENGTH_FT, load_merges
from safeopt.merge.report import trajectories_frame
from safeopt.merge.sim import simulate
from safeopt.merge.world.density import density_figure, density_table, episode_density
from safeopt.merge.world.entry import lead_ins
from safeopt.merge.world.fill import (
    KIND_SYNTHETIC,
    cached_fill,
    fill_tracks,
    fill_world,
    is_synthetic,
    world_tracks,
)
from safeopt.merge.world.idm import IDMParams
from safeopt.merge.world.lane5 import LANE5_X_FT
from safeopt.merge.world.past import lead_outs
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import ENTRY_Y_FT, WorldConfig, episode_world
from safeopt.merge.world_report import lane5_density_markdown
from tests.support.merge_worlds import constant, recorded_car
from tests.support.paths import DATA_DIR


@pytest.fixture(scope="module")
def real():
    merges = load_merges(DATA_DIR)
    tracks = build_tracks(merges)
    return merges, tracks, cached_fill(tracks, merges, "measured", seed=0)


def _syn_merges():
    """Three merging cars, each with a recorded yielding and front car 70 ft apart in lane 5."""
    return [recorded_car(f"syn:{i}", i, T=80, x0=66.0, y0=150.0 + 5 * i, step_x=-0.05, frame0=100 + 40 * i,
                         back=(54.0, 120.0 + 5 * i, 4.0), front=(54.0, 190.0 + 5 * i, 4.0)) for i in range(3)]


def _recorded_plans(tracks, source):
    """Flat (frame, x, y, length, width) of every recorded track of ``source`` where the closed world
    plans it: its lead-in (from lane 4 where it came from there), its records (linear across holes), its lead-out."""
    lead = lead_ins(tracks, IDMParams(), ENTRY_Y_FT)
    past = lead_outs(tracks, IDMParams(), lead)
    out = []
    for t in np.flatnonzero((tracks.source == source) & ~is_synthetic(tracks.kind)):
        s = slice(tracks.offsets[t], tracks.offsets[t + 1])
        f = tracks.frame[s]
        grid = np.arange(f[0], f[-1] + 1)
        o, n = lead.offset[t], lead.length[t]
        q, k = past.offset[t], past.length[t]
        fr = np.concatenate([np.arange(f[0] - n, f[0]), grid, f[-1] + 1 + np.arange(k)])
        x = np.concatenate([lead.x[o:o + n], np.interp(grid, f, tracks.x[s]), past.x[q:q + k]])
        y = np.concatenate([lead.y[o:o + n], np.interp(grid, f, tracks.y[s]), past.y[q:q + k]])
        out.append(np.stack([fr, x, y, np.full(fr.size, tracks.length[t]), np.full(fr.size, tracks.width[t])]))
    return np.concatenate(out, axis=1)


def test_fill_adds_synthetic_tracks_after_the_recorded_ones(real):
    merges, tracks, fill = real
    filled = fill.tracks
    assert filled.n > tracks.n
    assert not is_synthetic(filled.kind[: tracks.n]).any() and is_synthetic(filled.kind[tracks.n:]).all()
    np.testing.assert_array_equal(filled.offsets[: tracks.n + 1], tracks.offsets)
    first = filled.offsets[tracks.n:-1]
    assert np.all(filled.y[first] == ENTRY_Y_FT)  # every synthetic vehicle enters at the upstream edge
    rows = slice(filled.offsets[tracks.n], None)
    same_track = np.diff(filled.track_of_record[rows]) == 0
    assert np.all(np.diff(filled.frame[rows])[same_track] == 1)  # one record per frame
    assert np.all(filled.x[rows] == LANE5_X_FT)  # lane 5's centre


def test_no_synthetic_vehicle_overlaps_a_recorded_track_its_lead_in_or_lead_out(real):
    merges, tracks, fill = real
    filled, L, W = fill.tracks, DEFAULT_OTHER_LENGTH_FT, 6.0
    checked = 0
    for source, run in fill.runs.items():
        assert run.overlaps[run.entered].sum() == 0 and run.overlaps_synthetic[run.entered].sum() == 0
        plan = _recorded_plans(tracks, source)
        order = np.argsort(plan[0], kind="stable")
        pf, px, py, pl, pw = plan[:, order]
        rows = np.flatnonzero(is_synthetic(filled.kind[filled.track_of_record])
                              & (filled.source[filled.track_of_record] == source))
        sf, sy = filled.frame[rows], filled.y[rows]
        lo, hi = np.searchsorted(pf, sf, "left"), np.searchsorted(pf, sf, "right")
        width = int((hi - lo).max())
        j = np.minimum(lo[:, None] + np.arange(width)[None, :], pf.size - 1)
        valid = np.arange(width)[None, :] < (hi - lo)[:, None]
        lat = np.abs(LANE5_X_FT - px[j]) < 0.5 * (W + pw[j])
        lon = (sy[:, None] - L < py[j]) & (py[j] - pl[j] < sy[:, None])
        assert not np.any(valid & lat & lon), source
        # no cut-in: for 3 s after it enters, a recorded vehicle behind it in its lane is at least s0 back
        trk = filled.track_of_record[rows]
        age = np.arange(rows.size) - np.searchsorted(trk, trk, "left")
        young = (age < 30)[:, None] & valid & lat & (py[j] <= sy[:, None])
        assert np.all(np.where(young, sy[:, None] - L - py[j], np.inf) >= IDMParams().min_gap_ft), source
        checked += rows.size
    assert checked > 10_000


def test_synthetic_vehicles_never_overlap_each_other(real):
    merges, tracks, fill = real
    filled = fill.tracks
    syn = is_synthetic(filled.kind[filled.track_of_record])
    src, fr, y = filled.source[filled.track_of_record][syn], filled.frame[syn], filled.y[syn]
    order = np.lexsort((y, fr, src))
    same = (src[order][1:] == src[order][:-1]) & (fr[order][1:] == fr[order][:-1])
    gaps = np.diff(y[order]) - DEFAULT_OTHER_LENGTH_FT
    assert same.any() and np.all(gaps[same] > 0.0)


def test_density_in_the_episodes_is_the_planned_one(real):
    """The lane-5 density of the merge region as the closed episodes realise it is the one of the
    planned file run at the same frames: at state 0 exactly (an episode starts every recorded car the
    closed world has on the road then, those past their records included; before, it started only the
    cars on a lead-in or on their records: 7.7 / 9.1 / 14.7 against 12.1 / 14.7 / 33.3), and over the
    whole episodes within 1 % in each file, fill off and on (measured within 0.2 %; +4 / +8 / +17 % while
    cars past their records drove by IDM, docs/merging.md "The closed lane that slowed down"), within
    10 % of the density the merge spacing implies and at no less than 85 % of the recorded lane speed
    (measured 40.2 / 34.1 / 22.7 ft/s against 42.0 / 35.0 / 25.5)."""
    merges, tracks, fill = real
    off = cached_fill(tracks, merges, "none")
    ep_off = episode_density(episode_world(tracks, merges, WorldConfig(traffic="closed")))
    ep_on = episode_density(episode_world(tracks, merges, WorldConfig(traffic="closed", fill="measured")))
    table = density_table(off, merges, fill, episodes_off=ep_off, episodes_on=ep_on).set_index("file")
    assert list(table.index) == ["df1.csv", "df2.csv", "df3.csv"]
    assert np.all(table.records_median < 0.5 * table.implied)  # the records alone hold a fraction of it
    for name in ("recorded", "filled"):
        ratio = table[f"episodes_{name}_mean"] / table[f"episodes_{name}_file_run_mean"] - 1.0
        assert np.all(np.abs(ratio) <= 0.01), ratio
    first = ep_off.groupby("merge_id").frame.transform("min") == ep_off.frame
    start = ep_off[first]
    for source, run in off.runs.items():
        s = start[start.file == source]
        planned = run.count[np.clip(s.frame.to_numpy() - run.frames[0], 0, run.frames.size - 1)]
        assert s["count"].sum() == pytest.approx(planned.sum(), rel=0.01), source
    assert np.all(np.abs(table.episodes_recorded_vs_implied) <= 0.10)  # measured +2.8 / +8.9 / -8.3 %
    assert np.all(table.episodes_recorded_speed_ft_s >= 0.85 * table.lane5_speed_ft_s)
    assert np.all(table.episodes_filled_median >= table.episodes_recorded_median)
    assert np.all(table.episodes_filled_mean > table.episodes_recorded_mean)
    assert (ep_on.synthetic > 0).any() and not (ep_off.synthetic > 0).any()
    md = lane5_density_markdown(table.reset_index(), figure="lane5_density.png")
    assert "df3.csv" in md and "implied" in md and "lane5_density.png" in md


def test_same_seed_same_world_other_seed_other_world(real):
    merges = [m for m in real[0] if m.source == "df1.csv"]
    tracks = build_tracks(merges)
    filled = fill_tracks(tracks, merges, "measured", seed=5)
    again = fill_world(tracks, merges, "measured", seed=5).tracks  # not the cached one
    for name in ("frame", "y", "speed", "offsets", "source"):
        np.testing.assert_array_equal(getattr(again, name), getattr(filled, name))
    other = fill_tracks(tracks, merges, "measured", seed=6)
    assert other.n != filled.n or not np.array_equal(other.y, filled.y)


def test_fill_off_is_the_recorded_only_world():
    merges = _syn_merges()
    tracks = build_tracks(merges)
    assert world_tracks(tracks, merges, WorldConfig(traffic="closed", fill="none")) is tracks
    assert world_tracks(tracks, merges, WorldConfig(traffic="replay", fill="measured")) is tracks
    off = episode_world(tracks, merges, WorldConfig(traffic="closed", fill="none"))
    plain = episode_world(tracks, merges, WorldConfig(traffic="closed"))
    for name in ("track", "kind", "entry", "dx", "dy", "dvy", "length", "ly", "lvy", "lead_len"):
        np.testing.assert_array_equal(getattr(off, name), getattr(plain, name))
    on = episode_world(tracks, merges, WorldConfig(traffic="closed", fill="measured", fill_seed=3))
    assert is_synthetic(on.kind).any()
    for i in range(off.n):  # the recorded vehicles are the same ones, entering at the same state
        rec = on.track[i][(on.track[i] >= 0) & ~is_synthetic(on.kind[i])]
        np.testing.assert_array_equal(np.sort(rec), np.sort(off.track[i][off.track[i] >= 0]))
        ent_on = dict(zip(on.track[i], on.entry[i]))
        assert all(ent_on[t] == e for t, e in zip(off.track[i], off.entry[i]) if t >= 0)
    # the recorded tracks' lead-ins do not move for the fill
    filled = fill_tracks(tracks, merges, "measured", seed=3)
    a, b = lead_ins(tracks), lead_ins(filled)
    for t in range(tracks.n):
        np.testing.assert_array_equal(a.y[a.offset[t]:a.offset[t] + a.length[t]],
                                      b.y[b.offset[t]:b.offset[t] + b.length[t]])
    assert np.all(b.length[tracks.n:] == 0)


def test_synthetic_vehicles_are_flagged_in_the_trajectories():
    merges = _syn_merges()
    world = episode_world(build_tracks(merges), merges, WorldConfig(traffic="closed", fill="measured"))
    ro = simulate(world, constant(-0.02, 3.0))
    traj = trajectories_frame(ro)
    flags = traj[[c for c in traj.columns if c.endswith("_synthetic")]]
    assert flags.shape[1] > 0 and flags.to_numpy().any()
    tracks_flagged = np.unique(np.concatenate([traj[c.replace("_synthetic", "_track")][traj[c]] for c in flags]))
    kinds = {int(t): int(k) for t, k in zip(world.track.ravel(), world.kind.ravel())}
    assert all(kinds[int(t)] == KIND_SYNTHETIC for t in tracks_flagged)


def test_bad_fill_options_are_errors():
    merges = _syn_merges()
    tracks = build_tracks(merges)
    with pytest.raises(ModelError, match="fill"):
        fill_tracks(tracks, merges, "dense")
    with pytest.raises(ModelError, match="seed"):
        fill_tracks(tracks, merges, "measured", seed=-1)
    with pytest.raises(ModelError, match="WorldConfig.fill"):
        episode_world(tracks, merges, WorldConfig(traffic="closed", fill="more"))
    with pytest.raises(ModelError, match="recorded tracks"):
        fill_world(fill_tracks(tracks, merges, "measured", seed=1), merges, "measured")


def test_density_per_frame_and_figure(real, tmp_path):
    merges, tracks, fill = real
    off = cached_fill(tracks, merges, "none")
    run = fill.runs["df1.csv"]
    assert run.frames.shape == run.count.shape == run.speed_sum.shape and np.all(run.count >= 0)
    assert np.all(run.count == run.count_lead_in + run.count_records + run.count_past + run.count_synthetic)
    assert run.count_synthetic.sum() > 0 and off.runs["df1.csv"].count_synthetic.sum() == 0
    k, inside = run.syn_frame - run.frames[0], (run.syn_y >= 400.0) & (run.syn_y <= 1340.0)
    np.testing.assert_array_equal(np.bincount(k[inside], minlength=run.frames.size), run.count_synthetic)
    fig = density_figure(off, merges, fill)
    path = tmp_path / "lane5_density.png"
    fig.savefig(path, dpi=60)
    assert path.stat().st_size > 5000
