"""The command line: --help everywhere, and the planning command's outputs."""

import subprocess
import sys

import pytest

from safeopt.cli import COMMAND_MODULES, build_parser, main


def subcommands():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return sorted(action.choices)


def test_every_registered_module_adds_a_subcommand():
    assert len(subcommands()) == len(COMMAND_MODULES)
    assert {"reproduce", "plan"} <= set(subcommands())


@pytest.mark.parametrize("command", subcommands())
def test_help_of_every_subcommand(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert f"usage: safeopt {command}" in out


def test_console_entry_point_runs():
    proc = subprocess.run([sys.executable, "-m", "safeopt", "--help"], capture_output=True, text=True, check=False)
    assert proc.returncode == 0 and "reproduce" in proc.stdout


def test_plan_writes_tables_and_figure(tmp_path, capsys):
    assert main(["plan", "--sizes", "5", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| 5x5 | dual_lp | structured |" in out
    for name in ("planning.csv", "planning.md", "planning_gridworld.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert (tmp_path / "planning_gridworld.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = (tmp_path / "planning.csv").read_text().splitlines()
    from safeopt.solvers import available_backends

    assert len(lines) == 1 + 2 + 2 * (1 + len(available_backends()))  # header, VI, PI, 2 LPs x backends


def test_errors_are_reported_without_a_traceback(capsys):
    assert main(["plan", "--sizes", "5", "--backends", "gurobi", "--out", "/tmp/unused-safeopt"]) == 1
    assert "unknown LP backend 'gurobi'" in capsys.readouterr().err


def test_reproduce_lists_its_stages(capsys):
    assert main(["reproduce", "--list"]) == 0
    assert "Planning on the gridworld" in capsys.readouterr().out
