# dosverify as a container image: a Debian build stage (Rust, the build packages of
# scripts/deps.sh, HiGHS compiled from source: about 10 minutes on 2 cores) and a small Debian
# runtime stage with `dosverify` on the PATH (the runtime packages of scripts/deps.sh --runtime).
# Every RUN step is a step of scripts/container-steps.sh, which CI also runs without a container
# runtime (`bash scripts/container-steps.sh host-test`).
#
#   docker build -t dosverify:0.1.0 .
#   docker run --rm -v "$PWD:/work" dosverify:0.1.0 check certs/paper_2d.cert.json
#
# The image's entrypoint is `dosverify`; CI systems that want a shell (GitLab's `image:`)
# override it (examples/ci/user-repo/gitlab-ci.yml).
ARG RUST_IMAGE=rust:1.95-bookworm
ARG RUNTIME_IMAGE=debian:bookworm-slim

FROM ${RUST_IMAGE} AS build
WORKDIR /src
# The system packages first, as their own layer: it changes only with the list.
COPY scripts/deps.sh scripts/container-steps.sh scripts/
RUN bash scripts/container-steps.sh build-deps
COPY . .
RUN bash scripts/container-steps.sh build /opt/dosverify

FROM ${RUNTIME_IMAGE} AS runtime
COPY --from=build /opt/dosverify /opt/dosverify
RUN bash /opt/dosverify/share/dosverify/container-steps.sh runtime-deps /opt/dosverify \
    && rm -rf /var/lib/apt/lists/*
RUN bash /opt/dosverify/share/dosverify/container-steps.sh smoke /opt/dosverify
ENV PATH=/opt/dosverify/bin:$PATH
WORKDIR /work
ENTRYPOINT ["dosverify"]
CMD ["--help"]
