"""Reports: written file by file and atomically, figures saved as non-empty PNGs, nothing drawn before."""

import matplotlib

matplotlib.use("Agg")

import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from safeopt.experiments.report import Figure, Report, write_report  # noqa: E402


def _figure():
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    return fig


def test_every_file_of_a_report_is_written_in_order(tmp_path):
    drawn = []
    report = Report(tables={"t.csv": pd.DataFrame({"x": [1.5, float("nan")]})}, texts={"t.md": "# t\n"},
                    figures={"f.png": Figure(lambda: drawn.append(1) or _figure(), dpi=50)},
                    artefacts={"a.txt": lambda folder: (folder / "a.txt").write_text("a")}, na_rep="nan")
    assert not drawn  # a figure is drawn only when the report is written
    lines = []
    paths = write_report(report, tmp_path, log=lines.append)
    assert [p.name for p in paths] == report.files == ["a.txt", "t.csv", "t.md", "f.png"]
    assert (tmp_path / "t.csv").read_text() == "x\n1.5\nnan\n" and (tmp_path / "t.md").read_text() == "# t\n"
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and lines == ["figure: f.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "f.png", "t.csv", "t.md"]  # no temp file


def test_a_figure_that_fails_leaves_no_half_file(tmp_path):
    def broken():
        raise RuntimeError("cannot draw")

    with pytest.raises(RuntimeError, match="cannot draw"):
        write_report(Report(texts={"ok.md": "x"}, figures={"bad.png": Figure(broken)}), tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.md"]


def test_the_planning_experiment_returns_its_report_without_writing(tmp_path, monkeypatch):
    from safeopt.experiments import planning

    monkeypatch.chdir(tmp_path)
    report = planning.run(planning.PlanningConfig(sizes=(3,), backends=("structured",)))
    assert list(tmp_path.iterdir()) == []
    assert report.files == ["planning.csv", "planning.md", "planning_gridworld.png"]
    frame = report.tables["planning.csv"]
    assert list(frame.method) == ["policy_iteration", "value_iteration", "dual_lp", "primal_lp"]
    assert (frame.max_abs_dV < 1e-6).all() and "| 3x3 | dual_lp | structured |" in report.printed


@pytest.mark.parametrize(("make", "message"), [
    (lambda: __import__("safeopt.experiments.planning", fromlist=["x"]).PlanningConfig(sizes=(0,)), "sizes"),
    (lambda: __import__("safeopt.experiments.planning", fromlist=["x"]).PlanningConfig(slip=2.0), "slip"),
    (lambda: __import__("safeopt.experiments.gridworld_safety", fromlist=["x"]).GridworldConfig(delta=1.0), "delta"),
    (lambda: __import__("safeopt.experiments.imitation", fromlist=["x"]).ImitationConfig(methods=("gail",)),
     "unknown method"),
    (lambda: __import__("safeopt.experiments.merge", fromlist=["x"]).MergeConfig(traffic=("open",)), "traffic"),
    (lambda: __import__("safeopt.experiments.merge", fromlist=["x"]).MergeConfig(traffic_fill="some"),
     "traffic_fill"),
])
def test_a_bad_config_is_refused_when_it_is_built(make, message):
    from safeopt.errors import SafeoptError

    with pytest.raises(SafeoptError, match=message):
        make()


def test_quick_configs_shrink_the_instances():
    from safeopt.experiments.gridworld_safety import GridworldConfig
    from safeopt.experiments.imitation import ImitationConfig
    from safeopt.experiments.merge import MergeConfig
    from safeopt.experiments.planning import PlanningConfig

    assert PlanningConfig(sizes=(5, 10, 20), quick=True).grid_sizes == (5,)
    assert GridworldConfig(quick=True).grid_sizes == (5,)
    assert ImitationConfig(quick=True).demo_counts == (10, 100)
    assert ImitationConfig(n_demos=(500,), quick=True).demo_counts == (500,)
    assert (MergeConfig(quick=True).training_epochs, MergeConfig().training_epochs) == (10, 85)
