"""The API reference site: which modules it documents, and the MkDocs hooks that build it.

Used two ways:

* by ``mkdocs.yml`` (``hooks:``), to generate one reference page per public package
  (``api/<package>.md``, from its docstring and its ``__all__``), to bring ``proofs/`` into the site,
  and to map the repository-relative links of ``docs/*.md`` and ``proofs/*.md`` onto the site;
* by ``tests/test_docs_site.py``, which checks without MkDocs that ``mkdocs.yml`` lists a reference
  page for every public package and every ``docs/*.md`` page.

Nothing here imports MkDocs at module level, so the test runs with the ``test`` extra only.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "safeopt"

#: Modules deliberately left out of the API reference, with the reason. Every other module directly
#: under ``safeopt/`` and every subpackage gets a reference page; a new one that is neither here nor in
#: ``mkdocs.yml`` fails both the strict build and ``tests/test_docs_site.py``.
EXCLUDED = {
    "safeopt": "the top-level package only re-exports names documented on their packages' pages",
    "safeopt.__main__": "entry point of `python -m safeopt`",
    "safeopt.cli": "the command line, documented by `safeopt <command> --help` and the README",
    "safeopt.plots": "figures for the command line and the examples",
    "safeopt.files": "atomic file output used by the command line",
    "safeopt.tables": "the Markdown table formatter of the reports (planning.md, summary.md, ...)",
    "safeopt.testing": "reference problems for the tests, benchmarks and examples",
    "safeopt.summary": "the short repr of result dataclasses (what `print(res)` shows)",
    "safeopt.progress": "progress lines for the command line and the examples",
}


def _is_public(name: str) -> bool:
    return not name.startswith("_")


def module_file(name: str, root: Path = ROOT) -> Path:
    """The source file of module or package ``name`` (``safeopt.merge`` -> ``safeopt/merge/__init__.py``)."""
    path = root.joinpath(*name.split("."))
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def reference_modules(root: Path = ROOT) -> list[str]:
    """Every module that gets an API reference page: each public top-level module and every public
    (sub)package of ``safeopt``, less :data:`EXCLUDED`. Plain submodules of a package are documented
    on their package's page."""
    base = root / PACKAGE
    names = [f"{PACKAGE}.{p.stem}" for p in base.glob("*.py") if _is_public(p.stem)]
    for init in base.rglob("__init__.py"):
        parts = init.parent.relative_to(root).parts
        if all(_is_public(part) for part in parts):
            names.append(".".join(parts))
    return sorted(n for n in set(names) if n not in EXCLUDED and not any(n.startswith(e + ".") for e in
                                                                         ("safeopt.cli", "safeopt.plots")))


def declared_all(name: str, root: Path = ROOT) -> list[str] | None:
    """The literal ``__all__`` of module ``name``, or None where it declares none."""
    tree = ast.parse(module_file(name, root).read_text(encoding="utf-8"))
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(
            node, ast.AnnAssign) else []
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets) and node.value is not None:
            return [str(v) for v in ast.literal_eval(node.value)]
    return None


def submodules(name: str, root: Path = ROOT) -> tuple[list[str], list[str]]:
    """(public plain submodules, public subpackages) of package ``name``."""
    path = root.joinpath(*name.split("."))
    if not path.is_dir():
        return [], []
    mods = sorted(f"{name}.{p.stem}" for p in path.glob("*.py") if p.stem != "__init__" and _is_public(p.stem))
    pkgs = sorted(f"{name}.{p.name}" for p in path.iterdir()
                  if p.is_dir() and _is_public(p.name) and (p / "__init__.py").exists())
    return mods, pkgs


def page_path(name: str) -> str:
    """The site path of the reference page of ``name``."""
    return f"api/{name}.md"


def page_markdown(name: str, root: Path = ROOT) -> str:
    """The reference page of ``name``: its docstring and every name of its ``__all__``; for a package
    that declares no ``__all__``, each of its public submodules in turn. Subpackages are linked."""
    exported = declared_all(name, root)
    mods, pkgs = submodules(name, root)
    lines = [f"::: {name}", "    options:", "      show_root_heading: true", "      heading_level: 1"]
    if exported is None and mods:
        lines += ["      members: false", ""]
        for mod in mods:
            lines += [f"::: {mod}", "    options:", "      show_root_heading: true", "      heading_level: 2", ""]
    # A name of __all__ that is also a submodule (``safeopt.mdp.occupancy``, the function, from the module
    # of that name) is shadowed by the module in the static analysis: render the object itself.
    for shadowed in [n for n in exported or [] if f"{name}.{n}" in mods]:
        lines += ["", f"::: {name}.{shadowed}.{shadowed}", "    options:", "      show_root_heading: true",
                  "      heading_level: 2"]
    lines.append("")
    if pkgs:
        lines += ["## Subpackages", ""]
        lines += [f"- [`{pkg}`]({pkg}.md)" for pkg in pkgs]
        lines.append("")
    return "\n".join(lines)


def nav_pages(config_text: str) -> list[str]:
    """Every page path named in the ``nav`` of ``mkdocs.yml`` (read without a YAML parser: each
    ``- Title: path.md`` or ``- path.md`` entry)."""
    nav = config_text.split("\nnav:", 1)
    if len(nav) < 2:
        return []
    body = re.split(r"\n\S", nav[1], maxsplit=1)[0]
    return re.findall(r"^\s*-\s*(?:[^:\n]*:\s*)?([^\s:]+\.md)\s*$", body, flags=re.MULTILINE)


# ---- MkDocs hooks --------------------------------------------------------------------------------------------

_LINK_MAPS = {
    # (source folder of the page) -> [(repository-relative link prefix, site-relative prefix)]
    "docs": [("../proofs/", "proofs/")],
    "proofs": [("../docs/", "../")],
}


def on_files(files, config):
    """Add the generated reference pages and the ``proofs/`` folder to the site."""
    from mkdocs.structure.files import File

    for name in reference_modules():
        files.append(File.generated(config, page_path(name), content=page_markdown(name)))
    for path in sorted((ROOT / "proofs").iterdir()):
        if path.suffix in (".md", ".v"):
            files.append(File.generated(config, f"proofs/{path.name}", abs_src_path=str(path)))
    return files


def on_nav(nav, config, files):
    """Refuse a build whose nav misses a reference page or a ``docs/*.md`` page."""
    from mkdocs.exceptions import PluginError

    listed = {page.file.src_uri for page in nav.pages}
    wanted = {page_path(n) for n in reference_modules()}
    wanted |= {p.name for p in (ROOT / "docs").glob("*.md")}
    missing = sorted(wanted - listed)
    if missing:
        raise PluginError(f"mkdocs.yml nav does not list: {', '.join(missing)}")
    return nav


def on_page_markdown(markdown, page, config, files):
    """Map links that are right in the repository (``../proofs/x.md`` from ``docs/``) onto the site."""
    folder = "proofs" if page.file.src_uri.startswith("proofs/") else "docs"
    for old, new in _LINK_MAPS[folder]:
        markdown = markdown.replace(f"]({old}", f"]({new}")
    return markdown
