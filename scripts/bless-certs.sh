#!/usr/bin/env bash
# Regenerate the golden certificates in certs/ ON PURPOSE ONLY: set DOSVERIFY_BLESS=1.
# For each paper system: certify the committed model, check; then write
# the tampered set certs/bad/ from the 2-D certificate (each with the reason it must produce; the
# tampering code is a test helper of the checker crate, run through its make_bad example).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${DOSVERIFY_BLESS:-}" != 1 ]; then
  echo "refusing to overwrite certs/: set DOSVERIFY_BLESS=1 to regenerate the golden certificates" >&2
  exit 2
fi
bash scripts/deps.sh
cargo build --release --workspace
bin=target/release/dosverify
# The models are inputs: a certifier change re-certifies them as they are. Retrain (seed 1) only
# with DOSVERIFY_RETRAIN=1 -- a new network changes every figure in the README. A system file
# already in certs/ is kept (vdp_reversed's copy turns the extension off to keep its golden file
# small); otherwise it is copied from examples/.
for s in paper_2d paper_3d pendulum_upright vdp_reversed; do
  if [ "${DOSVERIFY_RETRAIN:-}" = 1 ] || [ ! -f "certs/$s.model.json" ]; then
    [ -f "certs/$s.system.json" ] || cp "examples/$s.json" "certs/$s.system.json"
    "$bin" train "certs/$s.system.json" -o "certs/$s.model.json" --seed 1 --quiet
  fi
  "$bin" certify "certs/$s.model.json" -o "certs/$s.cert.json" --quiet --facts "target/$s.facts.json"
  "$bin" check "certs/$s.cert.json" | head -1
done
rm -rf certs/bad && mkdir -p certs/bad
cargo run --release -q -p dosverify-check --example make_bad -- certs/paper_2d.cert.json certs/bad
# The parts the paper systems do not have: a Krawczyk centre box, a system without inputs.
for s in pendulum_upright vdp_reversed; do
  cargo run --release -q -p dosverify-check --example make_bad -- "certs/$s.cert.json" certs/bad --equilibrium
done
