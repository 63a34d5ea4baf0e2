#!/usr/bin/env bash
# Re-certify a model, check the new certificate, and compare it with the golden one under
# regression gates: the commands a CI job runs (GitHub Actions, GitLab CI, and this project's own
# .ci/run all call this script).
#
#   examples/ci/certify-gate.sh MODEL GOLDEN OUTDIR
#
# Writes OUTDIR/new.cert.json (the fresh certificate), OUTDIR/certify.txt, OUTDIR/check.txt and
# OUTDIR/check.junit.xml (the independent checker), OUTDIR/diff.txt, OUTDIR/diff.md and
# OUTDIR/diff.junit.xml (the comparison with GOLDEN). Exit status: 0 when NEW is ACCEPTED and no
# gate trips, 1 on a rejection or a regression, 2 on unreadable input.
#
# Environment: DOSVERIFY (the binary; default target/release/dosverify), DOSVERIFY_GATES (the
# --fail-on gates; default volume-drop=0.01,status,level-drop=omega2:c2).
set -uo pipefail
if [ $# -ne 3 ]; then
  echo "usage: $0 MODEL GOLDEN OUTDIR" >&2
  exit 2
fi
model=$1 golden=$2 out=$3
bin=${DOSVERIFY:-target/release/dosverify}
gates=${DOSVERIFY_GATES:-volume-drop=0.01,status,level-drop=omega2:c2}
if [ ! -x "$bin" ]; then
  echo "certify-gate: no dosverify binary at $bin (build it: cargo build --release, or set DOSVERIFY)" >&2
  exit 2
fi
mkdir -p "$out"

# 1. Re-certify the (changed) model.
"$bin" certify "$model" -o "$out/new.cert.json" --quiet > "$out/certify.txt"
rc=$?
if [ $rc -ne 0 ]; then
  cat "$out/certify.txt"
  echo "certify-gate: certify failed (exit $rc)" >&2
  exit $rc
fi

# 2. Is the new certificate true? (the independent checker)
"$bin" check "$out/new.cert.json" --junit "$out/check.junit.xml" > "$out/check.txt"
check_rc=$?
head -1 "$out/check.txt"

# 3. Did the guarantee get worse? NEW was just checked, so skip the second check; if the check
#    failed, let diff run the checker itself so that its report carries the rejection.
checked=()
if [ $check_rc -eq 0 ]; then checked=(--checked); fi
"$bin" diff "$golden" "$out/new.cert.json" "${checked[@]}" --fail-on "$gates" \
  --markdown "$out/diff.md" --junit "$out/diff.junit.xml" > "$out/diff.txt"
diff_rc=$?
cat "$out/diff.txt"

if [ $check_rc -eq 2 ] || [ $diff_rc -eq 2 ]; then exit 2; fi
if [ $check_rc -ne 0 ] || [ $diff_rc -ne 0 ]; then
  echo "certify-gate: FAILED (check exit $check_rc, diff exit $diff_rc); reports in $out" >&2
  exit 1
fi
echo "certify-gate: passed; reports in $out"
