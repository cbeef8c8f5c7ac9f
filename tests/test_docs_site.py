"""The documentation site: mkdocs.yml lists every docs/*.md page and a reference page for every public
package, so that nothing drops out of the site silently. Needs no MkDocs (the strict build itself runs
in CI, `.ci/run`)."""

import importlib.util

import pytest

from tests.support.paths import ROOT


def _load(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


docs_site = _load("docs_site")
NAV = docs_site.nav_pages((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))


def test_nav_is_read():
    assert "index.md" in NAV and any(p.startswith("api/") for p in NAV)
    assert len(NAV) == len(set(NAV)), "a page is listed twice"


@pytest.mark.parametrize("page", sorted(p.name for p in (ROOT / "docs").glob("*.md")))
def test_every_docs_page_is_in_the_nav(page):
    assert page in NAV, f"docs/{page} is not in the nav of mkdocs.yml"


@pytest.mark.parametrize("module", docs_site.reference_modules())
def test_every_public_package_has_its_reference_page_in_the_nav(module):
    assert docs_site.page_path(module) in NAV, f"mkdocs.yml nav lists no reference page for {module}"


def test_the_reference_covers_the_named_layers():
    wanted = {"safeopt.errors", "safeopt.solvers", "safeopt.mdp", "safeopt.envs", "safeopt.imitation",
              "safeopt.safety", "safeopt.merge", "safeopt.merge.filters"}
    assert wanted <= set(docs_site.reference_modules())


def test_every_nav_page_exists():
    generated = {docs_site.page_path(m) for m in docs_site.reference_modules()}
    for page in NAV:
        if page.startswith("proofs/"):
            assert (ROOT / page).exists(), page
        elif page.startswith("api/"):
            assert page in generated, f"{page}: no such public package"
        else:
            assert (ROOT / "docs" / page).exists(), page


def test_every_module_is_documented_or_excluded_on_purpose():
    """Each module of safeopt is on a reference page (its own, or its package's), or in EXCLUDED."""
    pages = set(docs_site.reference_modules())
    for path in (ROOT / "safeopt").rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        if any(p.startswith("_") for p in name.split(".")[1:]):
            continue
        owners = [name] + [".".join(name.split(".")[:k]) for k in range(len(name.split(".")) - 1, 0, -1)]
        assert any(o in pages or o in docs_site.EXCLUDED for o in owners), f"{name} is on no reference page"


def test_reference_page_lists_the_package():
    text = docs_site.page_markdown("safeopt.mdp")
    assert text.startswith("::: safeopt.mdp")
    merge = docs_site.page_markdown("safeopt.merge")  # no __all__: each submodule in turn
    assert "members: false" in merge and "::: safeopt.merge.sim" in merge
    assert "(safeopt.merge.filters.md)" in merge


def test_sphinx_roles_become_cross_references(tmp_path, caplog):
    import griffe

    roles = _load("griffe_sphinx_roles")
    pkg_dir = tmp_path / "toypkg"
    pkg_dir.mkdir()
    (pkg_dir / "__init__.py").write_text("")
    (pkg_dir / "errors.py").write_text(
        '__all__ = ["ModelError", "check"]\n'
        "class ModelError(ValueError):\n    pass\n"
        "def _private():\n    pass\n"
        'def check():\n    """Raise :class:`ModelError`, see :func:`~toypkg.errors.check`, :func:`_private`, '
        ':class:`RuntimeWarning`."""\n'
    )
    pkg = griffe.load("toypkg", search_paths=[tmp_path])
    where = {"toypkg.errors.ModelError": ("toypkg.errors.ModelError", True),
             "toypkg.errors.check": ("toypkg.errors.check", False)}
    check = pkg["errors.check"]
    text = roles.convert(check.docstring.value, check, pkg, where)
    assert "[`ModelError`][toypkg.errors.ModelError]" in text
    assert "[`check`][toypkg.errors.check]" in text
    assert "`_private`" in text and "[`_private`]" not in text
    assert "`RuntimeWarning`" in text and ":class:" not in text
    assert not caplog.records
    # a role naming a path of the package that does not exist is a warning (so the strict build fails)
    assert roles.convert(":func:`toypkg.errors.gone`", check, pkg, where) == "`toypkg.errors.gone`"
    assert "names nothing" in caplog.text


def test_reproduce_help_prints_no_rest_markup(capsys):
    from safeopt.cli import main

    with pytest.raises(SystemExit):
        main(["reproduce", "--help"])
    out = capsys.readouterr().out
    assert "``" not in out and ":class:" not in out and ":func:" not in out
