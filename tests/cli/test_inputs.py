"""Bad command lines: invalid numbers, unusable --out folders, errors, Ctrl-C, re-runs and the run manifest."""

import argparse
import json
from pathlib import Path

import pytest

from safeopt.cli import main
from safeopt.cli import reproduce as reproduce_cli
from safeopt.errors import DataError
from tests.support.paths import DATA_DIR, ROOT

BAD_NUMBERS = [
    (["reproduce", "--only", "9"], "--only: must be a whole number from 1 to 4, got 9 (`safeopt reproduce --list`"),
    (["reproduce", "--only", "0"], "--only: must be a whole number from 1 to 4, got 0"),
    (["reproduce", "--only", "x"], "--only: expected a whole number, got 'x'"),
    (["merge", "--max-merges", "-139"], "--max-merges: must be a whole number >= 1, got -139"),
    (["merge", "--max-merges", "0"], "--max-merges: must be a whole number >= 1, got 0"),
    (["merge", "--epochs", "0"], "--epochs: must be a whole number >= 1, got 0"),
    (["merge", "--epochs", "2.5"], "--epochs: expected a whole number, got '2.5'"),
    (["merge", "--extra-frames", "0"], "--extra-frames: must be a whole number >= 1, got 0"),
    (["merge", "--seed", "-1"], "--seed: must be a whole number >= 0, got -1"),
    (["imitate", "--n-demos", "10", "0"], "--n-demos: must be a whole number >= 1, got 0"),
    (["imitate", "--size", "-5"], "--size: must be a whole number >= 1, got -5"),
    (["plan", "--sizes", "0"], "--sizes: must be a whole number >= 1, got 0"),
    (["plan", "--slip", "1.5"], "--slip: must be a probability in [0, 1], got 1.5"),
    (["plan", "--slip", "nan"], "--slip: expected a finite number, got 'nan'"),
    (["gridworld", "--n-demos", "0"], "--n-demos: must be a whole number >= 1, got 0"),
    (["gridworld", "--delta", "0"], "--delta: must lie strictly between 0 and 1, got 0"),
    (["gridworld", "--z", "-1"], "--z: must be a finite number > 0, got -1"),
    (["gridworld", "--alpha", "inf"], "--alpha: expected a finite number, got 'inf'"),
]


@pytest.mark.parametrize(("argv", "message"), BAD_NUMBERS, ids=[" ".join(a) for a, _ in BAD_NUMBERS])
def test_an_invalid_number_is_refused_before_anything_runs(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {message}" in err and "Traceback" not in err


def _out(kind: str, tmp_path: Path) -> str:
    (tmp_path / "file").write_text("x")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "old.csv").write_text("an earlier run")
    return {"file": tmp_path / "file", "under a file": tmp_path / "file" / "sub", "not empty": tmp_path / "full",
            "unwritable": Path("/proc/safeopt-out")}[kind]


OUT_PROBLEMS = {
    "file": r"--out .*file is a file; give a folder",
    "under a file": r"--out .*file/sub lies under .*file, which is a file",
    "not empty": r"--out .*full already holds files \(old.csv\); pass --force to replace them",
    "unwritable": r"--out /proc/safeopt-out: cannot write there",
}
COMMANDS = {
    "plan": ["plan", "--sizes", "5"],
    "imitate": ["imitate", "--n-demos", "10"],
    "gridworld": ["gridworld", "--sizes", "5"],
    "merge": ["merge", "--data", str(DATA_DIR), "--epochs", "1", "--max-merges", "1"],
    "reproduce": ["reproduce", "--quick"],
}


@pytest.mark.parametrize("kind", list(OUT_PROBLEMS))
@pytest.mark.parametrize("command", list(COMMANDS))
def test_an_unusable_out_is_refused_before_any_work(command, kind, tmp_path, capsys, monkeypatch):
    import re

    def never(*args, **kwargs):
        raise AssertionError("work started before --out was checked")

    for target in ("safeopt.experiments.planning.run", "safeopt.experiments.imitation.run",
                   "safeopt.experiments.gridworld_safety.run", "safeopt.cli.reproduce._run_stage",
                   "safeopt.merge.data.load_merges"):
        monkeypatch.setattr(target, never)
    assert main([*COMMANDS[command], "--out", str(_out(kind, tmp_path))]) == 1
    err = capsys.readouterr().err
    assert re.search(OUT_PROBLEMS[kind], err) and err.count("\n") == 1, err
    assert (tmp_path / "full" / "old.csv").read_text() == "an earlier run"


