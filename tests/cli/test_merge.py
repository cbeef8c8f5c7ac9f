"""`safeopt merge` and `safeopt data` end to end on a small run, and the reproduce stage's data lookup."""

import argparse
import json
import os

import pandas as pd
import pytest

from safeopt.cli import data as data_cli
from safeopt.cli import merge as merge_cli
from safeopt.errors import DataError
from safeopt.merge import data as data_mod
from safeopt.merge import goals as goal_report
from safeopt.merge import sources
from tests.support.paths import DATA_DIR


def parse(argv):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    merge_cli.register(sub)
    data_cli.register(sub)
    return p.parse_args(argv)


def test_merge_command_writes_every_output(tmp_path, capsys):
    out = tmp_path / "m"
    args = parse(["merge", "--out", str(out), "--data", str(DATA_DIR), "--epochs", "2", "--max-merges", "9",
                  "--traffic", "replay", "closed", "--save-trajectories", "--no-progress", "--filters", "rule", "qp",
                  "qp-merge", "--traffic-fill", "measured", "--fill-seeds", "0"])
    assert args.func(args) == 0
    for name in ("lane5_density.png", "lane5_density.csv", "traffic_fill.csv",
                 "episodes.csv", "summary.csv", "summary.md", "trajectories.csv", "bc_state.pt", "bc_config.json",
                 "activation_bars.png", "comparison_bars_all.png", "comparison_bars_test.png", "goals.csv",
                 "goal_misses.csv", "paired_rule_qp_replay.png", "paired_rule_qp_closed.png",
                 "paired_rule_qp_merge_replay.png", "paired_rule_qp_merge_closed.png"):
        assert (out / name).is_file(), name
        assert (out / name).stat().st_size > 0, name
    assert list(out.glob("scene_*.gif")) and list(out.glob("scene_*.png"))
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(out / "summary.md").st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600
    ep = pd.read_csv(out / "episodes.csv")
    needed = {"merge_id", "policy", "traffic", "outcome", "steps", "min_distance_ft", "min_ttc_s", "max_drac",
              "filter_steps", "mean_correction", "saturated_steps", "vehicles", "boundary_entries", "ghost_frames"}
    assert needed <= set(ep.columns)
    assert set(zip(ep.policy, ep.traffic)) == {("human", "recorded")} | {
        (p, t) for p in ("bc", "bc+rule", "bc+qp", "bc+qp-merge") for t in ("replay", "closed")}
    assert ep.groupby("policy").size().tolist() == [18, 18, 18, 18, 9]
    assert set(ep.outcome) <= {"merged", "failed", "collided", "unresolved"}
    assert (ep[ep.traffic == "closed"].reason != "recording_end").all()
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary.subset) <= {"all", "test"} and "all" in set(summary.subset)
    md = (out / "summary.md").read_text()
    assert "35 of 280 (12.5%)" not in md and "not like-for-like with the thesis" in md  # a small run
    assert "Held-out test merges" in md and md.index("## Definitions") < md.index("## All merges")
    assert "Safety targets of bc+qp" in md and "World audit" in md and "filter_ms_per_step" in md
    assert "issue" not in md.lower()
    goals = pd.read_csv(out / "goals.csv")
    assert len(goals) > 0 and set(goals.goal) == {g for g, _ in goal_report.GOALS}
    missed = list(out.glob("missed_*.png"))
    # the figure shows a merge that misses a goal in the first traffic mode given (replay)
    first = goals[goals.traffic == "replay"]
    assert (len(missed) == 1) == (not first.met.all()) and all(p.stat().st_size > 0 for p in missed)
    traj = pd.read_csv(out / "trajectories.csv")
    assert {"ego_x", "ego_y", "a_bc_x", "a_filter_x", "a_x", "saturated", "near0_track", "near0_x",
            "near0_synthetic"} <= set(traj.columns)
    fills = pd.read_csv(out / "traffic_fill.csv")
    assert set(zip(fills.fill, fills.seed)) == {("none", 0), ("measured", 0)}
    assert "density audit" in md and "synthetic lane-5 fill off and on" in md
    assert (out / "lane5_density.png").stat().st_size > 0
    assert "BC network: trained" in capsys.readouterr().out
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["command"] == "merge" and manifest["seeds"] == {"seed": 0, "fill_seeds": [0]}
    assert manifest["data"]["checksums"] == {n: c for n, c in data_mod.CHECKSUMS.items()}
    assert "episodes.csv" in manifest["files"] and manifest["git"]["commit"]
    # a second run with the same config and data (with --force) reuses the saved network
    args.force = True
    assert args.func(args) == 0
    assert "loaded from" in capsys.readouterr().out
    meta = json.loads((out / "bc_config.json").read_text())
    assert meta["config"]["epochs"] == 2 and set(meta["data_checksums"]) >= {"df1.csv", "df2.csv", "df3.csv"}
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no staging folder left


