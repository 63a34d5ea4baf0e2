# The two set-up-free commands of the README.
.PHONY: demo test deps

deps:
	@bash scripts/deps.sh

# Main job on the bundled 2-D paper example: baseline -> train -> certify -> check -> simulate -> report.
demo: deps
	cargo run --release -- run examples/paper_2d.json --out out/paper_2d

# All tests (optimized test profile). The property tests draw from a fixed seed so a run is
# reproducible; `make test PROPTEST_RNG_SEED=<n>` explores other cases.
PROPTEST_RNG_SEED ?= 20261213
export PROPTEST_RNG_SEED
test: deps
	cargo test --workspace
