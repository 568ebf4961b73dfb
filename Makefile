# vp2p: two commands on a fresh machine.
#   make test   builds everything and runs every test suite (the Python lint, Rust, then the
#               trainer's pytest)
#   make demo   runs the main job end to end on a generated frame
# and `make install PREFIX=...` puts `vp2p` on PATH.
# Everything here bootstraps itself (cargo builds; Python environments where a target needs one).

CARGO ?= cargo
VP2P := target/release/vp2p
SHARED ?= ../shared/data
DEMO_DIR := target/demo

.PHONY: all build test demo clean ort install

all: build

build:
	$(CARGO) build --release -p vp2p-cli

# One build profile (release) for the tests, the benches, the tool and the trainer's extension,
# so each crate compiles once; the trainer's pip downloads run beside the Rust build.
test: disk-check ort
	$(MAKE) lint-python
	$(MAKE) -j2 test-rust train-deps
	$(MAKE) test-python

# A first `make test` needs about 12 GB: 9.8 GB stay (the trainer's torch, the PyPI Linux wheel
# with its CUDA libraries, 6.8 GB in .venv; cargo's release target of tests, benches and
# examples, 3 GB) and pip holds about 3.5 GB of wheels in the temporary folder while it
# installs (measured on a fresh clone). Too little room is said at once, not as a build error
# half-way.
DISK_NEED_GB := 12
.PHONY: disk-check
disk-check:
	@test -f $(TRAIN_VENV)/.train-requirements || { \
	  free=$$(df -Pk . | awk 'NR==2 {print int($$4 / 1048576)}'); \
	  if [ "$$free" -lt 7 ]; then echo "make test: $$free GB free on this disk; a first run needs about $(DISK_NEED_GB) GB (torch in $(TRAIN_VENV), cargo's target)" >&2; exit 1; \
	  elif [ "$$free" -lt $(DISK_NEED_GB) ]; then echo "make test: warning: $$free GB free on this disk; a first run needs about $(DISK_NEED_GB) GB" >&2; fi; }

# The library also builds and passes its unit tests without ONNX Runtime (no default features:
# the readers, the pair protocol, the plan, the matcher and the solvers alone), in the same
# target directory.
# The suites' scratch folders (std::env::temp_dir) go into one folder of the build, emptied
# when a run starts and removed when the suites pass, rather than piling up in /tmp.
TEST_TMP := $(abspath target/test-tmp)
.PHONY: test-rust
test-rust: bag-venv
	$(CARGO) fmt --all --check
	MAKEFLAGS= $(CARGO) clippy --release --workspace --all-targets -- -D warnings
	MAKEFLAGS= $(CARGO) clippy --release -p vp2p-core --no-default-features --lib -- -D warnings
	MAKEFLAGS= $(CARGO) build --release --workspace --all-targets
	MAKEFLAGS= $(CARGO) build --release -p vp2p-core --no-default-features
	rm -rf $(TEST_TMP) && mkdir -p $(TEST_TMP)
	MAKEFLAGS= TMPDIR=$(TEST_TMP) VP2P_REQUIRE_ORT=1 VP2P_REQUIRE_BAG_TOOLS=1 $(CARGO) test --release --workspace
	MAKEFLAGS= TMPDIR=$(TEST_TMP) $(CARGO) test --release -p vp2p-core --no-default-features --lib
	rm -rf $(TEST_TMP)

# The recording tests' Python tools (tests/bag/*.py: a KITTI drive written as a ROS 2 bag, and
# decoded again, by mcap-ros2-support), pinned, in a small environment under target/.
BAG_VENV := target/bag-venv
BAG_PIP := mcap==1.6.0 mcap-ros2-support==0.6.0 zstandard==0.26.0 lz4==4.4.5 numpy==2.2.6 pillow==11.3.0

.PHONY: bag-venv
bag-venv:
	@test -x $(BAG_VENV)/bin/python || python3 -m venv $(BAG_VENV)
	@test -f $(BAG_VENV)/.bag-pinned || { $(BAG_VENV)/bin/pip install -q $(BAG_PIP) && touch $(BAG_VENV)/.bag-pinned; }

