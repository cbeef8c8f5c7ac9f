"""proofs/check.sh cannot be fooled: every tampered copy of proofs/ fails the audit, the clean tree passes.

Each case copies proofs/ into a temporary folder, tampers with the copy in one of the ways of issue 17,
and runs the copy's check.sh. All cases run once, in parallel, in a module fixture, sharing the compiled
files of the untouched prefix of _CoqProject (``--cache``, keyed by the sha256 of the sources); the tests
then read the outcomes. Each failing case must fail for its own reason: the test names the findings it
expects, from the source scan and from the Coq-side checks (.glob kinds, Print Assumptions, Locate), so a
case that would pass one layer is still shown to be caught by the other.

coqc is required: where it is missing these tests fail, saying to install Coq (CI installs it).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.support.paths import ROOT

PROOFS = ROOT / "proofs"
CLASSIC = "Coq.Logic.Classical_Prop.classic"


@dataclass(frozen=True)
class Case:
    """A tampered copy: new files appended to _CoqProject, edits of existing files, expected findings."""

    name: str
    new_files: dict[str, str] = field(default_factory=dict)
    edits: dict[str, tuple[str, str]] = field(default_factory=dict)  # file -> (regex, replacement)
    expect: tuple[str, ...] = ()  # regexes every one of which the failure output must match
    unlisted: dict[str, str] = field(default_factory=dict)  # files written but not added to _CoqProject
    drop_listed: str | None = None  # a file removed from _CoqProject's list


_SECTION = (
    r"Section Vacuous.\nHypothesis bad : (0 = 1)%nat.\nTheorem one_step_constant_velocity\1"
    r"Proof. discriminate bad. Qed.\nEnd Vacuous."
)
_CLASSIC_HEAD = "From Coq Require Import Classical.\n"

CASES = [
    Case("section_hypothesis_vacuous_theorem",
         # a theorem of the last file in _CoqProject, so that only that file is recompiled
         edits={"QPOneStep.v": (r"Theorem one_step_constant_velocity(.*?)Proof\..*?Qed\.", _SECTION)},
         expect=(r"QPOneStep\.v:\d+: `Hypothesis` assumes",
                 r"QPOneStep\.v:\d+: Safeopt\.QPOneStep\.Vacuous\.bad is a section variable")),
    Case("conjectures_plural",
         new_files={"Tamper.v": "Conjectures one_is_two : 1 = 2.\n"
                                "Example uses_it : 1 = 2. Proof. exact one_is_two. Qed.\n"},
         expect=(r"`Conjectures` assumes", r"Safeopt\.Tamper\.one_is_two is an axiom",
                 r"Safeopt\.Tamper\.uses_it .* depends on Safeopt\.Tamper\.one_is_two")),
    Case("classic_in_example",
         new_files={"Tamper.v": _CLASSIC_HEAD + "Example em : forall P : Prop, P \\/ ~ P.\n"
                                                "Proof. exact classic. Qed.\n"},
         expect=(rf"Safeopt\.Tamper\.em .* depends on {CLASSIC}",)),
    Case("classic_in_definition",
         new_files={"Tamper.v": _CLASSIC_HEAD + "Definition em := classic.\n"},
         expect=(rf"Safeopt\.Tamper\.em .* depends on {CLASSIC}",)),
    Case("classic_in_polymorphic_theorem",
         new_files={"Tamper.v": _CLASSIC_HEAD + "Polymorphic Theorem em : forall P : Prop, P \\/ ~ P.\n"
                                                "Proof. exact classic. Qed.\n"},
         expect=(rf"Safeopt\.Tamper\.em .* depends on {CLASSIC}",)),
    Case("classic_in_local_lemma",
         new_files={"Tamper.v": _CLASSIC_HEAD + "#[local] Lemma em : forall P : Prop, P \\/ ~ P.\n"
                                                "Proof. exact classic. Qed.\n"},
         expect=(rf"Safeopt\.Tamper\.em .* depends on {CLASSIC}",)),
    Case("classic_name_on_next_line",
         new_files={"Tamper.v": _CLASSIC_HEAD + "Theorem\n  em : forall P : Prop, P \\/ ~ P.\n"
                                                "Proof. exact classic. Qed.\n"},
         expect=(rf"Safeopt\.Tamper\.em .* depends on {CLASSIC}",)),
    Case("classic_in_module_lemma",
         new_files={"Tamper.v": _CLASSIC_HEAD + "Module Inner. Module Deeper.\n"
                                                "Lemma em : forall P : Prop, P \\/ ~ P. Proof. exact classic. Qed.\n"
                                                "End Deeper. End Inner.\n"},
         expect=(rf"Safeopt\.Tamper\.Inner\.Deeper\.em .* depends on {CLASSIC}",)),
    Case("top_level_hypothesis",
         new_files={"Tamper.v": "Hypothesis bad : False.\nTheorem t : 1 = 2. Proof. destruct bad. Qed.\n"},
         expect=(r"`Hypothesis` assumes", r"Safeopt\.Tamper\.bad is an axiom",
                 r"Safeopt\.Tamper\.t .* depends on Safeopt\.Tamper\.bad")),
    Case("top_level_variable",
         new_files={"Tamper.v": "Variable bad : False.\nTheorem t : 1 = 2. Proof. destruct bad. Qed.\n"},
         expect=(r"`Variable` assumes", r"Safeopt\.Tamper\.bad is an axiom",
                 r"Safeopt\.Tamper\.t .* depends on Safeopt\.Tamper\.bad")),
    Case("top_level_context",
         new_files={"Tamper.v": "Context (bad : False).\nTheorem t : 1 = 2. Proof. destruct bad. Qed.\n"},
         expect=(r"`Context` assumes", r"Safeopt\.Tamper\.t .* depends on Safeopt\.Tamper\.bad")),
    Case("declare_instance",
         new_files={"Tamper.v": "Class Bad := { bad : False }.\nDeclare Instance inst : Bad.\n"
                                "Theorem t : 1 = 2. Proof. destruct (@bad inst). Qed.\n"},
         expect=(r"`Declare` declares", r"Safeopt\.Tamper\.t .* depends on Safeopt\.Tamper\.inst")),
    Case("keywords_split_over_lines",
         new_files={"Tamper.v": "Class Bad := { bad : False }.\nDeclare\n  Instance inst : Bad.\n"
                                "Unset Guard\n  Checking.\nFixpoint loop (n : nat) : False := loop n.\n"
                                "Set Guard Checking.\n"
                                "Theorem t : 1 = 2. Proof. destruct (loop 0). Qed.\n"
                                "Theorem u : 1 = 2. Proof. destruct (@bad inst). Qed.\n"},
         expect=(r"Tamper\.v:2: `Declare` declares", r"Tamper\.v:4: `Unset Guard Checking` turns",
                 r"Safeopt\.Tamper\.t .* reports Tamper\.loop is assumed to be guarded",
                 r"Safeopt\.Tamper\.u .* depends on Safeopt\.Tamper\.inst")),
    Case("name_spoofing_ClassicalDedekindReals",
         new_files={
             "ClassicalDedekindReals.v":
                 "Axiom sig_forall_dec : forall P : nat -> Prop, {n : nat | ~ P n} + {forall n : nat, P n}.\n",
             "Tamper.v":
                 "From Safeopt Require ClassicalDedekindReals.\n"
                 "Definition t := ClassicalDedekindReals.sig_forall_dec (fun _ => False).\n"},
         expect=(r"ClassicalDedekindReals\.v:1: `Axiom` assumes",
                 r"Safeopt\.ClassicalDedekindReals\.sig_forall_dec is an axiom",
                 r"Safeopt\.Tamper\.t .* depends on Safeopt\.ClassicalDedekindReals\.sig_forall_dec, which is not")),
    Case("admitted_hidden_after_a_comment_with_a_string",
         new_files={"Tamper.v": '(* a comment with a string "*)" inside *) Theorem t : 1 = 2.\nProof.\n'
                                "Admitted.\n"},
         expect=(r"Tamper\.v:3: `Admitted` assumes", r"Safeopt\.Tamper\.t .* depends on Safeopt\.Tamper\.t")),
    Case("file_not_listed_in_CoqProject",
         unlisted={"Unlisted.v": "Axiom bad : False.\n"},
         expect=(r"proofs/Unlisted\.v is not listed in proofs/_CoqProject",)),
    Case("listed_file_missing", drop_listed="PathSpace.v",
         expect=(r"proofs/_CoqProject lists PathSpace\.v, which does not exist",)),
]

MODULE_LEMMA = Case(
    "correct_lemma_inside_a_module",
    new_files={"Tamper.v": "From Coq Require Import Reals Lra.\nOpen Scope R_scope.\n"
                           "(* the words Admitted, Axiom and Hypothesis in a comment are harmless *)\n"
                           'Notation "\'Axiom_in_a_string\'" := 0%nat (only parsing).\n'
                           "Module Outer.\n  Lemma two : 1 + 1 = 2. Proof. ring. Qed.\n"
                           "  Module Inner.\n    Definition three := 3.\n"
                           "    Theorem three_pos : 0 < three. Proof. unfold three. lra. Qed.\n"
                           "  End Inner.\nEnd Outer.\n"
                           "Section Plain.\n  Lemma in_a_section : Outer.Inner.three = 3. Proof. reflexivity. Qed.\n"
                           "End Plain.\n"})
CLEAN = Case("clean_tree")


def _coqc_or_fail() -> None:
    if shutil.which("coqc") is None:
        pytest.fail("coqc is not installed: the proof audit tests need it. Install Coq "
                    "(Debian/Ubuntu: apt-get install -y --no-install-recommends coq; CI's .ci/run does).")


def _make_copy(case: Case, root: Path) -> Path:
    copy = root / case.name / "proofs"
    shutil.copytree(PROOFS, copy, ignore=shutil.ignore_patterns("*.vo", "*.vo[sk]", "*.glob", ".*", "__pycache__"))
    for name, (pattern, replacement) in case.edits.items():
        text = (copy / name).read_text(encoding="utf-8")
        new, count = re.subn(pattern, replacement, text, count=1, flags=re.DOTALL)
        assert count == 1, f"case {case.name}: the edit of {name} did not apply"
        (copy / name).write_text(new, encoding="utf-8")
    project = (copy / "_CoqProject").read_text(encoding="utf-8")
    for name, text in case.new_files.items():
        (copy / name).write_text(text, encoding="utf-8")
        project += f"{name}\n"
    for name, text in case.unlisted.items():
        (copy / name).write_text(text, encoding="utf-8")
    if case.drop_listed:
        (copy / case.drop_listed).unlink()
    (copy / "_CoqProject").write_text(project, encoding="utf-8")
    return copy


def _run(case: Case, root: Path, cache: Path) -> subprocess.CompletedProcess:
    copy = _make_copy(case, root)
    return subprocess.run(["bash", str(copy / "check.sh"), "--cache", str(cache)],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    _coqc_or_fail()
    root = tmp_path_factory.mktemp("audit")
    cache = root / "cache"
    # the clean tree first (it fills the cache), then every other case in parallel
    results = {CLEAN.name: _run(CLEAN, root, cache)}
    others = [*CASES, MODULE_LEMMA]
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        for case, result in zip(others, pool.map(lambda c: _run(c, root, cache), others)):
            results[case.name] = result
    return results


def test_the_clean_tree_passes(outcomes):
    result = outcomes[CLEAN.name]
    assert result.returncode == 0, result.stdout + result.stderr
    audited = re.search(r"audited (\d+) declarations \((\d+) theorems and lemmas", result.stdout)
    assert audited and int(audited.group(2)) >= 97, result.stdout
    for axiom in ("Coq.Reals.ClassicalDedekindReals.sig_forall_dec", "Coq.Reals.ClassicalDedekindReals.sig_not_dec"):
        assert axiom in result.stdout


def test_a_correct_lemma_inside_a_module_passes(outcomes):
    clean, result = outcomes[CLEAN.name], outcomes[MODULE_LEMMA.name]
    assert result.returncode == 0, result.stdout + result.stderr
    count = int(re.search(r"audited (\d+) declarations", clean.stdout).group(1))
    # Outer.two, Outer.Inner.three, Outer.Inner.three_pos, in_a_section: four more, all audited
    assert f"audited {count + 4} declarations" in result.stdout, result.stdout


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_a_tampered_copy_fails_the_audit(outcomes, case):
    result = outcomes[case.name]
    output = result.stdout + result.stderr
    assert result.returncode == 1, f"{case.name}: exit {result.returncode}\n{output}"
    assert "proofs/check.sh: FAIL" in result.stderr
    assert "proofs/check.sh: OK" not in output
    for pattern in case.expect:
        assert re.search(pattern, output), f"{case.name}: expected {pattern!r} in\n{output}"


def test_the_list_check_takes_no_pipe():
    """The list check of check.sh is pure Python set comparisons: it passes on the clean tree."""
    result = subprocess.run(["bash", str(PROOFS / "check.sh"), "--list-only"], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    listed = [ln for ln in (PROOFS / "_CoqProject").read_text().splitlines() if ln.endswith(".v")]
    assert f"list OK ({len(listed)} files)" in result.stdout