@pytest.fixture()
def fake_plan(monkeypatch):
    """``safeopt plan`` with the solving replaced by one table row (the writing is real)."""
    from safeopt.experiments.planning import METHOD_COLUMNS

    row = {c: 0.0 for c in METHOD_COLUMNS} | {"grid": "5x5", "method": "policy_iteration", "backend": "-"}
    monkeypatch.setattr("safeopt.experiments.planning.planning_table", lambda *a, **k: [row])
    return row


def test_a_run_writes_its_manifest(tmp_path, fake_plan):
    out = tmp_path / "p"
    assert main(["plan", "--sizes", "5", "--seed", "7", "--out", str(out)]) == 0
    m = json.loads((out / "run.json").read_text())
    from safeopt import __version__

    assert m["command"] == "plan" and m["argv"] == ["plan", "--sizes", "5", "--seed", "7", "--out", str(out)]
    assert m["seeds"] == {"seed": 7} and m["arguments"]["sizes"] == [5] and m["safeopt_version"] == __version__
    assert len(m["git"]["commit"]) == 40 and m["started_utc"] <= m["finished_utc"]
    assert m["files"] == ["planning.csv", "planning.md", "planning_gridworld.png"]
    assert sorted(p.name for p in out.iterdir()) == ["planning.csv", "planning.md", "planning_gridworld.png",
                                                     "run.json"]


def test_a_rerun_refuses_without_force_and_replaces_the_whole_folder_with_it(tmp_path, fake_plan, capsys):
    out = tmp_path / "p"
    assert main(["plan", "--out", str(out)]) == 0
    (out / "from_another_run.csv").write_text("old")
    assert main(["plan", "--out", str(out)]) == 1
    assert "already holds files" in capsys.readouterr().err and (out / "from_another_run.csv").exists()
    assert main(["plan", "--out", str(out), "--force"]) == 0
    assert not (out / "from_another_run.csv").exists() and (out / "run.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p"]  # no staging folder left behind


def test_force_never_replaces_a_folder_that_safeopt_did_not_write(tmp_path, fake_plan, capsys):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "df1.csv").write_text("precious")
    assert main(["plan", "--out", str(tmp_path / "data"), "--force"]) == 1
    assert "holds files (df1.csv) but no run.json, so it is not the folder of an earlier safeopt run" in \
        capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["df1.csv"]


