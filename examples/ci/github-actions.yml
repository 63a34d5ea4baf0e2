# GitHub Actions: when a model (or its system file) changes, re-certify it, check the new
# certificate and diff it against the golden certificate under regression gates; upload the
# reports (Markdown + JUnit) and fail the job on a regression. Copy to .github/workflows/.
#
# Layout assumed (as in this repository): certs/NAME.model.json with its golden certificate
# certs/NAME.cert.json. On a pull request the golden certificate is taken from the base branch,
# so a PR that also re-blesses the golden file is still compared with what was there before.
name: certificates

on:
  pull_request:
    paths: ["certs/**", "src/**", "check/**", "Cargo.lock"]
  push:
    branches: [main]
    paths: ["certs/**", "src/**", "check/**", "Cargo.lock"]

jobs:
  certify-gate:
    runs-on: ubuntu-24.04
    timeout-minutes: 60
    env:
      DOSVERIFY_GATES: volume-drop=0.01,status,level-drop=omega2:c2
    steps:
      - uses: actions/checkout@v4
        with:
          fetch-depth: 0            # the base branch, for the changed files and its golden certs

      - name: System packages (cmake, libclang, OpenBLAS, …)
        run: sudo bash scripts/deps.sh && bash scripts/deps.sh --check

      - uses: dtolnay/rust-toolchain@stable

      # One cache for the cargo registry and target/: target/release/build holds the HiGHS
      # build (about 10 minutes from source), so a warm cache builds dosverify in seconds.
      - uses: actions/cache@v4
        with:
          path: |
            ~/.cargo/registry/index
            ~/.cargo/registry/cache
            ~/.cargo/git/db
            target
          key: dosverify-${{ runner.os }}-${{ hashFiles('Cargo.lock') }}-${{ hashFiles('src/**', 'check/src/**') }}
          restore-keys: |
            dosverify-${{ runner.os }}-${{ hashFiles('Cargo.lock') }}-
            dosverify-${{ runner.os }}-

      - name: Build dosverify (once)
        run: cargo build --release --locked --bin dosverify

      - name: Certify, check and diff the changed models
        shell: bash
        run: |
          set -euo pipefail
          base=${{ github.event.pull_request.base.sha || github.event.before }}
          if [ -n "$base" ] && git cat-file -e "$base" 2>/dev/null; then
            # Models whose model, system or golden file changed; a change of the tool itself
            # (src/, check/, Cargo.lock) re-certifies every model.
            if git diff --quiet "$base" HEAD -- src check Cargo.lock; then
              models=$(git diff --name-only "$base" HEAD -- 'certs/*.model.json' 'certs/*.system.json' 'certs/*.cert.json' \
                       | sed -E 's/\.(model|system|cert)\.json$//' | sort -u | sed 's/$/.model.json/')
            else
              models=$(ls certs/*.model.json)
            fi
          else
            base=""
            models=$(ls certs/*.model.json)
          fi
          status=0
          for model in $models; do
            [ -f "$model" ] || continue
            name=$(basename "$model" .model.json)
            golden=certs/$name.cert.json
            mkdir -p "out/$name"
            # The golden certificate as it was on the base branch (else the committed one).
            if [ -n "$base" ] && git show "$base:$golden" > "out/$name/golden.cert.json" 2>/dev/null; then
              golden=out/$name/golden.cert.json
            fi
            echo "::group::$name"
            bash examples/ci/certify-gate.sh "$model" "$golden" "out/$name" || status=$?
            echo "::endgroup::"
            cat "out/$name/diff.md" >> "$GITHUB_STEP_SUMMARY" 2>/dev/null || true
          done
          exit $status

      - name: Upload the reports
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: certificate-reports
          path: |
            out/*/*.md
            out/*/*.txt
            out/*/*.junit.xml
            out/*/new.cert.json
          if-no-files-found: ignore
