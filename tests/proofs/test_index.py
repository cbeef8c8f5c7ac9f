"""The theorem index docs/theorems.md cannot rot: everything it names exists.

For each row of the index table (theorem -> written proof -> Coq proof -> numerical test) this checks that
the written proof and the Coq file exist, that every Coq name in the row is declared in that file, that
every named test function is defined in its test file, that the written proof links its Coq file and
names its tests, and that every relative link in the index and the written proofs resolves. It does not
need coqc: compiling and auditing the proofs is proofs/check.sh's job (its own CI step).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.support.paths import ROOT

INDEX = ROOT / "docs" / "theorems.md"
PROOFS = ROOT / "proofs"

_CELL_SPLIT = re.compile(r"(?<!\\)\|")
_LINK = re.compile(r"\]\(([A-Za-z0-9_./#:-]+)\)")
_BACKTICKED = re.compile(r"`([A-Za-z_][A-Za-z0-9_']*)`")
_TEST_REF = re.compile(r"`(tests/[A-Za-z0-9_/]+\.py)::([A-Za-z_][A-Za-z0-9_]*)`")
_DECLARATION = r"^\s*(?:Theorem|Lemma|Corollary|Proposition|Fact|Remark)\s+{}(?![A-Za-z0-9_'])"


@dataclass(frozen=True)
class Row:
    """One row of the index table: the theorem's id and its three link cells."""

    ident: str
    written: str
    coq: str
    tests: str


def _rows() -> list[Row]:
    rows = []
    for line in INDEX.read_text(encoding="utf-8").splitlines():
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in _CELL_SPLIT.split(line.strip())[1:-1]]
        if len(cells) != 5 or not re.fullmatch(r"\d+[a-z]?", cells[0]):
            continue  # header or separator
        rows.append(Row(ident=cells[0], written=cells[2], coq=cells[3], tests=cells[4]))
    return rows


ROWS = _rows()
ROW_IDS = [row.ident for row in ROWS]


def _single_link(cell: str, suffix: str, ident: str) -> Path:
    links = [link for link in _LINK.findall(cell) if link.endswith(suffix)]
    if len(links) != 1:
        pytest.fail(f"row {ident}: expected exactly one link to a {suffix} file, found {links}")
    return (INDEX.parent / links[0]).resolve()


def _test_refs(row: Row) -> list[tuple[str, str]]:
    refs = _TEST_REF.findall(row.tests)
    if not refs:
        pytest.fail(f"row {row.ident}: names no test (expected `tests/<file>.py::<test_function>`)")
    return refs


def _relative_links(markdown: Path) -> list[str]:
    return [
        link.split("#", 1)[0]
        for link in _LINK.findall(markdown.read_text(encoding="utf-8"))
        if not re.match(r"[a-z]+:", link) and not link.startswith("#")
    ]


def test_index_lists_the_issue_theorems():
    assert {"1", "2", "3", "4", "5", "6"} <= set(ROW_IDS), ROW_IDS
    assert len(ROW_IDS) == len(set(ROW_IDS)), f"duplicate rows in {INDEX}: {ROW_IDS}"


@pytest.mark.parametrize("row", ROWS, ids=ROW_IDS)
def test_written_proof_exists_and_links_its_coq_file_and_tests(row):
    written = _single_link(row.written, ".md", row.ident)
    assert written.is_file(), f"row {row.ident}: written proof {written} does not exist"
    assert written.parent == PROOFS, f"row {row.ident}: written proof {written} is not in proofs/"
    text = written.read_text(encoding="utf-8")
    coq = _single_link(row.coq, ".v", row.ident)
    assert f"]({coq.name})" in text, f"{written.name} does not link its Coq file {coq.name}"
    for path, name in _test_refs(row):
        assert f"{path}::{name}" in text, f"{written.name} does not name its test {path}::{name}"


@pytest.mark.parametrize("row", ROWS, ids=ROW_IDS)
def test_coq_file_exists_is_compiled_and_declares_the_named_results(row):
    coq = _single_link(row.coq, ".v", row.ident)
    assert coq.is_file(), f"row {row.ident}: Coq file {coq} does not exist"
    listed = (PROOFS / "_CoqProject").read_text(encoding="utf-8").split()
    assert coq.name in listed, f"{coq.name} is not listed in proofs/_CoqProject, so check.sh would not compile it"
    source = coq.read_text(encoding="utf-8")
    names = _BACKTICKED.findall(row.coq)
    assert names, f"row {row.ident}: names no Coq theorem"
    for name in names:
        assert re.search(_DECLARATION.format(re.escape(name)), source, re.MULTILINE), (
            f"row {row.ident}: {name} is not declared in {coq.name}"
        )


@pytest.mark.parametrize("row", ROWS, ids=ROW_IDS)
def test_coq_names_in_the_written_proof_are_declared(row):
    written = _single_link(row.written, ".md", row.ident)
    coq = _single_link(row.coq, ".v", row.ident)
    header = written.read_text(encoding="utf-8").split("**Coq:**", 1)
    assert len(header) == 2, f"{written.name} has no **Coq:** line naming its Coq results"
    paragraph = header[1].split("\n\n", 1)[0].split("**Numerical test", 1)[0]
    files = [(written.parent / link).resolve() for link in _LINK.findall(paragraph) if link.endswith(".v")]
    assert coq in files, f"{written.name}: the **Coq:** line does not link {coq.name}"
    names = _BACKTICKED.findall(paragraph)
    assert names, f"{written.name}: the **Coq:** line names no result"
    sources = "\n".join(path.read_text(encoding="utf-8") for path in files if path.is_file())
    for name in names:
        assert re.search(_DECLARATION.format(re.escape(name)), sources, re.MULTILINE), (
            f"{written.name} names {name}, which is not declared in {', '.join(p.name for p in files)}"
        )


@pytest.mark.parametrize("row", ROWS, ids=ROW_IDS)
def test_named_tests_exist(row):
    for path, name in _test_refs(row):
        test_file = ROOT / path
        assert test_file.is_file(), f"row {row.ident}: test file {path} does not exist"
        source = test_file.read_text(encoding="utf-8")
        assert re.search(rf"^def {name}\(", source, re.MULTILINE), f"row {row.ident}: {path} does not define {name}"


def test_every_written_proof_and_coq_file_is_indexed():
    index = INDEX.read_text(encoding="utf-8")
    for markdown in sorted(PROOFS.glob("*.md")):
        if markdown.name != "README.md":
            assert f"](../proofs/{markdown.name})" in index, f"{markdown.name} is missing from {INDEX.name}"
    for name in (PROOFS / "_CoqProject").read_text(encoding="utf-8").split():
        if name.endswith(".v"):
            assert f"](../proofs/{name})" in index, f"{name} is missing from {INDEX.name}"


@pytest.mark.parametrize("markdown", [INDEX, *sorted(PROOFS.glob("*.md"))], ids=lambda p: p.name)
def test_relative_links_resolve(markdown):
    for link in _relative_links(markdown):
        assert (markdown.parent / link).exists(), f"{markdown.name} links {link}, which does not exist"


def test_check_script_is_executable():
    script = PROOFS / "check.sh"
    assert script.is_file() and os.access(script, os.X_OK), "proofs/check.sh must exist and be executable"
    assert script.read_text(encoding="utf-8").startswith("#!/usr/bin/env bash\n")