@pytest.mark.parametrize(("error", "code", "message"), [
    (KeyboardInterrupt(), 130, "safeopt plan: interrupted\n"),
    (PermissionError(13, "Permission denied", "/d/x.csv"), 1, "safeopt plan: error: Permission denied: /d/x.csv\n"),
    (OSError(28, "No space left on device"), 1, "safeopt plan: error: No space left on device\n"),
    (DataError("bad file"), 1, "safeopt plan: error: bad file\n"),
])
def test_an_error_or_interrupt_while_writing_leaves_the_earlier_run_whole(tmp_path, fake_plan, monkeypatch, capsys,
                                                                          error, code, message):
    out = tmp_path / "p"
    assert main(["plan", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    from safeopt.files import write_text_atomic

    def write_then_fail(report, folder, **kwargs):
        write_text_atomic(folder / "planning.csv", "the new run's first file")
        raise error

    monkeypatch.setattr("safeopt.experiments.report.write_report", write_then_fail)
    capsys.readouterr()
    assert main(["plan", "--out", str(out), "--force"]) == code
    assert capsys.readouterr().err == message
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # never a mix of the two runs
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p"]


def _fake_stages(monkeypatch, behaviour):
    """Replace every stage of ``reproduce`` by one whose experiment is ``behaviour(i, folder)`` (a
    :class:`~safeopt.cli.output.RunFolder`), returning its report (an empty one for None)."""
    from safeopt.experiments.report import Report

    def stage(quick, i):
        return argparse.Namespace(quick=quick), lambda folder: behaviour(i, folder) or Report()

    monkeypatch.setattr(reproduce_cli, "STAGES", tuple(
        (title, folder, lambda quick, i=i: stage(quick, i)) for i, (title, folder, _) in
        enumerate(reproduce_cli.STAGES, 1)))


def test_reproduce_runs_only_the_stages_asked_for_and_records_them(tmp_path, monkeypatch, capsys):
    ran = []

    def behaviour(i, folder):
        import pandas as pd

        from safeopt.experiments.report import Report

        ran.append(i)
        return Report(tables={"table.csv": pd.DataFrame({"stage": [i]})})

    _fake_stages(monkeypatch, behaviour)
    assert main(["reproduce", "--out", str(tmp_path / "r"), "--only", "2", "--only", "4"]) == 0
    assert ran == [2, 4]
    m = json.loads((tmp_path / "r" / "run.json").read_text())
    assert [(s["stage"], s["folder"], s["status"]) for s in m["stages"]] == [(2, "imitate", "done"),
                                                                            (4, "merge", "done")]
    assert m["files"] == ["imitate/run.json", "imitate/table.csv", "merge/run.json", "merge/table.csv"]
    assert json.loads((tmp_path / "r" / "merge" / "run.json").read_text())["arguments"] == {"quick": False}


def test_a_failed_stage_is_one_line_and_leaves_no_folder(tmp_path, monkeypatch, capsys):
    def behaviour(i, folder):
        (folder.path / "half.csv").write_text("")
        if i == 3:
            raise DataError("the third stage's data is bad")

    _fake_stages(monkeypatch, behaviour)
    assert main(["reproduce", "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert "stage 3 failed: the third stage's data is bad" in err and "Traceback" not in err
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["imitate", "merge", "plan", "run.json"]
    m = json.loads((tmp_path / "r" / "run.json").read_text())
    assert m["stages"][2]["status"] == "failed: the third stage's data is bad"


def test_reproduce_hands_each_stage_its_earlier_folder(tmp_path, monkeypatch):
    seen = {}

    def behaviour(i, folder):
        seen[i] = folder.previous

    _fake_stages(monkeypatch, behaviour)
    assert main(["reproduce", "--out", str(tmp_path / "r"), "--only", "4"]) == 0
    assert seen[4] is None
    assert main(["reproduce", "--out", str(tmp_path / "r"), "--only", "4", "--force"]) == 0
    assert seen[4] == tmp_path / "r" / "merge"


@pytest.mark.parametrize("command", [["data", "where"], ["data", "verify"],
                                     ["merge", "--epochs", "1", "--max-merges", "1"]])
def test_safeopt_data_at_a_missing_folder_is_reported_by_every_command(command, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SAFEOPT_DATA", str(tmp_path / "gone"))
    monkeypatch.setattr("safeopt.merge.bc.train_bc", lambda *a, **k: pytest.fail("trained without data"))
    assert main([*command, *(["--out", str(tmp_path / "m")] if command[0] == "merge" else [])]) == 1
    err = capsys.readouterr().err
    assert f"no NGSIM merge data in {tmp_path / 'gone'} (SAFEOPT_DATA=" in err and "no such folder" in err
    assert err.count("\n") == 1 and not (tmp_path / "m").exists()


def test_data_where_and_merge_use_the_same_lookup(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("SAFEOPT_DATA", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert main(["data", "where"]) == 0
    got = capsys.readouterr()
    assert got.out == f"{DATA_DIR}\n" and got.err == "(found via a fallback)\n"
    used = []

    def load(folder):
        used.append(folder)
        raise DataError("stop after the lookup")

    monkeypatch.setattr("safeopt.merge.data.load_merges", load)
    assert main(["merge", "--out", str(tmp_path / "m")]) == 1
    assert used == [DATA_DIR] and "stop after the lookup" in capsys.readouterr().err


def test_fetch_into_a_path_under_a_file_is_one_line(tmp_path, capsys):
    (tmp_path / "f").write_text("")
    assert main(["data", "fetch", "--dest", str(tmp_path / "f" / "d")]) == 1
    err = capsys.readouterr().err
    assert "cannot be used as the data folder (Not a directory); choose another --dest" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize(("signame", "code", "err"), [("SIGINT", 130, "safeopt plan: interrupted\n"),
                                                       ("SIGTERM", 143, "")])
def test_ctrl_c_or_sigterm_in_a_real_process_leaves_nothing_behind(tmp_path, signame, code, err):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "p"
    # SIGINT back to its default in the child: a test run started in the background by a shell without job
    # control inherits SIGINT ignored, and a Python started so never installs its Ctrl-C handler
    proc = subprocess.Popen([sys.executable, "-m", "safeopt", "plan", "--sizes", "150", "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        # wait for the staging folder: the run has passed its checks and is working inside main()'s try
        # (and run_folder's), where the signal must land. Never signal before it is seen: a signal during
        # the interpreter's start-up (slow on a loaded machine) kills it with -2 before safeopt runs at all.
        # No step count either: on a loaded machine the start-up alone can take longer than any fixed count
        deadline = time.monotonic() + 600
        while not list(tmp_path.glob(".p.partial-*")):
            assert proc.poll() is None, proc.communicate()  # it exited before the run began: a real failure
            assert time.monotonic() < deadline, "no staging folder after 600 s"
            time.sleep(0.02)
        # a 150 x 150 run takes minutes, so the signal lands inside the run, not after it has ended
        proc.send_signal(getattr(signal, signame))
        # the signal is acted on when the native call in progress (a sparse solve) returns: slow under load
        _, got = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code and got == err
    assert list(tmp_path.iterdir()) == []  # neither --out nor the staging folder


def test_ctrl_c_just_after_the_staging_folder_is_made_removes_it(tmp_path, monkeypatch, fake_plan, capsys):
    import os

    from safeopt.cli import output

    real = os.chmod

    def chmod(path, mode):  # Ctrl-C between mkdtemp and the start of the run
        real(path, mode)
        raise KeyboardInterrupt

    monkeypatch.setattr(output.os, "chmod", chmod)
    assert main(["plan", "--out", str(tmp_path / "p")]) == 130
    assert capsys.readouterr().err == "safeopt plan: interrupted\n"
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_during_the_backend_probe_is_not_lost(monkeypatch):
    import os
    import signal
    import time

    from safeopt.solvers import api

    def ok():  # what highspy (pybind11) and cvxpy's `except ImportError` do with a Ctrl-C in the import
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        except KeyboardInterrupt:
            return False
        return True

    monkeypatch.setitem(api.BACKENDS, "fake", (None, ok, "a probe that swallows Ctrl-C"))
    # Python's own Ctrl-C handler for the test, whatever pytest was started with (a background job of a
    # shell without job control starts with SIGINT ignored, where a Ctrl-C never reaches the probe)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            api.available_backends()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_ctrl_c_while_the_commands_are_imported_is_130(monkeypatch, capsys):
    import safeopt.cli as cli

    def build_parser():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", build_parser)
    assert main(["plan"]) == 130
    assert capsys.readouterr().err == "safeopt: interrupted\n"


def test_a_failure_between_the_two_renames_puts_the_earlier_run_back(tmp_path, monkeypatch):
    import os

    from safeopt.cli import output

    final, staging = tmp_path / "out", tmp_path / ".out.partial-x"
    for folder, text in ((final, "earlier"), (staging, "new")):
        folder.mkdir()
        (folder / "run.json").write_text(text)
    real = os.rename

    def rename(a, b):
        if Path(a) == staging:
            raise KeyboardInterrupt
        real(a, b)

    monkeypatch.setattr(output.os, "rename", rename)
    with pytest.raises(KeyboardInterrupt):
        output._swap(staging, final)
    assert (final / "run.json").read_text() == "earlier"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.partial-x", "out"]


def test_a_symlinked_out_is_filled_through_the_link(tmp_path, fake_plan):
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    assert main(["plan", "--out", str(tmp_path / "link")]) == 0
    assert (tmp_path / "link").is_symlink() and (tmp_path / "real" / "run.json").is_file()
