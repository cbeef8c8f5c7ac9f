"""Every option of an experiment's command reaches its config: a forgotten one fails here, not at run time."""

import argparse
import dataclasses
from pathlib import Path

import pytest

from safeopt.cli import build_parser

#: command -> (the config's class path, options that are not config fields: the output folder and
#: flags that the command maps onto a field of another name)
COMMANDS = {
    "plan": ("safeopt.experiments.planning:PlanningConfig", {"out", "force"}),
    "imitate": ("safeopt.experiments.imitation:ImitationConfig", {"out", "force"}),
    "gridworld": ("safeopt.experiments.gridworld_safety:GridworldConfig", {"out", "force"}),
    "merge": ("safeopt.experiments.merge:MergeConfig", {"out", "force", "no_figures", "no_progress"}),
}
DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared/ngsim/us101-merges"


def _config_class(path: str):
    import importlib

    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_option_is_a_config_field(command):
    cls, outside = COMMANDS[command]
    fields = {f.name for f in dataclasses.fields(_config_class(cls))}
    args = build_parser().parse_args([command])
    options = set(vars(args)) - {"command", "func"}
    assert options - outside <= fields, f"safeopt {command} options with no config field: {options - outside - fields}"
    # quick is reproduce's (merge has --quick itself); figures and progress come from --no-figures, --no-progress
    assert fields - options == ({"figures", "progress"} if command == "merge" else {"quick"}), fields - options


@pytest.mark.parametrize("command", list(COMMANDS))
def test_the_parsed_defaults_give_the_configs_defaults(command):
    """The command's defaults and the config's (what reproduce builds) agree, field by field."""
    from importlib import import_module

    cls, _ = COMMANDS[command]
    args = build_parser().parse_args([command])
    built = import_module(f"safeopt.cli.{command}").config(args)
    default = _config_class(cls)()
    for f in dataclasses.fields(default):
        got, want = getattr(built, f.name), getattr(default, f.name)
        if isinstance(want, tuple) or isinstance(got, tuple):
            got, want = tuple(got or ()), tuple(want or ())
        assert got == want, (f.name, got, want)


def test_merge_flags_map_onto_the_config():
    from safeopt.cli import merge

    args = build_parser().parse_args(["merge", "--no-figures", "--no-progress", "--filter", "rule",
                                      "--fill-seeds", "4", "--data", str(DATA_DIR)])
    cfg = merge.config(args)
    assert not cfg.figures and not cfg.progress and cfg.user_filters == ("rule",) and cfg.fill_seeds == (4,)
    assert cfg.data == DATA_DIR and isinstance(args, argparse.Namespace)
