#!/usr/bin/env bash
# The system packages the build needs, decided per Debian package (`dpkg -s`), never by file
# globs (a glob once took libclang-cpp for libclang and skipped libclang-dev).
#   HiGHS (highs-sys builds it from source): cmake, g++, libclang-dev (bindgen).
#   Clarabel's PSD cone (sdp-openblas, linked to the system library): libopenblas-dev,
#   libgfortran-12-dev, pkg-config.
# `scripts/deps.sh` installs what is missing (apt-get, as root) and prints what it installs;
# `scripts/deps.sh --check` only lists what is missing and exits 1 if anything is.
set -euo pipefail
packages=(cmake g++ libclang-dev pkg-config libopenblas-dev libgfortran-12-dev)

missing=()
for p in "${packages[@]}"; do
  # `dpkg -s` also succeeds for removed-but-configured packages: require "install ok installed".
  if [ "$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)" != "install ok installed" ]; then
    missing+=("$p")
  fi
done

if [ "${1:-}" = "--check" ]; then
  if [ ${#missing[@]} -ne 0 ]; then
    echo "deps: missing system packages: ${missing[*]}" >&2
    exit 1
  fi
  echo "deps: all ${#packages[@]} system packages present (${packages[*]})"
  exit 0
fi

if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "deps: installing ${missing[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  echo "deps: installed ${missing[*]}" >&2
else
  echo "deps: missing system packages: ${missing[*]}" >&2
  echo "install them first, e.g.: sudo apt-get install -y ${missing[*]}" >&2
  exit 1
fi
