"""``tests/`` mirrors the package layout: each test folder names a real package (``tests/merge/world/`` tests
``safeopt/merge/world/``; ``tests/proofs/`` tests the top-level ``proofs/``), every test folder is a package (so
two folders may hold test files of the same name), and the only test files at the top are the cross-cutting ones."""

from __future__ import annotations

from pathlib import Path

from tests.support.paths import ROOT

TESTS = ROOT / "tests"
#: test folders that mirror a folder other than ``safeopt/<same path>``
OUTSIDE_THE_PACKAGE = {"proofs": ROOT / "proofs"}
#: folders under ``tests/`` that hold no tests of their own
NOT_MIRRORS = {"support"}
#: top-level test modules: they test the repository as a whole, or a top-level module of ``safeopt``
CROSS_CUTTING = {
    "test_architecture.py": "the layers of docs/architecture.md, across every package",
    "test_docs_site.py": "the documentation site lists every page and public module",
    "test_examples.py": "the examples run",
    "test_layout.py": "this file",
    "test_progress.py": "safeopt/progress.py, a module, not a package",
    "test_reference_problems.py": "the answers stated in tests/support/problems.py",
    "test_tables.py": "safeopt/tables.py, a module, not a package",
    "test_tabular_inputs.py": "bad input across safeopt.mdp, safeopt.solvers and safeopt.imitation",
    "test_tools_sizes.py": "tools/sizes.py, the repository's size check",
}


def _test_folders() -> list[Path]:
    return sorted(p for p in TESTS.rglob("*") if p.is_dir() and p.name != "__pycache__"
                  and not p.name.startswith(".") and p.relative_to(TESTS).parts[0] not in NOT_MIRRORS)


def _mirror(folder: Path) -> Path:
    parts = folder.relative_to(TESTS).parts
    if parts[0] in OUTSIDE_THE_PACKAGE:
        return OUTSIDE_THE_PACKAGE[parts[0]].joinpath(*parts[1:])
    return ROOT.joinpath("safeopt", *parts)


def test_the_layout_has_the_expected_folders():
    names = {p.relative_to(TESTS).as_posix() for p in _test_folders()}
    assert {"solvers", "mdp", "imitation", "safety", "merge", "merge/world", "merge/filters", "envs", "sweep",
            "cli", "persistence", "proofs", "experiments"} <= names


def _is_package(test_folder: Path) -> bool:
    mirror = _mirror(test_folder)
    outside = test_folder.relative_to(TESTS).parts[0] in OUTSIDE_THE_PACKAGE
    return mirror.is_dir() and (outside or (mirror / "__init__.py").is_file())


def test_each_test_folder_names_a_real_package():
    missing = [f"{p.relative_to(TESTS)} -> {_mirror(p).relative_to(ROOT)}"
               for p in _test_folders() if not _is_package(p)]
    assert not missing, f"test folders with no package of the same path (rename or move them): {missing}"


def test_each_test_folder_is_a_package():
    folders = [*_test_folders(), TESTS, *(TESTS / name for name in NOT_MIRRORS)]
    missing = [str(p.relative_to(ROOT)) for p in folders if not (p / "__init__.py").is_file()]
    assert not missing, f"add an empty __init__.py to {missing}: test files of the same name would clash"


def test_only_cross_cutting_test_files_are_at_the_top():
    top = {p.name for p in TESTS.glob("test_*.py")}
    stray = sorted(top - set(CROSS_CUTTING))
    assert not stray, f"move {stray} into the tests/<package>/ folder of the package they test"
    gone = sorted(set(CROSS_CUTTING) - top)
    assert not gone, f"CROSS_CUTTING lists files that are not there: {gone}"


def test_no_test_files_hide_in_support():
    hidden = [str(p.relative_to(ROOT)) for name in NOT_MIRRORS for p in (TESTS / name).rglob("test_*.py")]
    assert not hidden, f"{hidden} would be collected as tests; move them to the folder they test"
