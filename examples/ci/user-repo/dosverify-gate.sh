#!/usr/bin/env bash
# dosverify's certificate gate for a repository of your own (copy to ci/dosverify-gate.sh):
# for every model, re-certify it with the installed (pinned) dosverify, check the new
# certificate with the independent checker, and diff it against the golden certificate under
# regression gates. Writes a Markdown summary (the CI job summary) and JUnit files.
#
#   ci/dosverify-gate.sh [--base REV] [--changed-only] [--out DIR]
#
# Layout (override with the environment): models/NAME.model.json (DOSVERIFY_MODELS=models),
# their golden certificates golden/NAME.cert.json (DOSVERIFY_GOLDEN=golden).
#   --base REV      take each golden certificate as it was at REV (the pull request's base), so a
#                   change that also re-blesses a golden file is compared with what was there
#   --changed-only  with --base: only the models whose model or golden file changed since REV,
#                   or whose golden certificate was written by another dosverify version
#   --out DIR       reports (default out): DIR/summary.md, DIR/junit/*.xml, DIR/NAME/{new.cert.json,
#                   certify.txt, check.txt, diff.txt, diff.md}
# Environment: DOSVERIFY (the binary; default `dosverify` on the PATH), DOSVERIFY_GATES (default
# volume-drop=0.01,status,level-drop=omega2:c2; see `dosverify diff --help`).
# Exit status: 0 every model ACCEPTED and no gate tripped (or, with --changed-only, no model
# changed), 1 a rejection, a tripped gate or a model without a golden certificate, 2 bad usage,
# no dosverify, or no model at all.
set -uo pipefail
base="" changed_only=0 out=out
while [ $# -gt 0 ]; do
  case "$1" in
    --base) base=${2:?--base needs a revision}; shift 2 ;;
    --changed-only) changed_only=1; shift ;;
    --out) out=${2:?--out needs a directory}; shift 2 ;;
    *) echo "dosverify-gate: unknown argument $1 (see the head of $0)" >&2; exit 2 ;;
  esac
done
bin=${DOSVERIFY:-dosverify}
models_dir=${DOSVERIFY_MODELS:-models}
golden_dir=${DOSVERIFY_GOLDEN:-golden}
gates=${DOSVERIFY_GATES:-volume-drop=0.01,status,level-drop=omega2:c2}
if ! version=$("$bin" --version 2>/dev/null); then
  echo "dosverify-gate: no working dosverify ($bin); install the pinned version first" >&2
  exit 2
fi
tool=$(printf '%s\n' "$version" | head -1)           # "dosverify X.Y.Z"
checker=$(printf '%s\n' "$version" | sed -n 's/^checker: \(dosverify-check [^ ]*\).*/\1/p')
if [ -n "$base" ] && ! git cat-file -e "$base^{commit}" 2>/dev/null; then
  echo "dosverify-gate: --base $base is not a commit here (fetch the history: fetch-depth 0 / GIT_DEPTH 0)" >&2
  exit 2
fi
if [ $changed_only = 1 ] && [ -z "$base" ]; then
  echo "dosverify-gate: --changed-only needs --base" >&2
  exit 2
fi