# The project's Python linted by ruff (pinned, in a small environment under target/; the rules
# and the line length in ruff.toml): the trainer's package and tests, the recording tests'
# tools, the benches' reports and the scripts' Python, if any. Seconds, so `make test` runs it
# first.
LINT_VENV := target/lint-venv
RUFF_VERSION := 0.17.5
LINT_PATHS := crates/vp2p-train-export/python crates/vp2p-train-export/tests tests/bag benches \
  $(wildcard scripts/*.py)

.PHONY: lint-python
lint-python:
	@test -x $(LINT_VENV)/bin/python || python3 -m venv $(LINT_VENV)
	@test -f $(LINT_VENV)/.ruff-$(RUFF_VERSION) || { $(LINT_VENV)/bin/pip install -q ruff==$(RUFF_VERSION) && touch $(LINT_VENV)/.ruff-$(RUFF_VERSION); }
	$(LINT_VENV)/bin/ruff check --no-cache $(LINT_PATHS)

demo: ort build
	@echo "== a synthetic KITTI-like frame, registered with the default model =="
	@# Exit code 3 is "no pose found" (reported, not a failure of the demo itself).
	$(VP2P) demo --out $(DEMO_DIR) || [ $$? -eq 3 ]
	@echo "== frame 0 of the shared KITTI raw drive, if present =="
	@if [ -d $(SHARED)/kitti-raw/2011_09_26 ]; then d=$(SHARED)/kitti-raw/2011_09_26/2011_09_26_drive_unknown_sync; \
	  $(VP2P) register --image $$d/image_02/data/0000000000.png --cloud $$d/velodyne_points/data/0000000000.bin \
	    --calib $(SHARED)/kitti-raw/2011_09_26 --json $(DEMO_DIR)/kitti-raw.json --overlay $(DEMO_DIR)/kitti-raw.png || [ $$? -eq 3 ]; \
	  else echo "($(SHARED) is absent: skipped)"; fi

# `vp2p` on PATH: the binary into PREFIX/bin and ONNX Runtime's library into PREFIX/lib, where
# the binary looks for it (beside itself, then ../lib); the default model is built in.
PREFIX ?= $(HOME)/.local

install: ort build
	install -d $(PREFIX)/bin $(PREFIX)/lib
	install -m 755 $(VP2P) $(PREFIX)/bin/vp2p
	install -m 644 target/release/libonnxruntime.so.$(ORT_VERSION) $(PREFIX)/lib/
	@echo "installed $(PREFIX)/bin/vp2p and $(PREFIX)/lib/libonnxruntime.so.$(ORT_VERSION); $(PREFIX)/bin must be on PATH"

clean:
	$(CARGO) clean

# Fuzzing (not part of `make test`): every reader a user's file reaches, FUZZ_SECONDS seconds a
# target, one after another at nice 19 (fuzz/run.sh; cargo-fuzz is installed when missing).
FUZZ_SECONDS ?= 60

.PHONY: fuzz
fuzz:
	bash fuzz/run.sh $(FUZZ_SECONDS)

# ONNX Runtime's shared library for `vp2p` (ort loads it at run time): the onnxruntime wheel,
# alone (--no-deps), in the project's virtual environment .venv (the trainer's, which pins the
# same version); its library is copied beside target/release/vp2p (test binaries look there too).
ORT_VERSION := 1.31.1
TRAIN_VENV := .venv
ORT_STAMP := $(TRAIN_VENV)/.onnxruntime-$(ORT_VERSION)

ort: $(ORT_STAMP)
	@mkdir -p target/release
	@cp -f $(TRAIN_VENV)/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.$(ORT_VERSION) target/release/

$(ORT_STAMP):
	@test -x $(TRAIN_VENV)/bin/pip || python3 -m venv $(TRAIN_VENV)
	$(TRAIN_VENV)/bin/pip install -q --no-cache-dir --no-deps onnxruntime==$(ORT_VERSION)
	@ls $(TRAIN_VENV)/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.$(ORT_VERSION) >/dev/null
	@touch $@

# PnP side by side: vp2p (release build) against OpenCV solvePnPRansac and PoseLib on the very
# same correspondence sets, one thread each; writes target/bench/pnp.json and pnp.md.
PNP_VENV := target/bench/venv
PNP_PROBLEMS ?= 300
PNP_PIP := numpy==2.2.6 opencv-python-headless==4.12.0.88 poselib==2.0.5

.PHONY: bench-pnp
bench-pnp:
	@test -x $(PNP_VENV)/bin/python || python3 -m venv $(PNP_VENV)
	@test -f $(PNP_VENV)/.pnp-pinned || { $(PNP_VENV)/bin/pip install -q $(PNP_PIP) && touch $(PNP_VENV)/.pnp-pinned; }
	$(CARGO) run --release --example pnp_bench -- --out target/bench/pnp --problems $(PNP_PROBLEMS)
	OMP_NUM_THREADS=1 $(PNP_VENV)/bin/python benches/pnp_compare.py --dir target/bench/pnp --out target/bench

# Geometry stages (pair protocol, GeometryPlan, matcher, plain GEMM) by criterion, NumPy's
# product + arg-max on the same matrices; writes target/bench/geometry.json.
GEOM_VENV := target/bench/venv-geometry
GEOM_PIP := numpy==2.2.6

.PHONY: bench-geometry
bench-geometry:
	@test -x $(GEOM_VENV)/bin/python || python3 -m venv $(GEOM_VENV)
	@test -f $(GEOM_VENV)/.pinned || { $(GEOM_VENV)/bin/pip install -q $(GEOM_PIP) && touch $(GEOM_VENV)/.pinned; }
	$(CARGO) bench --bench geometry
	$(GEOM_VENV)/bin/python benches/geometry_report.py --target target

# `vp2p calibrate` on 51 frames from the network's start, timed by the command itself (its
# calibration.json's time_s; the target is 60 s on a 2-core machine), then the score's criterion
# benches. CALIBRATE_ROOT and CALIBRATE_ARGS pick the drive (default: the shared KITTI raw
# drive's first 51 frames; sequence 04: CALIBRATE_ROOT=EXTRA/kitti-odometry
# CALIBRATE_ARGS="--sequence 04"). Writes target/bench/calibrate/.
CALIBRATE_ROOT ?= $(SHARED)/kitti-raw/2011_09_26
CALIBRATE_ARGS ?= --frames 0..51

.PHONY: bench-calibrate
bench-calibrate: ort build
	rm -rf target/bench/calibrate && mkdir -p target/bench
	$(VP2P) calibrate --root $(CALIBRATE_ROOT) $(CALIBRATE_ARGS) --no-plots --out target/bench/calibrate
	@python3 -c "import json; d = json.load(open('target/bench/calibrate/calibration.json')); t = d['time_s']; \
	  print('calibrate: %d frames in %.1f s (' % (len(d['frames']), t['total']) + ', '.join('%s %.1f s' % (k, v) for k, v in t.items() if k != 'total') + ')')"
	$(CARGO) bench --bench calibrate

# The trainer (crates/vp2p-train-export): a virtual environment at .venv with the pinned
# requirements and the extension module built by maturin (release), then its pytest suite.
TRAIN_DIR := crates/vp2p-train-export
TRAIN_VENV_ABS := $(abspath $(TRAIN_VENV))

.PHONY: train-env train-deps test-python
train-deps:
	@test -x $(TRAIN_VENV)/bin/python || python3 -m venv $(TRAIN_VENV)
	@cmp -s $(TRAIN_DIR)/requirements.txt $(TRAIN_VENV)/.train-requirements || { \
	  $(TRAIN_VENV)/bin/pip install -q --no-cache-dir -r $(TRAIN_DIR)/requirements.txt && \
	  cp $(TRAIN_DIR)/requirements.txt $(TRAIN_VENV)/.train-requirements; }

train-env: train-deps
	cd $(TRAIN_DIR) && VIRTUAL_ENV=$(TRAIN_VENV_ABS) PATH=$(TRAIN_VENV_ABS)/bin:$$PATH maturin develop --release -q

test-python: train-env
	cd $(TRAIN_DIR) && $(TRAIN_VENV_ABS)/bin/python -m pytest -q tests
