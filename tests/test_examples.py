"""The gridworld examples run with small sizes into tmp_path, print progress, and write non-empty outputs;
by default they write outside the checkout."""

from __future__ import annotations

import runpy
import tempfile
from pathlib import Path

import pytest

from tests.support.paths import EXAMPLES


def _main(name: str):
    return runpy.run_path(str(EXAMPLES / name), run_name="example")


@pytest.mark.parametrize("name,argv,outputs", [
    ("planning_gridworld.py", ["--size", "3"], ["planning.md", "planning.png"]),
    ("imitation_gridworld.py", ["--size", "3", "--n-demos", "5"],
     ["imitation.csv", "imitation.md", "imitation_value_error.png", "imitation_comparison.png"]),
    ("gridworld_safety.py", ["--size", "5"],
     ["example_gridworld_5x5_rewards.png", "example_gridworld_5x5_policies.png", "example_gridworld_5x5_values.png"]),
    ("save_and_reload.py", [], ["mdp.npz", "demos.npz", "plan.npz", "imitation.npz", "policy.npz"]),
])
def test_example_writes_its_outputs(tmp_path, capsys, name, argv, outputs):
    out = tmp_path / "out"
    assert _main(name)["main"](argv + ["--out", str(out)]) == 0
    for f in outputs:
        assert (out / f).stat().st_size > 0, f
    text = capsys.readouterr().out
    assert f"wrote {out}" in text or "saved" in text
    if name == "imitation_gridworld.py":
        assert "5 demonstrations: distribution_matching ..." in text  # a progress line before each method
    if name == "save_and_reload.py":
        assert "identical after reloading: True" in text


@pytest.mark.parametrize("name", ["planning_gridworld.py", "imitation_gridworld.py", "gridworld_safety.py",
                                  "save_and_reload.py"])
def test_default_output_is_outside_the_checkout(name):
    default = Path(_main(name)["DEFAULT_OUT"]).resolve()
    assert default.is_relative_to(Path(tempfile.gettempdir()).resolve())
    assert not default.is_relative_to(EXAMPLES.parent)