shopt -s nullglob
all=("$models_dir"/*.model.json)
if [ ${#all[@]} -eq 0 ]; then
  echo "dosverify-gate: no models ($models_dir/*.model.json)" >&2
  exit 2
fi

# The version of dosverify that wrote a certificate: its first `tool_version` (the top level's
# comes before the embedded model's).
written_by() { head -c 4096 "$1" | grep -o '"tool_version": *"[^"]*"' | head -1 | sed 's/.*"\([^"]*\)"$/\1/'; }

selected=()
for model in "${all[@]}"; do
  name=$(basename "$model" .model.json)
  golden=$golden_dir/$name.cert.json
  if [ $changed_only = 1 ]; then
    if git diff --quiet "$base" -- "$model" "$golden" 2>/dev/null && [ -f "$golden" ] \
       && [ "dosverify $(written_by "$golden")" = "$tool" ]; then
      continue
    fi
  fi
  selected+=("$model")
done

mkdir -p "$out/junit"
summary=$out/summary.md
n_cert=0 n_accepted=0 n_diffed=0 n_failed=0
rows=() details=()
for model in "${selected[@]}"; do
  name=$(basename "$model" .model.json)
  dir=$out/$name
  mkdir -p "$dir"
  golden=$golden_dir/$name.cert.json
  golden_from="working tree"
  if [ -n "$base" ] && git show "$base:$golden" > "$dir/golden.cert.json" 2>/dev/null; then
    golden=$dir/golden.cert.json
    golden_from="base $(git rev-parse --short "$base")"
  fi
  echo "== $name"

  # 1. Re-certify.
  if ! "$bin" certify "$model" -o "$dir/new.cert.json" --quiet > "$dir/certify.txt" 2>&1; then
    cat "$dir/certify.txt"
    rows+=("| \`$name\` | certify failed | – | – |")
    n_failed=$((n_failed + 1))
    continue
  fi
  n_cert=$((n_cert + 1))

  # 2. Is the new certificate true? (the independent checker)
  "$bin" check "$dir/new.cert.json" --junit "$out/junit/$name.check.xml" > "$dir/check.txt"
  check_rc=$?
  verdict=$(head -1 "$dir/check.txt")
  [ $check_rc -eq 0 ] && n_accepted=$((n_accepted + 1))
  echo "check: ${verdict:-unreadable (exit $check_rc)}"

  # 3. Did the guarantee get worse?
  if [ ! -f "$golden" ]; then
    echo "no golden certificate $golden_dir/$name.cert.json: bless one (cp $dir/new.cert.json $golden_dir/$name.cert.json)"
    rows+=("| \`$name\` | ${verdict:-unreadable} | ❌ no golden certificate | – |")
    n_failed=$((n_failed + 1))
    continue
  fi
  checked=()
  [ $check_rc -eq 0 ] && checked=(--checked)
  "$bin" diff "$golden" "$dir/new.cert.json" "${checked[@]}" --fail-on "$gates" \
    --markdown "$dir/diff.md" --junit "$out/junit/$name.diff.xml" > "$dir/diff.txt"
  diff_rc=$?
  n_diffed=$((n_diffed + 1))
  grep -E '^(gate|verdict)' "$dir/diff.txt"
  volume=$(awk '$1 == "certified_volume_fraction" { printf "%.4f%% → %.4f%%", 100 * $2, 100 * $3 }' "$dir/diff.txt")
  if [ $check_rc -eq 0 ] && [ $diff_rc -eq 0 ]; then
    result="✅ pass"
  else
    tripped=$(grep -E '^gate +FAIL' "$dir/diff.txt" | awk '{ sub(/:$/, "", $3); print "`" $3 "`" }' | paste -sd, -)
    if [ $check_rc -ne 0 ]; then
      result="❌ NEW not accepted by the checker"
    else
      result="❌ gate tripped: ${tripped:-see diff}"
    fi
    n_failed=$((n_failed + 1))
  fi
  rows+=("| \`$name\` | ${verdict:-unreadable} | $result | ${volume:-–} |")
  details+=("$dir/diff.md|$name (golden from $golden_from)")
done

{
  if [ ${#selected[@]} -eq 0 ]; then
    echo "## dosverify: no model changed"
  elif [ $n_failed -eq 0 ]; then
    echo "## dosverify: ✅ ${#selected[@]} model(s) passed"
  else
    echo "## dosverify: ❌ $n_failed of ${#selected[@]} model(s) failed"
  fi
  echo
  echo "\`$tool\`, checker \`${checker:-?}\`, gates \`$gates\`"
  echo
  if [ ${#selected[@]} -gt 0 ]; then
    echo "| model | checker | gates | certified volume (golden → new) |"
    echo "|---|---|---|---|"
    printf '%s\n' "${rows[@]}"
    for d in "${details[@]}"; do
      echo
      echo "<details><summary>${d#*|}</summary>"
      echo
      cat "${d%%|*}"
      echo
      echo "</details>"
    done
  fi
} > "$summary"

echo "dosverify-gate: ${#selected[@]} of ${#all[@]} model(s): $n_cert certified, $n_accepted ACCEPTED, $n_diffed diffed, $n_failed failed; summary $summary"
[ $n_failed -eq 0 ]
