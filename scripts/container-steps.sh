#!/usr/bin/env bash
# The steps of the Dockerfile, as a script: the Dockerfile's RUN lines call this file, so the
# same steps run without a container runtime (`host-test`, in .ci/run) as they do in an image
# build. System packages come from scripts/deps.sh (the one list) in both stages.
#
#   scripts/container-steps.sh build-deps            build stage: the build packages (root)
#   scripts/container-steps.sh build PREFIX          build stage: cargo install --locked --path .
#                                                    into PREFIX (or copy $DOSVERIFY_PREBUILT),
#                                                    plus PREFIX/share/dosverify/ (this script,
#                                                    deps.sh, a golden certificate for the smoke test)
#   scripts/container-steps.sh runtime-deps PREFIX   runtime stage: the runtime packages (root)
#   scripts/container-steps.sh smoke PREFIX          runtime stage: every shared library resolves,
#                                                    --version, deps --runtime, check → ACCEPTED
#   scripts/container-steps.sh host-test             all of the above on this machine, into a
#                                                    temporary PREFIX, with the binary already
#                                                    built (DOSVERIFY_PREBUILT, default
#                                                    target/release/dosverify): seconds, no rebuild;
#                                                    also checks that the Dockerfile runs these steps
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
step=${1:-}
prefix=${2:-}
share() { echo "$prefix/share/dosverify"; }
need_prefix() {
  if [ -z "$prefix" ]; then
    echo "container-steps: $step needs PREFIX" >&2
    exit 2
  fi
}

case "$step" in
  build-deps)
    bash "$here/deps.sh"
    bash "$here/deps.sh" --check
    ;;
  build)
    need_prefix
    root=$(cd "$here/.." && pwd)
    if [ -n "${DOSVERIFY_PREBUILT:-}" ]; then
      install -D -m 755 "$DOSVERIFY_PREBUILT" "$prefix/bin/dosverify"
    else
      (cd "$root" && cargo install --locked --path . --root "$prefix" --bin dosverify)
      rm -f "$prefix/.crates.toml" "$prefix/.crates2.json"
    fi
    mkdir -p "$(share)"
    cp "$here/deps.sh" "$here/container-steps.sh" "$(share)/"
    cp "$root/certs/paper_2d.cert.json" "$(share)/"
    ;;
  runtime-deps)
    need_prefix
    bash "$(share)/deps.sh" --runtime
    bash "$(share)/deps.sh" --runtime --check
    ;;
  smoke)
    need_prefix
    bin=$prefix/bin/dosverify
    if ldd "$bin" | grep -q "not found"; then
      ldd "$bin" | grep "not found" >&2
      echo "container-steps: shared libraries missing at run time (add them to scripts/deps.sh --runtime)" >&2
      exit 1
    fi
    "$bin" --version
    "$bin" deps --runtime
    out=$("$bin" check "$(share)/paper_2d.cert.json")
    if [ "$(printf '%s\n' "$out" | head -1)" != ACCEPTED ]; then
      printf '%s\n' "$out" | head -5 >&2
      echo "container-steps: the bundled golden certificate was not ACCEPTED" >&2
      exit 1
    fi
    echo "container-steps: smoke test passed (paper_2d.cert.json ACCEPTED)"
    ;;
  host-test)
    root=$(cd "$here/.." && pwd)
    # The Dockerfile must run exactly these steps, so that testing them here tests the image.
    for s in build-deps build runtime-deps smoke; do
      if ! grep -Eq "^RUN .*container-steps\.sh $s( |$)" "$root/Dockerfile"; then
        echo "container-steps: the Dockerfile does not run the step $s" >&2
        exit 1
      fi
    done
    export DOSVERIFY_PREBUILT=${DOSVERIFY_PREBUILT:-$root/target/release/dosverify}
    if [ ! -x "$DOSVERIFY_PREBUILT" ]; then
      echo "container-steps: no binary at $DOSVERIFY_PREBUILT (cargo build --release first)" >&2
      exit 2
    fi
    tmp=$(mktemp -d)
    trap 'rm -rf "$tmp"' EXIT
    bash "$0" build-deps
    bash "$0" build "$tmp/opt"
    # The runtime stage runs the copies in PREFIX/share, as the image does.
    bash "$tmp/opt/share/dosverify/container-steps.sh" runtime-deps "$tmp/opt"
    bash "$tmp/opt/share/dosverify/container-steps.sh" smoke "$tmp/opt"
    echo "container-steps: host test passed (the Dockerfile's steps, without a container runtime)"
    ;;
  *)
    sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
    ;;
esac
