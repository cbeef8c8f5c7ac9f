"""List the modules of a package over 450 lines and its functions over 80 lines (issue 13's size goals).

A function's length is counted from its ``def`` line to its last line, less its docstring; nested
functions count inside their parent and are listed on their own as well. Run from the repository root::

    python tools/sizes.py            # the safeopt package
    python tools/sizes.py PATH ...   # other folders or files

Prints one line per finding (``path: N lines`` or ``path:LINE name: N lines``) and exits with 1 if
there is any, 0 otherwise.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODULE_LINES = 450
FUNCTION_LINES = 80


def function_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of ``node`` from its ``def`` (decorators excluded) to its end, less its docstring's lines."""
    total = node.end_lineno - node.lineno + 1
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        total -= body[0].end_lineno - body[0].lineno + 1
    return total


def long_functions(tree: ast.AST, limit: int = FUNCTION_LINES) -> Iterator[tuple[int, str, int]]:
    """``(line, qualified name, lines)`` of every function of ``tree`` longer than ``limit`` lines."""

    def walk(node: ast.AST, prefix: str) -> Iterator[tuple[int, str, int]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                n = function_lines(child)
                if n > limit:
                    yield child.lineno, name, n
                yield from walk(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, f"{prefix}{child.name}.")
            else:
                yield from walk(child, prefix)

    yield from walk(tree, "")


def findings(paths: list[Path]) -> list[str]:
    """One line per module over :data:`MODULE_LINES` lines and per function over :data:`FUNCTION_LINES`."""
    files = sorted(f for p in paths for f in ([p] if p.is_file() else p.rglob("*.py")))
    out = []
    for f in files:
        text = f.read_text()
        shown = f.relative_to(ROOT) if f.is_relative_to(ROOT) else f
        n = len(text.splitlines())
        if n > MODULE_LINES:
            out.append(f"{shown}: {n} lines (module over {MODULE_LINES})")
        for line, name, lines in long_functions(ast.parse(text, filename=str(f))):
            out.append(f"{shown}:{line} {name}: {lines} lines (function over {FUNCTION_LINES}, docstring excluded)")
    return out


def main(argv: list[str]) -> int:
    paths = [Path(a).resolve() for a in argv] or [ROOT / "safeopt"]
    lines = findings(paths)
    print("\n".join(lines) if lines else "no module over 450 lines and no function over 80 lines")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
