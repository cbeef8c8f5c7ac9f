"""safeopt sweep: the config, the space, the store (resume, refusal), selection, executors, the report."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from safeopt.errors import ModelError
from safeopt.merge.bc import split_by_merge
from safeopt.sweep.config import load_config, parse_config
from safeopt.sweep.executors import ProcessExecutor, SerialExecutor
from safeopt.sweep.space import build, expand
from safeopt.sweep.store import TIMING, Store
from safeopt.sweep.trial import make_context, run_sweep
from safeopt.testing import ConstantMergePolicy
from tests.support.merge_worlds import recorded_car
from tests.support.paths import DATA_DIR, ROOT


def merges(n=6):
    out = []
    for i in range(n):
        out.append(recorded_car(f"syn:{i}", 10 + i, T=40, x0=64.0 + 0.5 * i, y0=600.0, step_x=-0.1,
                                back=(54.0, 575.0 + 2 * i, 4.0), front=(54.0, 640.0 - i, 4.0), frame0=100 + 500 * i))
    return out


RAW = {
    "sweep": {"filter": "qp", "traffic": ["replay"], "samples": 2, "seed": 3, "epochs": 1},
    "split": {"seed": 0, "fractions": [0.5, 0.17, 0.33], "folds": 2},
    "objective": {"order": ["collided", "unsafe_distance", "failed", "mean_correction"]},
    "space": {"qp.gamma": {"values": [0.05, 0.2]}, "qp.d_safe": {"uniform": [3.0, 6.0]}},
}


def context_for(config, ms):
    split = split_by_merge([m.merge_id for m in ms], fractions=config.fractions, seed=config.split_seed)
    return make_context(config, ms, ConstantMergePolicy(), split)


def test_space_expands_deterministically_with_the_defaults_first():
    config = parse_config(RAW)
    trials = expand(config)
    assert trials[0] == {} and len(trials) == 1 + 2 * 2
    assert trials == expand(parse_config(RAW))
    assert {t["qp.gamma"] for t in trials[1:]} == {0.05, 0.2}
    assert all(3.0 <= t["qp.d_safe"] <= 6.0 for t in trials[1:])
    flt, sim, world = build("qp-assist", {"qp.gamma": 0.1, "world.extra_frames": 5, "qp.ax_bounds": [-0.5, 0.5]})
    assert flt.config.gamma == 0.1 and flt.config.seek_hold > 0 and world.extra_frames == 5
    assert flt.config.ax_bounds == (-0.5, 0.5)
    assert build("qp", {"qp.limits.accel": 10.0})[0].config.limits.accel == 10.0
    with pytest.raises(ModelError, match="VehicleLimits has no field 'a_max'"):
        build("qp", {"qp.limits.a_max": 0.2})


@pytest.mark.parametrize("raw, words", [
    ({**RAW, "space": {"qp.gamm": {"values": [0.1]}}}, "no field 'gamm'"),
    ({**RAW, "space": {"rule.delta_dist": {"values": [1.0]}}}, "starts with"),
    ({**RAW, "space": {"qp.gamma": {"range": [1]}}}, "values, grid"),
    ({**RAW, "sweep": {**RAW["sweep"], "filtr": "qp"}}, "unknown key(s) filtr"),
    ({**RAW, "objective": {"order": ["crashes"]}}, "unknown metric 'crashes'"),
    ({**RAW, "sweep": {**RAW["sweep"], "traffic": ["open"]}}, "traffic must be"),
    ({**RAW, "space": {"qp.gamma": {"grid": [0.1, 0.0, 3]}}}, "start <= stop"),
])
def test_bad_configs_are_refused_naming_the_key(raw, words):
    with pytest.raises(ModelError, match=words.replace("(", r"\(").replace(")", r"\)")):
        parse_config(raw)


def test_bad_toml_and_a_bad_value_are_clear(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep\nfilter = 'qp'")
    with pytest.raises(ModelError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(ModelError, match=r"qp.gamma = 2.0: QPFilterConfig.gamma must lie in \(0, 1\]"):
        build("qp", {"qp.gamma": 2.0})


def _strip(frame):
    return frame.drop(columns=list(TIMING)).reset_index(drop=True)


def test_sweep_store_resume_and_executors_agree(tmp_path):
    config = parse_config(RAW)
    ms = merges()
    context = context_for(config, ms)
    full = run_sweep(config, context, Store(tmp_path / "full", config), SerialExecutor(), progress=False)
    assert list(full.trial) == list(range(5))
    assert len(context.folds) == 2 and sorted(sum(context.folds, ())) == sorted(context.train_ids)
    assert not set(context.train_ids) & set(context.test_ids)

    class Stop(Exception):
        pass

    def stop_after_two(trial, seen=[]):  # noqa: B006 - counts across calls
        seen.append(trial)
        if len(seen) == 2:
            raise Stop

    with pytest.raises(Stop):
        run_sweep(config, context, Store(tmp_path / "cut", config), SerialExecutor(), progress=False,
                  on_trial=stop_after_two)
    assert len(Store(tmp_path / "cut", config).done()) == 2
    ran = []
    resumed = run_sweep(config, context, Store(tmp_path / "cut", config), SerialExecutor(), progress=False,
                        on_trial=ran.append)
    assert ran == [2, 3, 4]  # the finished trials are skipped
    pd.testing.assert_frame_equal(_strip(resumed), _strip(full))
    cut = pd.read_csv(tmp_path / "cut" / "trials.csv").drop(columns=list(TIMING))
    pd.testing.assert_frame_equal(cut, pd.read_csv(tmp_path / "full" / "trials.csv").drop(columns=list(TIMING)))
    for t in range(5):
        assert (tmp_path / "cut" / "episodes" / f"trial-{t:04d}.csv").read_bytes() == \
            (tmp_path / "full" / "episodes" / f"trial-{t:04d}.csv").read_bytes()
    pooled = run_sweep(config, context, Store(tmp_path / "pool", config), ProcessExecutor(2), progress=False)
    pd.testing.assert_frame_equal(_strip(pooled), _strip(full))


def test_ray_executor_gives_the_serial_results(tmp_path):
    from safeopt.sweep.executors import RayExecutor

    raw = {**RAW, "sweep": {**RAW["sweep"], "samples": 1}, "space": {"qp.gamma": {"values": [0.05, 0.2]}}}
    config = parse_config(raw)
    context = context_for(config, merges())
    serial = run_sweep(config, context, Store(tmp_path / "s", config), SerialExecutor(), progress=False)
    on_ray = run_sweep(config, context, Store(tmp_path / "r", config), RayExecutor(workers=2), progress=False)
    pd.testing.assert_frame_equal(_strip(on_ray), _strip(serial))
    for t in serial.trial:
        assert (tmp_path / "s" / "episodes" / f"trial-{t:04d}.csv").read_bytes() == \
            (tmp_path / "r" / "episodes" / f"trial-{t:04d}.csv").read_bytes()


def test_store_refuses_another_config_and_foreign_folders(tmp_path):
    config = parse_config(RAW)
    Store(tmp_path / "s", config)
    other = parse_config({**RAW, "space": {"qp.gamma": {"values": [0.1]}}})
    with pytest.raises(ModelError, match="different config"):
        Store(tmp_path / "s", other)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "df1.csv").write_text("x")
    with pytest.raises(ModelError, match="not a sweep's folder"):
        Store(tmp_path / "data", config)
    assert json.loads((tmp_path / "s" / "store.json").read_text())["config_hash"] == config.hash


def test_a_trial_equal_to_the_defaults_is_not_run_twice():
    config = parse_config({**RAW, "sweep": {**RAW["sweep"], "filter": "qp-assist"},
                           "space": {"qp.seek_hold": {"values": [0, 40]}, "qp.weight": {"values": [[1.0, 1.0]]}}})
    assert expand(config) == [{}, {"qp.seek_hold": 0, "qp.weight": (1.0, 1.0)}]


def test_selection_report_and_front_figure(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from safeopt.sweep import report, select
    from safeopt.sweep.heldout import held_out, seed_spread
    from safeopt.sweep.trial import evaluate

    config = parse_config(RAW)
    context = context_for(config, merges())
    frame = run_sweep(config, context, Store(tmp_path / "s", config), SerialExecutor(), progress=False)
    chosen = select.select(frame, config.objective, config.traffic)
    keys = {int(r["trial"]): select.objective_key(r, config.objective, config.traffic)
            for r in frame.to_dict("records")}
    assert keys[chosen] == min(keys.values())
    assert chosen == min(t for t, k in keys.items() if k == keys[chosen])  # ties: the lower trial
    folds = select.kfold(frame, config.objective, config.traffic, config.folds)
    assert list(folds.held_out) == ["fold0", "fold1"]
    front = select.front(frame, config.traffic)
    pts = front[list(select.FRONT)].to_numpy()
    for i in np.flatnonzero(front.pareto):  # no point dominates a Pareto point
        assert not (np.all(pts <= pts[i], axis=1) & np.any(pts < pts[i], axis=1)).any()
    policies = {0: ConstantMergePolicy(), 1: ConstantMergePolicy(-0.2, 3.5), 2: ConstantMergePolicy(-0.4, 4.5)}
    test = held_out(context, chosen, json.loads(frame.config[chosen]), policies, log=lambda line: None)
    assert list(test.which) == ["selected", "default", "bc"] * 3 and list(test.seed) == [0] * 3 + [1] * 3 + [2] * 3
    assert (test[test.which == "default"].drop(columns=["which", "trial"]).reset_index(drop=True).equals(
        pd.DataFrame([{"seed": s, **evaluate(context, {}, p)[0]} for s, p in policies.items()])))
    spread = seed_spread(test, config.traffic)
    merged = spread[(spread.metric == "merged") & (spread.which == "bc")].iloc[0]
    per_seed = test[test.which == "bc"]["test.replay.merged"]
    assert (merged["mean"], merged["min"], merged["max"], merged["seeds"]) == (
        per_seed.mean(), per_seed.min(), per_seed.max(), 3)
    text = report.report_markdown(config, frame, chosen, test, context, kfold=folds, front=front)
    assert f"## Selected: trial {chosen}" in text and "Held-out test merges (2" in text
    assert "3 seed(s) (0, 1, 2" in text and "BC alone" in text and "CPU s per trial" in text
    fig = report.front_figure(front, chosen)
    fig.savefig(tmp_path / "front.png")
    assert (tmp_path / "front.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_pareto_marks_exactly_the_undominated_points():
    from safeopt.sweep.select import pareto

    pts = np.array([[0, 1, 0.1], [1, 0, 0.1], [1, 1, 0.2], [0, 1, 0.1], [0, 0, 0.5]])
    assert pareto(pts).tolist() == [True, True, False, True, True]


def test_progress_prints_plain_lines_off_a_terminal():
    import io

    from safeopt.sweep.trial import Progress

    out = io.StringIO()
    bar = Progress(4, 1, stream=out)
    bar.step()
    bar.step()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("trials 2/4") and "ETA" in lines[0] and lines[1].startswith("trials 3/4")
    assert "\r" not in out.getvalue()


def test_cli_refuses_a_bad_config_in_one_line(tmp_path, capsys):
    from safeopt.cli import main

    cfg = tmp_path / "c.toml"
    cfg.write_text('[sweep]\nfilter = "qp"\n[space]\n"qp.gama" = { values = [0.1] }\n')
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("safeopt sweep: error:") and "no field 'gama'" in err and "\n" not in err
    assert main(["sweep", str(cfg), "--executor", "serial", "--address", "x"]) == 1


def test_sweep_command_end_to_end_and_resumed(tmp_path, capsys):

    from safeopt.cli import main

    data = DATA_DIR
    cfg = tmp_path / "tiny.toml"
    cfg.write_text('[sweep]\nfilter = "qp-assist"\ntraffic = ["replay"]\nepochs = 2\nmax_merges = 6\n'
                   '[split]\nfolds = 2\nfractions = [0.9, 0.05, 0.05]\n[space]\n"qp.seek_hold" = { values = [0] }\n')
    out = tmp_path / "store"
    assert main(["sweep", str(cfg), "--out", str(out), "--data", str(data), "--no-progress"]) == 0
    for name in ("report.md", "trials.csv", "front.png", "front.csv", "test.csv", "selected.json", "run.json",
                 "store.json", "episodes/trial-0000.csv", "episodes/trial-0001.csv", "bc/bc_config.json"):
        assert (out / name).is_file(), name
    assert (out / "front.png").read_bytes()[:4] == b"\x89PNG"
    trials = pd.read_csv(out / "trials.csv")
    assert list(trials.trial) == [0, 1] and {"train.replay.failed", "fold1.replay.collided"} <= set(trials.columns)
    test = pd.read_csv(out / "test.csv")
    assert list(test.which) == ["selected", "default", "bc"] * 3 and sorted(set(test.seed)) == [0, 1, 2]
    assert (test["test.replay.merged"] >= 0).all()
    for seed in (1, 2):  # the report's seeds: each network trained once, kept in the store
        assert (out / f"bc-seed-{seed}" / "bc_config.json").is_file()
    report_text = (out / "report.md").read_text()
    assert "Held-out test merges" in report_text and "2-fold by merge" in report_text
    capsys.readouterr()
    # run again: every trial is in the store, none runs again; the results are the same
    assert main(["sweep", str(cfg), "--out", str(out), "--data", str(data)]) == 0
    rerun = capsys.readouterr()
    assert "trials" not in rerun.err and "training BC" not in rerun.out  # nothing retrained
    pd.testing.assert_frame_equal(pd.read_csv(out / "trials.csv"), trials)
    cfg.write_text(cfg.read_text().replace("[0]", "[10]"))
    assert main(["sweep", str(cfg), "--out", str(out), "--data", str(data)]) == 1
    assert "made from a different config" in capsys.readouterr().err


def test_the_example_config_is_valid():

    config = load_config(ROOT / "examples" / "sweep_qp_assist.toml")
    trials = expand(config)
    assert config.filter == "qp-assist" and config.folds == 3 and trials[0] == {}
    assert len(trials) == 4 * 3 * 2 * 3  # the grid, the default combination (hold 40, margin 4, 0.3, 0.03) once
    quick = load_config(ROOT / "examples" / "sweep_qp_assist_quick.toml")
    assert quick.filter == "qp-assist" and len(expand(quick)) == 10


def test_the_example_configs_trials_run():
    """Every key of the shipped selection config applies and runs (on small synthetic merges: the real
    sweep is what the docs time)."""

    from safeopt.sweep.trial import run_trial

    config = load_config(ROOT / "examples" / "sweep_qp_assist.toml")
    config = parse_config({**{"sweep": {"filter": config.filter, "traffic": list(config.traffic), "epochs": 1}},
                           "split": {"fractions": [0.5, 0.17, 0.33]},
                           "space": {p.key: {p.kind: list(p.spec)} for p in config.space}})
    trials = expand(config)
    context = context_for(config, merges())
    n = len(context.train_ids)
    for i in (1, len(trials) - 1):
        trial, row, episodes = run_trial(context, (i, trials[i]))
        assert trial == i and set(episodes.traffic) == set(config.traffic) and len(episodes) == 2 * n
        assert row["train.closed.merged"] + row["train.closed.failed"] + row["train.closed.collided"] \
            + row["train.closed.unresolved"] == n


def test_a_trial_on_the_shared_worlds_equals_the_comparisons_filtered_rows():
    from safeopt.experiments.merge import run_comparison
    from safeopt.sweep.space import build
    from safeopt.sweep.trial import run_trial

    raw = {**RAW, "sweep": {**RAW["sweep"], "traffic": ["replay", "closed"]}, "split": {**RAW["split"], "folds": 1}}
    config = parse_config(raw)
    ms = merges()
    context = context_for(config, ms)
    for overrides in ({}, {"qp.gamma": 0.2}, {"world.extra_frames": 5, "qp.gamma": 0.05}):
        _, row, episodes = run_trial(context, (7, overrides))
        flt, sim, world = build("qp", overrides)
        res = run_comparison(ms, context.policy, test_ids=[], filters={"qp": flt}, traffics=config.traffic,
                             world=world, sim=sim, simulate_ids=list(context.train_ids))
        ref = res.episodes[res.episodes.policy == "bc+qp"].drop(columns=["test_merge"]).reset_index(drop=True)
        pd.testing.assert_frame_equal(episodes.drop(columns=["trial"]), ref)
        ref_summary = res.summary[(res.summary.subset == "all") & (res.summary.policy == "bc+qp")]
        for r in ref_summary.itertuples():
            assert row[f"train.{r.traffic}.failed"] == r.failed and row[f"train.{r.traffic}.merged"] == r.merged
        assert row["cpu_s"] >= 0 and row["wall_s"] >= 0


def _threads(context, task):
    import os

    from threadpoolctl import threadpool_info

    return os.environ.get("OMP_NUM_THREADS"), max((p["num_threads"] for p in threadpool_info()), default=1)


def test_workers_run_one_thread_each():
    assert list(ProcessExecutor(2).map(_threads, None, [0, 1])) == [("1", 1), ("1", 1)]


def test_prepared_worlds_refuse_unknown_merges():
    from safeopt.merge.prepared import prepare_worlds

    with pytest.raises(ModelError, match="not among the merges given"):
        prepare_worlds(merges(3), traffics=("replay",), simulate_ids=["syn:0", "nope"])
    with pytest.raises(ModelError, match="traffic modes must be among"):
        prepare_worlds(merges(3), traffics=("open",))
