#!/usr/bin/env bash
# The system packages the build needs, decided per Debian package (`dpkg-query`), never by file
# globs (a glob once took libclang-cpp for libclang and skipped libclang-dev).
#   HiGHS (highs-sys builds it from source): cmake and make (cmake only recommends make, and
#   --no-install-recommends leaves it out), g++, libclang-dev (bindgen).
#   Clarabel's PSD cone (sdp-openblas, linked to the system library): libopenblas-dev,
#   libgfortran-12-dev, pkg-config.
#   The report's figures (plotters' text: font-kit links fontconfig and freetype through
#   pkg-config): libfontconfig1-dev (it brings libfreetype-dev).
# What the built binary needs at run time (`--runtime`, the container's runtime image): the
# shared libraries it links (`ldd`), one font for the figures' labels, and git (the CI recipe
# for other repositories, examples/ci/user-repo, reads golden certificates of a base revision).
#
#   scripts/deps.sh [--runtime]            install what is missing (apt-get, as root), say what
#   scripts/deps.sh [--runtime] --check    only list what is missing; exit 1 if anything is
#   scripts/deps.sh [--runtime] --list     print the package names, one a line
#
# This file is the one list: `dosverify deps` runs this script (compiled into the binary), and
# the Dockerfile runs it in both stages.
set -euo pipefail
build_packages=(cmake make g++ libclang-dev pkg-config libopenblas-dev libgfortran-12-dev libfontconfig1-dev)
runtime_packages=(libopenblas0 libgfortran5 libfontconfig1 libfreetype6 fonts-dejavu-core git)

packages=("${build_packages[@]}")
kind=build
mode=install
for a in "$@"; do
  case "$a" in
    --runtime) packages=("${runtime_packages[@]}"); kind=runtime ;;
    --check) mode=check ;;
    --list) mode=list ;;
    -h|--help) sed -n '2,17p' "$0" 2>/dev/null | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "deps: unknown option $a (use --runtime, --check, --list)" >&2; exit 2 ;;
  esac
done

if [ "$mode" = list ]; then
  printf '%s\n' "${packages[@]}"
  exit 0
fi
if ! command -v dpkg-query >/dev/null 2>&1; then
  echo "deps: not a Debian-based system (no dpkg-query); install the equivalents of the Debian $kind packages: ${packages[*]}" >&2
  exit 1
fi

missing=()
for p in "${packages[@]}"; do
  # `dpkg -s` also succeeds for removed-but-configured packages: require "install ok installed".
  if [ "$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)" != "install ok installed" ]; then
    missing+=("$p")
  fi
done

if [ "$mode" = check ]; then
  if [ ${#missing[@]} -ne 0 ]; then
    echo "deps: missing $kind system packages: ${missing[*]}" >&2
    exit 1
  fi
  echo "deps: all ${#packages[@]} $kind system packages present (${packages[*]})"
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
  echo "deps: missing $kind system packages: ${missing[*]}" >&2
  echo "install them first, e.g.: sudo apt-get install -y ${missing[*]}" >&2
  exit 1
fi
