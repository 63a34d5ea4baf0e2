# GitHub Actions for a repository of your own that keeps models and golden certificates
# (models/NAME.model.json, golden/NAME.cert.json): install a pinned dosverify, then certify,
# check and diff every changed model against its golden certificate under regression gates.
# Copy to .github/workflows/dosverify.yml and dosverify-gate.sh to ci/dosverify-gate.sh.
#
# The pin is DOSVERIFY_REV (a commit of dosverify: the tool and its checker are one version).
# The installed binary is cached under ~/.cargo/bin, keyed by the pin: the first run builds it
# (about 12 minutes on 2 cores, most of it HiGHS), later runs restore it in seconds. Changing
# the pin re-certifies every model (their golden certificates name the older version).
#
# With a container image built from dosverify's Dockerfile instead (no build at all), replace
# the cache and install steps by
#   container: { image: "ghcr.io/YOUR-ORG/dosverify:0.1.0" }
# (the image has git, bash and dosverify on the PATH).
name: dosverify certificates

on:
  pull_request:
    paths: ["models/**", "golden/**", "ci/dosverify-gate.sh", ".github/workflows/dosverify.yml"]
  push:
    branches: [main]
    paths: ["models/**", "golden/**", "ci/dosverify-gate.sh", ".github/workflows/dosverify.yml"]

env:
  DOSVERIFY_GIT: https://github.com/dosverify/dosverify
  DOSVERIFY_REV: 0000000000000000000000000000000000000000   # the pinned dosverify commit
  DOSVERIFY_GATES: volume-drop=0.01,status,level-drop=omega2:c2

jobs:
  certificates:
    runs-on: ubuntu-24.04
    # Debian 12, as dosverify's scripts/deps.sh expects (its package names), with Rust; root.
    container: rust:1.95-bookworm
    timeout-minutes: 45
    steps:
      - uses: actions/checkout@v4
        with:
          fetch-depth: 0            # the base revision, for the golden certificates and the changes

      - name: Restore the pinned dosverify
        id: cache
        uses: actions/cache@v4
        with:
          path: |
            ~/.cargo/bin/dosverify
            ~/.cargo/share/dosverify
          key: dosverify-${{ env.DOSVERIFY_REV }}-bookworm

      - name: Fetch the pinned dosverify's package list
        shell: bash
        run: |
          set -euo pipefail
          # scripts/deps.sh of the pinned commit: the one list of system packages.
          git init -q /tmp/dosverify
          git -C /tmp/dosverify fetch -q --depth 1 "$DOSVERIFY_GIT" "$DOSVERIFY_REV"
          git -C /tmp/dosverify checkout -q FETCH_HEAD
          mkdir -p ~/.cargo/share/dosverify
          cp /tmp/dosverify/scripts/deps.sh ~/.cargo/share/dosverify/

      - name: Build and install the pinned dosverify (cache miss only)
        if: steps.cache.outputs.cache-hit != 'true'
        shell: bash
        run: |
          set -euo pipefail
          bash ~/.cargo/share/dosverify/deps.sh && bash ~/.cargo/share/dosverify/deps.sh --check
          cargo install --locked --git "$DOSVERIFY_GIT" --rev "$DOSVERIFY_REV" --root ~/.cargo dosverify

      - name: Run-time packages and the version
        shell: bash
        run: |
          set -euo pipefail
          bash ~/.cargo/share/dosverify/deps.sh --runtime
          echo "$HOME/.cargo/bin" >> "$GITHUB_PATH"
          ~/.cargo/bin/dosverify --version

      - name: Certify, check and diff the changed models
        shell: bash
        run: |
          set -uo pipefail
          # The checkout belongs to another user than the container's root.
          git config --global --add safe.directory "$GITHUB_WORKSPACE"
          base=${{ github.event.pull_request.base.sha || github.event.before }}
          args=(--out out)
          if [ -n "$base" ] && git cat-file -e "$base^{commit}" 2>/dev/null; then
            args+=(--base "$base" --changed-only)
          fi
          status=0
          bash ci/dosverify-gate.sh "${args[@]}" || status=$?
          cat out/summary.md >> "$GITHUB_STEP_SUMMARY" 2>/dev/null || true
          exit $status

      - name: Upload the reports (Markdown, JUnit, new certificates)
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: dosverify-reports
          path: |
            out/summary.md
            out/junit/*.xml
            out/*/*.md
            out/*/*.txt
            out/*/new.cert.json
          if-no-files-found: ignore

      # Optional: show the JUnit files as a check run (a third-party action; needs
      # `permissions: checks: write`).
      # - uses: mikepenz/action-junit-report@v4
      #   if: always()
      #   with: { report_paths: "out/junit/*.xml" }
