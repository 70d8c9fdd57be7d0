# rightplace: `make demo` runs every stage on the built-in dataset and prints the table;
# `make test` runs the checks CI runs. Make only orders the stages: the store decides what is
# up to date, so a second `make demo` recomputes nothing.

PRESET   ?= demo
CONFIG   ?= pipeline.toml
CACHE    ?= cache/$(PRESET)
DATASET  ?= out/$(PRESET)/dataset
OUT      ?= out/$(PRESET)
BIN      := target/release
STAGES   := predict normals semantics scangraph render score train
RP_FLAGS := --config $(CONFIG) --cache $(CACHE)
# Optional runtimes of the release build (cargo features): ONNX=1 adds `onnx` ([predict]'s ONNX
# models, tract), CANDLE=1 `candle-reference` ([trainpv] backend = "candle"). `make test` builds
# every feature.
FEATURES ?= $(if $(filter 1,$(ONNX)),onnx) $(if $(filter 1,$(CANDLE)),candle-reference)
CARGO_FEATURES := $(if $(strip $(FEATURES)),--features "$(strip $(FEATURES))")
# What lint and test build: every optional runtime, so nothing goes untested (rp-dsift's `vlfeat`
# needs a system library and is left to `cargo test -p rp-dsift --features vlfeat`).
TEST_FEATURES := --features onnx,candle-reference

.PHONY: demo tiny build dataset import stages eval test slurm-test lint fmt bench clean why

demo: build dataset import stages eval

tiny:
	$(MAKE) demo PRESET=tiny

build:
	cargo build --release --bins $(CARGO_FEATURES)

dataset: build
	$(BIN)/rp-synth --config $(CONFIG) --preset $(PRESET) --out $(DATASET)

import: dataset
	$(BIN)/rp-import $(RP_FLAGS) --dataset $(DATASET)

stages: import
	@for s in $(STAGES); do $(BIN)/rp-$$s $(RP_FLAGS) || exit 1; done

eval: stages
	$(BIN)/rp-eval $(RP_FLAGS) --out $(OUT)

why: build
	$(BIN)/rp-inspect $(RP_FLAGS) why

lint:
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets $(TEST_FEATURES) -- -D warnings

test: lint
	cargo test --workspace $(TEST_FEATURES) --no-fail-fast

# The tiny preset through a real single-node Slurm (N = 3, one shard cancelled and resumed) against
# the unsharded run; needs root (installs and starts Slurm).
# SLURM_BIN=target/debug uses the binaries `make test` built (CI does), skipping the release build.
SLURM_BIN ?= $(BIN)
slurm-test: $(if $(filter $(BIN),$(SLURM_BIN)),build)
	BIN=$(abspath $(SLURM_BIN)) tools/slurm/test.sh tiny 3

bench:
	cargo bench -p rp-dsift -p rp-geom -p rp-trainpv -p rp-mat --features rp-trainpv/candle-reference

clean:
	rm -rf cache out
