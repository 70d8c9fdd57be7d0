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

# Clippy twice: with every feature (all code and tests), then the default build `make demo`
# compiles (the paths without the runtimes; the dependencies' checks are shared).
lint:
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets $(TEST_FEATURES) -- -D warnings
	cargo clippy --workspace --all-targets -- -D warnings

# `make test` lints while it builds: clippy-driver compiles the workspace's crates (as
# `cargo clippy` runs it, with -D warnings), so the dependencies build once for clippy and tests
# alike. First every target with every feature (clippy --all-targets), then the suite; then the
# crates with optional runtimes as the default build has them (the fast TrainPV path alone, the
# refusal to load a model without the ONNX runtime), linted and tested the same way.
CLIPPY_DRIVER ?= $(shell rustup which clippy-driver 2>/dev/null || command -v clippy-driver)
LINTING := RUSTC_WORKSPACE_WRAPPER="$(CLIPPY_DRIVER)" CLIPPY_ARGS=-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__
DEFAULT_BUILD_CRATES := -p rp-trainpv -p rp-predict -p rp-config

# Each step's start time is printed (`make test: HH:MM:SS step`), so a CI log shows where the
# minutes go.
STEP = @echo "make test: $$(date -u +%T) $(1)"

test:
	@test -x "$(CLIPPY_DRIVER)" || { echo "make test: clippy-driver not found (rustup component add clippy)" >&2; exit 1; }
	$(call STEP,fmt)
	cargo fmt --all -- --check
	$(call STEP,build and lint every target with every feature)
	$(LINTING) cargo test --workspace --all-targets $(TEST_FEATURES) --no-run
	$(call STEP,run the suite)
	$(LINTING) cargo test --workspace $(TEST_FEATURES) --no-fail-fast
	$(call STEP,build and lint the default build's optional-runtime crates)
	$(LINTING) cargo test $(DEFAULT_BUILD_CRATES) --all-targets --no-run
	$(call STEP,run their tests)
	$(LINTING) cargo test $(DEFAULT_BUILD_CRATES) --no-fail-fast
	$(call STEP,done)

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
