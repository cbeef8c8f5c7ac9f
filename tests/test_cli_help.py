"""Every ``--help`` is plain text in one style: no reST markup, every option's default stated alike."""

import argparse

import pytest

from safeopt.cli import build_parser, main
from safeopt.cli.text import plain


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_help_has_no_restructuredtext_markup(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert f"usage: safeopt {command}" in out
    assert "``" not in out and ":func:`" not in out and ":mod:`" not in out and ":class:`" not in out


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_every_option_states_its_default_one_way(command):
    """An option that takes a value says "(default: ...)"; no help says "default X" or "default=X"."""
    sub = _subparsers()[command]
    for action in sub._actions:
        text = action.help or ""
        if isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction, argparse._VersionAction)):
            assert "default" not in text, (command, action.dest, text)
            continue
        if not action.option_strings:  # a positional argument: required, no default
            continue
        assert "(default: " in text, (command, action.option_strings, text)
        assert "default " not in text.replace("(default: ", ""), (command, action.option_strings, text)


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_every_description_keeps_its_paragraphs(command):
    """One layout for every description: the module docstring's lines as written, markup removed."""
    sub = _subparsers()[command]
    assert sub.formatter_class is argparse.RawDescriptionHelpFormatter
    assert sub.description.startswith(f"safeopt {command}")


def test_the_top_level_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "``" not in out and all(c in out for c in _subparsers())


def test_plain_removes_literals_and_roles():
    assert plain("run ``safeopt merge`` with :func:`~safeopt.experiments.merge.run`") == \
        "run safeopt merge with safeopt.experiments.merge.run"


def test_the_merge_help_keeps_its_epochs_in_step_with_the_experiment():
    from safeopt.cli import merge as merge_cli
    from safeopt.experiments import merge

    assert (merge_cli.FULL_EPOCHS, merge_cli.QUICK_EPOCHS) == (merge.FULL_EPOCHS, merge.QUICK_EPOCHS)
