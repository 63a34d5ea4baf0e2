# GitLab CI: when a model (or its system file) changes, re-certify it, check the new
# certificate and diff it against the golden certificate under regression gates; keep the
# reports (Markdown + JUnit, shown in the merge request's test report) and fail the job on a
# regression. Include from .gitlab-ci.yml or copy the job.
#
# Layout assumed (as in this repository): certs/NAME.model.json with its golden certificate
# certs/NAME.cert.json. In a merge request the golden certificate is taken from the target
# branch's merge base.
certify-gate:
  image: rust:1-bookworm
  variables:
    CARGO_HOME: $CI_PROJECT_DIR/.cargo
    GIT_DEPTH: 0
    DOSVERIFY_GATES: volume-drop=0.01,status,level-drop=omega2:c2
  # The cargo registry and target/ (which holds the HiGHS build, about 10 minutes from source).
  cache:
    key:
      files: [Cargo.lock]
    paths:
      - .cargo/registry/index
      - .cargo/registry/cache
      - .cargo/git/db
      - target/
  rules:
    - if: $CI_PIPELINE_SOURCE == "merge_request_event"
      changes: ["certs/**/*", "src/**/*", "check/**/*", "Cargo.lock"]
    - if: $CI_COMMIT_BRANCH == $CI_DEFAULT_BRANCH
      changes: ["certs/**/*", "src/**/*", "check/**/*", "Cargo.lock"]
  before_script:
    - bash scripts/deps.sh && bash scripts/deps.sh --check    # root in the image: installs
    - cargo build --release --locked --bin dosverify          # once, for every model below
  script:
    - |
      set -uo pipefail
      base=${CI_MERGE_REQUEST_DIFF_BASE_SHA:-${CI_COMMIT_BEFORE_SHA:-}}
      if [ -n "$base" ] && git cat-file -e "$base" 2>/dev/null; then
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
        if [ -n "$base" ] && git show "$base:$golden" > "out/$name/golden.cert.json" 2>/dev/null; then
          golden=out/$name/golden.cert.json
        fi
        bash examples/ci/certify-gate.sh "$model" "$golden" "out/$name" || status=$?
      done
      exit $status
  artifacts:
    when: always
    expose_as: certificate reports
    paths:
      - out/
    reports:
      junit:
        - out/*/check.junit.xml
        - out/*/diff.junit.xml