def test_unknown_merge_id_is_an_error(tmp_path):
    args = parse(["merge", "--out", str(tmp_path), "--data", str(DATA_DIR), "--epochs", "1", "--max-merges", "3",
                  "--traffic", "replay", "--no-progress", "--merge-id", "df9:1"])
    with pytest.raises(DataError, match="--merge-id 'df9:1' is not among the simulated merges"):
        args.func(args)


def test_reproduce_stage_finds_the_shared_data_or_says_how_to_get_it(monkeypatch, tmp_path, capsys):
    from safeopt.cli import reproduce
    from safeopt.cli.output import RunFolder

    seen = []
    monkeypatch.setattr("safeopt.experiments.merge.run", lambda config, **kw: seen.append((config, kw)))
    monkeypatch.delenv("SAFEOPT_DATA", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    stage = dict((f, s) for _, f, s in reproduce.STAGES)["merge"]
    config, experiment = stage(True)
    assert config.data == DATA_DIR and config.quick and config.progress and config.training_epochs == 10
    experiment(RunFolder(path=tmp_path / "merge", final=tmp_path / "merge", previous=tmp_path / "old"))
    assert seen[0][0] is config and seen[0][1]["previous"] == tmp_path / "old"
    monkeypatch.setattr(sources, "default_fallbacks", lambda: [])
    assert stage(True) is None
    text = capsys.readouterr().out
    assert len(seen) == 1 and "data is missing" in text and "safeopt data fetch" in text and "SAFEOPT_DATA" in text


def test_data_where_verify_and_fetch_from_a_local_mirror(tmp_path, capsys, monkeypatch):
    args = parse(["data", "where", "--data", str(DATA_DIR)])
    assert args.func(args) == 0 and str(DATA_DIR) in capsys.readouterr().out
    args = parse(["data", "verify", "--data", str(DATA_DIR)])
    assert args.func(args) == 0 and "280 merges" in capsys.readouterr().out
    mirror = DATA_DIR.resolve().as_uri() + "/{name}"
    dest = tmp_path / "cache"
    got = data_mod.fetch_data(dest, sources=("file:///nonexistent/{name}", mirror), log=print)
    assert got == dest and sorted(p.name for p in dest.iterdir()) == sorted(data_mod.CHECKSUMS)
    data_mod.verify_checksums(dest)
    capsys.readouterr()
    data_mod.fetch_data(dest, sources=("file:///nonexistent/{name}",), log=print)  # valid files are kept
    assert capsys.readouterr().out.count("present, checksum ok") == len(data_mod.CHECKSUMS)


def test_fetch_never_keeps_a_file_that_fails_its_checksum(tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in data_mod.CHECKSUMS:
        (bad / name).write_bytes(b"tampered")
    dest = tmp_path / "dest"
    with pytest.raises(DataError, match="could not fetch df1.csv with a valid checksum: .*sha256"):
        data_mod.fetch_data(dest, sources=(bad.as_uri() + "/{name}",))
    assert list(dest.iterdir()) == []


def test_every_filter_choice_builds_a_safety_filter():
    from safeopt.merge.filters.registry import FILTERS, make_filter
    from safeopt.merge.scene import SafetyFilter

    for name in FILTERS:
        flt = make_filter(name)
        assert isinstance(flt, SafetyFilter) and flt.name
    assert parse(["merge", "--filters", "rule", "qp"]).filters == ["rule", "qp"]


def test_the_default_comparison_has_the_minimal_qp_filter_and_the_merge_assist():
    from safeopt.merge.filters.registry import make_filter

    assert parse(["merge"]).filters == ["rule", "qp", "qp-merge"]
    assert make_filter("qp").config.seek_hold == 0  # never changes a safe BC action
    assert make_filter("qp-assist").config.seek_hold == 40
