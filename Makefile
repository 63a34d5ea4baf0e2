# The two set-up-free commands of the README. Both build on the release profile, so the heavy
# dependencies (HiGHS, from source) are compiled once and shared by `make demo` and `make test`.
.PHONY: demo test deps

deps:
	@bash scripts/deps.sh

# Main job on the bundled 2-D paper example: baseline -> train -> certify -> check -> simulate -> report.
demo: deps
	cargo run --release -- run examples/paper_2d.json --out out/paper_2d

# All tests, on the release profile (the dependency builds of `make demo`). The property tests
# draw from a fixed seed so a run is reproducible; `make test PROPTEST_RNG_SEED=<n>` explores
# other cases.
PROPTEST_RNG_SEED ?= 20261213
export PROPTEST_RNG_SEED
test: deps
	cargo test --release --workspace
