# The two set-up-free commands of the README.
.PHONY: demo test deps

deps:
	@bash scripts/deps.sh

# Main job on the bundled 2-D paper example: baseline -> train -> certify -> check -> simulate -> report.
demo: deps
	cargo run --release -- run examples/paper_2d.json --out out/paper_2d

# All tests (optimized test profile), formatting and lints.
test: deps
	cargo test --workspace
