#!/usr/bin/env bash
# Prepares `target/gpu/` for one training burst on a GPU host: any machine with PyTorch and
# CPython 3.11 or later, reached by copying (a rented or shared GPU box, a cluster job). It
# needs neither Rust nor network access nor the raw drives there:
#   target/gpu/python/vp2p_train   the trainer's package with its extension built for the stable
#                                  ABI (abi3, CPython 3.11 and later), stripped (about 6 MB);
#   target/gpu/pack                the real training frames, `vp2p-train pack` (about 34 MB);
#   target/gpu/config.json         the stage's config.
# Then it prints the size of what has to travel (the working tree and target/gpu; MAX_MB makes
# a larger total an error, for hosts that limit it) and the steps. The burst itself is
# scripts/gpu_train.sh; the trainer's README says how its snapshots are chosen afterwards.
#
#   scripts/gpu_prepare.sh CONFIG.json EXTRA
#
# EXTRA is the folder ../shared/data/extra/extract.sh laid the extra drives out in (drive 0009
# trains; sequence 04, the validation drive, stays here).
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 CONFIG.json EXTRA" >&2; exit 2; }
[ -f "$1" ] || { echo "$1: not found" >&2; exit 2; }
config=$(realpath "$1"); extra=$(realpath "$2"); dev=target/gpu
cd "$(dirname "$0")/.."
[ -d "$extra/kitti-raw/2011_09_26" ] || { echo "$extra/kitti-raw/2011_09_26: not found (run ../shared/data/extra/extract.sh)" >&2; exit 2; }
[ ! -e "$dev" ] || { echo "$dev exists: remove it first (rm -r $dev)" >&2; exit 2; }
git check-ignore -q "$dev/pack" || { echo "$dev is not ignored by git: it must not be committed" >&2; exit 2; }
py=.venv/bin/python
[ -x "$py" ] || { echo "$py: missing (make train-env)" >&2; exit 2; }

cargo build --release -q -p vp2p-train-export --features pyo3/abi3-py311
mkdir -p "$dev/python"
cp -r crates/vp2p-train-export/python/vp2p_train "$dev/python/"
rm -f "$dev"/python/vp2p_train/_native*.so "$dev"/python/vp2p_train/_native*.so.*
rm -rf "$dev"/python/vp2p_train/__pycache__
strip -o "$dev/python/vp2p_train/_native.abi3.so" target/release/lib_native.so
cp "$config" "$dev/config.json"
"$py" -m vp2p_train.cli pack --config "$config" \
  --data "drive_a=../shared/data/kitti-raw/2011_09_26,drive_0009=$extra/kitti-raw/2011_09_26" --out "$dev/pack" >/dev/null

# What travels: tracked files, untracked files git does not ignore, and target/gpu.
tree=$("$py" - <<'PY'
import os, subprocess
names = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], check=True, capture_output=True).stdout
print(sum(os.path.getsize(n) for n in names.decode().split("\0") if n and os.path.isfile(n)))
PY
)
carried=$(du -sb "$dev" | cut -f1)
total=$((tree + carried))
echo "travels: working tree $((tree / 1000000)) MB + $dev $((carried / 1000000)) MB = $((total / 1000000)) MB"
if [ -n "${MAX_MB:-}" ] && [ "$total" -ge $((MAX_MB * 1024 * 1024)) ]; then
  echo "more than MAX_MB=$MAX_MB MiB" >&2; exit 1
fi
cat <<MSG
on the GPU host:
  1. copy the working tree with $dev (for example: git ls-files plus $dev, through rsync or scp)
  2. in its root: OUT=RESULTS bash scripts/gpu_train.sh   (RESULTS: an empty folder)
  3. copy RESULTS back; the trainer's README says how its snapshots are chosen
MSG
