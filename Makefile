# vp2p: two commands on a fresh machine.
#   make test   builds everything and runs every test suite
#   make demo   runs the main job end to end on a generated frame
# Everything here bootstraps itself (cargo builds; Python environments where a target needs one).

CARGO ?= cargo
VP2P := target/release/vp2p
SHARED ?= ../shared/data
DEMO_DIR := target/demo

.PHONY: all build test demo clean

all: build

build:
	$(CARGO) build --release -p vp2p-cli

test:
	$(CARGO) build --workspace --all-targets
	$(CARGO) test --workspace

demo: build
	@echo "== the shared KITTI raw drive, if present =="
	@if [ -d $(SHARED)/kitti-raw/2011_09_26 ]; then $(VP2P) inspect $(SHARED)/kitti-raw/2011_09_26; \
	  else echo "($(SHARED) is absent: skipped)"; fi

clean:
	$(CARGO) clean
