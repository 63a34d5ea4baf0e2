# GitLab CI for a repository of your own that keeps models and golden certificates
# (models/NAME.model.json, golden/NAME.cert.json): a pinned dosverify certifies, checks and
# diffs every changed model against its golden certificate under regression gates; the JUnit
# files show in the merge request, the Markdown summary is kept as an artifact.
# Include from .gitlab-ci.yml; copy dosverify-gate.sh to ci/dosverify-gate.sh.
#
# The pin is the image tag: an image built from dosverify's Dockerfile at the version you want
# (`docker build -t $REGISTRY/dosverify:0.1.0 .` in a dosverify checkout, then push). The image
# has git, bash and dosverify; its entrypoint is dosverify, so the job overrides it.
# Without an image, extend `.dosverify-from-source` below instead (cargo install of a pinned
# commit, ~/.cargo/bin cached by the pin).

variables:
  DOSVERIFY_IMAGE: registry.example.com/tools/dosverify:0.1.0
  DOSVERIFY_GATES: volume-drop=0.01,status,level-drop=omega2:c2

.dosverify-gate:
  variables:
    GIT_DEPTH: 0                  # the base revision, for the golden certificates and the changes
  rules:
    - if: $CI_PIPELINE_SOURCE == "merge_request_event"
      changes: ["models/**/*", "golden/**/*", "ci/dosverify-gate.sh", ".gitlab-ci.yml"]
    - if: $CI_COMMIT_BRANCH == $CI_DEFAULT_BRANCH
      changes: ["models/**/*", "golden/**/*", "ci/dosverify-gate.sh", ".gitlab-ci.yml"]
  script:
    - dosverify --version
    - |
      set -uo pipefail
      base=${CI_MERGE_REQUEST_DIFF_BASE_SHA:-${CI_COMMIT_BEFORE_SHA:-}}
      args=(--out out)
      if [ -n "$base" ] && git cat-file -e "$base^{commit}" 2>/dev/null; then
        args+=(--base "$base" --changed-only)
      fi
      bash ci/dosverify-gate.sh "${args[@]}"
  artifacts:
    when: always
    expose_as: dosverify reports
    paths:
      - out/
    reports:
      junit: out/junit/*.xml

dosverify-certificates:
  extends: .dosverify-gate
  image:
    name: $DOSVERIFY_IMAGE
    entrypoint: [""]

# The same job from source: Debian 12 with Rust, the pinned commit installed with cargo and
# cached (the first run builds HiGHS: about 12 minutes on 2 cores).
.dosverify-from-source:
  extends: .dosverify-gate
  image: rust:1.95-bookworm
  variables:
    GIT_DEPTH: 0
    DOSVERIFY_GIT: https://github.com/dosverify/dosverify
    DOSVERIFY_REV: 0000000000000000000000000000000000000000   # the pinned dosverify commit
    DOSVERIFY_HOME: $CI_PROJECT_DIR/.dosverify
  cache:
    key: dosverify-$DOSVERIFY_REV
    paths: [.dosverify/]
  before_script:
    - |
      set -euo pipefail
      git init -q /tmp/dosverify
      git -C /tmp/dosverify fetch -q --depth 1 "$DOSVERIFY_GIT" "$DOSVERIFY_REV"
      git -C /tmp/dosverify checkout -q FETCH_HEAD
      mkdir -p "$DOSVERIFY_HOME/share"
      cp /tmp/dosverify/scripts/deps.sh "$DOSVERIFY_HOME/share/"
      if [ ! -x "$DOSVERIFY_HOME/bin/dosverify" ]; then
        bash "$DOSVERIFY_HOME/share/deps.sh" && bash "$DOSVERIFY_HOME/share/deps.sh" --check
        cargo install --locked --git "$DOSVERIFY_GIT" --rev "$DOSVERIFY_REV" --root "$DOSVERIFY_HOME" dosverify
      fi
      bash "$DOSVERIFY_HOME/share/deps.sh" --runtime
      export PATH=$DOSVERIFY_HOME/bin:$PATH
