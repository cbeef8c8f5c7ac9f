"""summary.md's explanation of each overlap of the recorded human row: where the other car's width
comes from and which vehicle limits its recorded motion exceeds."""

from dataclasses import replace

import numpy as np

from safeopt.merge import world_report
from safeopt.merge.sim import human_rollout
from safeopt.merge.world.tracks import build_tracks
from safeopt.merge.world.traffic import episode_world
from tests.support.merge_worlds import recorded_car


def _overlap(jump: bool):
    # two merging cars side by side, 6 ft wide, 7 ft apart laterally; the second one closes in to 5.9 ft
    # (0.1 ft of overlap): smoothly over 20 frames, or in one frame (a video-tracking jump) where jump is set
    ego = recorded_car("syn:1", 1, T=40, x0=66.0, y0=600.0)
    other = recorded_car("syn:2", 2, T=40, x0=59.0, y0=605.0)
    t = np.arange(40)
    x = 59.0 + (1.1 * (t >= 20) if jump else np.clip((t - 10) / 20.0, 0.0, 1.0) * 1.1)
    other = replace(other, x=x)
    merges = [ego, other]
    tracks = build_tracks(merges)
    h = human_rollout(episode_world(tracks, merges, merge_index=[0]))
    return world_report.human_collisions(h, tracks)


def test_a_human_overlap_names_the_width_source_and_the_limits_its_neighbour_breaks():
    calm = _overlap(False)
    assert len(calm) == 1
    row = calm.iloc[0]
    assert row.kind == "merging car" and row.other_width_source == "measured"
    assert row.other_beyond_limits == "none" and 0.0 < row.lateral_overlap_ft <= 0.1 + 1e-9
    jump = _overlap(True)
    assert len(jump) == 1
    assert "lateral_accel" in jump.iloc[0].other_beyond_limits
    assert jump.iloc[0].other_max_lat_acc_ft_s2 >= 100.0  # 1.1 ft in one frame: 110 ft/s^2
    md = world_report.human_collisions_markdown(jump)
    assert "other_beyond_limits" in md and "video tracking" in md
