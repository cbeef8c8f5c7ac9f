"""The layers of docs/architecture.md hold: no module of safeopt imports a package of a higher layer.

Imports are read from the source (module level and inside functions alike), so a lazy import that
breaks the layering is caught too. ``from safeopt import __version__`` is allowed everywhere.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "safeopt"

#: package (first name under safeopt) -> layer, as in docs/architecture.md ("testing": reference problems,
#: on mdp). Utilities (layer 0) may import each other.
LAYERS = {
    "errors": 0, "files": 0, "tables": 0, "progress": 0, "summary": 0, "plots": 0,
    "solvers": 1, "mdp": 2, "imitation": 3, "testing": 3, "safety": 4, "merge": 5,
    "envs": 6, "persistence": 6, "experiments": 7, "sweep": 8, "cli": 9, "__main__": 10,
}

#: (module, package) imports that break the layering on purpose, with the reason. Keep it short.
EXCEPTIONS = {
    ("errors.py", "solvers"): "SolverError normalises its status with safeopt.solvers.status.Status, a leaf "
                              "module that imports nothing of safeopt (imported inside the constructor)",
}


def _package(parts: tuple[str, ...]) -> str:
    return parts[0].removesuffix(".py")


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] if node.module != "safeopt" else [f"safeopt.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "safeopt" and len(parts) > 1 and parts[1] != "__version__":
                yield node.lineno, parts[1]


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if p.parent != PACKAGE or p.name != "__init__.py")


def test_the_exceptions_are_leaves():
    """An excepted import reaches only a module that imports nothing of safeopt, so no cycle can form."""
    assert list(_imports(PACKAGE / "solvers" / "status.py")) == []


def test_every_package_has_a_layer():
    assert {_package(p.relative_to(PACKAGE).parts) for p in MODULES} <= set(LAYERS)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_module_imports_a_higher_layer(path):
    own = _package(path.relative_to(PACKAGE).parts)
    for line, other in _imports(path):
        if other == own or LAYERS[other] == LAYERS[own] == 0:
            continue
        if (str(path.relative_to(PACKAGE)), other) in EXCEPTIONS:
            continue
        assert LAYERS[other] < LAYERS[own], (f"{path.relative_to(PACKAGE)}:{line} ({own}, layer {LAYERS[own]}) "
                                             f"imports safeopt.{other} (layer {LAYERS[other]})")
