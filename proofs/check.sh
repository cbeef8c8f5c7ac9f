#!/usr/bin/env bash
# Compile the Coq proofs of proofs/ in the order of proofs/_CoqProject and audit them:
#   1. fail if coqc is missing (it is never a skip);
#   2. fail if a source contains a way to assume instead of prove (see FORBIDDEN below);
#   3. compile every file (in a temporary folder: the tree stays clean);
#   4. run `Print Assumptions` on every Theorem/Lemma/Corollary/Proposition/Fact/Remark and fail if
#      it lists anything but the axioms the standard library's real numbers are built on.
# Usage: bash proofs/check.sh        (exit 0: all proved; non-zero: what failed is printed)
set -euo pipefail
proofs="$(cd "$(dirname "$0")" && pwd)"
start=$(date +%s)

# Coq 8.16's Reals are Dedekind cuts built on these three axioms: `Print Assumptions Rplus_comm`
# lists the last two, `Print Assumptions sqrt_mult` all three.  Nothing else is allowed.
ALLOWED=(
  "ClassicalDedekindReals.sig_forall_dec"
  "ClassicalDedekindReals.sig_not_dec"
  "FunctionalExtensionality.functional_extensionality_dep"
)
FORBIDDEN='\b(Admitted|admit|Axiom|Axioms|Parameter|Parameters|Conjecture)\b|Admit[[:space:]]+Obligations|Unset[[:space:]]+(Guard|Positivity|Universe)[[:space:]]+Checking|bypass_check|Declare[[:space:]]+ML'

fail() { echo "proofs/check.sh: FAIL: $*" >&2; exit 1; }

command -v coqc >/dev/null 2>&1 || {
  echo "proofs/check.sh: FAIL: coqc not found; install Coq: apt-get install -y --no-install-recommends coq" >&2
  exit 2
}
echo "coqc: $(coqc --version | head -n 1)"

# The file list: every .v named in _CoqProject, in order; every .v in proofs/ must be named there.
mapfile -t files < <(grep -E '^[^-#[:space:]].*\.v$' "$proofs/_CoqProject")
[ "${#files[@]}" -gt 0 ] || fail "no .v files listed in proofs/_CoqProject"
for f in "${files[@]}"; do [ -f "$proofs/$f" ] || fail "proofs/_CoqProject lists $f, which does not exist"; done
for path in "$proofs"/*.v; do
  name="$(basename "$path")"
  printf '%s\n' "${files[@]}" | grep -qxF "$name" || fail "proofs/$name is not listed in proofs/_CoqProject"
done

# Source audit (comments included: keep these words out of comments too).
if grep -nE "$FORBIDDEN" "${files[@]/#/$proofs/}"; then
  fail "the lines above assume instead of prove (Admitted/admit/Axiom/Parameter/... are not allowed)"
fi

build="$(mktemp -d)"
trap 'rm -rf "$build"' EXIT
cp "${files[@]/#/$proofs/}" "$build/"
cd "$build"
for f in "${files[@]}"; do
  echo "coqc $f"
  coqc -q -Q . Safeopt "$f" || fail "coqc failed on proofs/$f"
done

# Print Assumptions on every named result. One Print Assumptions of a tuple of all of them is as
# strict as one per result (the union of their axioms) and ~50x faster; only if it fails are the results
# audited one by one, to name the culprits.
names=()
for f in "${files[@]}"; do
  mod="${f%.v}"
  while read -r thm; do
    names+=("$mod.$thm")
  done < <(grep -oE '^[[:space:]]*(Theorem|Lemma|Corollary|Proposition|Fact|Remark)[[:space:]]+[A-Za-z_][A-Za-z0-9_'"'"']*' "$f" \
           | awk '{print $2}')
done
[ "${#names[@]}" -gt 0 ] || fail "no theorems found to audit"
require="From Safeopt Require$(for f in "${files[@]}"; do printf ' %s' "${f%.v}"; done)."

# check_axioms FILE LABEL: fail-report every axiom in a Print Assumptions output that is not allowed.
used=()
check_axioms() {
  local out="$1" label="$2" line ax a ok status=0
  [ -f "$out" ] || fail "no Print Assumptions output for $label"
  while IFS= read -r line; do
    case "$line" in
      ""|[[:space:]]*|"Axioms:"|"Closed under the global context") continue ;;
    esac
    ax="${line%% *}"
    ok=0
    for a in "${ALLOWED[@]}"; do [ "$ax" = "$a" ] && ok=1; done
    if [ "$ok" = 1 ]; then used+=("$ax"); else echo "  $label depends on: $line" >&2; status=1; fi
  done < "$out"
  return "$status"
}

{
  echo "$require"
  printf 'Definition audit__all := ('
  sep=""
  for qual in "${names[@]}"; do printf '%s@Safeopt.%s' "$sep" "$qual"; sep=", "; done
  printf ').\nRedirect "audit__all" Print Assumptions audit__all.\n'
} > Audit__.v
coqc -q -Q . Safeopt Audit__.v || fail "Print Assumptions failed"
if ! check_axioms audit__all.out "the results" 2>/dev/null; then
  {
    echo "$require"
    for qual in "${names[@]}"; do
      printf 'Redirect "pa__%s" Print Assumptions Safeopt.%s.\n' "${qual/./__}" "$qual"
    done
  } > AuditEach__.v
  coqc -q -Q . Safeopt AuditEach__.v || fail "Print Assumptions failed"
  for qual in "${names[@]}"; do check_axioms "pa__${qual/./__}.out" "$qual" || true; done
  fail "some results depend on more than the axioms of the standard real numbers (above)"
fi

echo "audited ${#names[@]} results in ${#files[@]} files; axioms used (all allowed):"
printf '%s\n' "${used[@]}" | sort -u | sed 's/^/  /'
echo "proofs/check.sh: OK ($(( $(date +%s) - start )) s)"
