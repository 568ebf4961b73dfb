#!/usr/bin/env bash
# Runs every fuzz target for SECONDS seconds each, one after another, at the lowest priority:
# cargo-fuzz (installed from crates.io when missing) drives libFuzzer; seeds are generated
# (examples/seeds.rs); corpora grow in target/fuzz/corpus/<target>, crashes land in
# target/fuzz/artifacts/<target>/. Prints executions and corpus sizes; exits 1 on a crash.
#   fuzz/run.sh SECONDS [TARGET...]      (make fuzz FUZZ_SECONDS=N)
set -u
cd "$(dirname "$0")/.."
seconds=${1:-60}
shift || true
out=target/fuzz
cargo_fuzz_version=0.13.2
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  targets=(cloud_bin cloud_pcd cloud_ply calib_text calib_kitti_raw calib_nuscenes image dataset contract resume plan_cost bag cdr)
fi
if [ "$(cargo fuzz --version 2>/dev/null)" != "cargo-fuzz $cargo_fuzz_version" ]; then
  cargo install --locked "cargo-fuzz@$cargo_fuzz_version" || exit 2
fi
# No sanitizer (safe Rust; the stable toolchain takes it), release with debug assertions and
# overflow checks.
fuzz_flags=(-s none -O -a --target-dir "$out")
# The seed generator, uninstrumented, in the workspace's release target directory (whose
# dependencies it shares).
nice -n 19 cargo run -q --release --manifest-path fuzz/Cargo.toml --no-default-features --target-dir target --example seeds -- "$out/seeds" || exit 2
nice -n 19 cargo fuzz build "${fuzz_flags[@]}" || exit 2
mkdir -p "$out/stats"
status=0
for t in "${targets[@]}"; do
  mkdir -p "$out/corpus/$t" "$out/artifacts/$t"
  log="$out/stats/$t.log"
  nice -n 19 cargo fuzz run "${fuzz_flags[@]}" "$t" "$out/corpus/$t" "$out/seeds/$t" -- \
    -max_total_time="$seconds" -rss_limit_mb=2048 -max_len=65536 -timeout=10 -print_final_stats=1 \
    -artifact_prefix="$out/artifacts/$t/" >"$log" 2>&1
  rc=$?
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$')
  corpus=$(find "$out/corpus/$t" -type f | wc -l)
  crashes=$(find "$out/artifacts/$t" -type f | wc -l)
  printf '%-16s %4ss  executions %10s  corpus %5s files  artifacts %s  (exit %s, log %s)\n' "$t" "$seconds" "${execs:-?}" "$corpus" "$crashes" "$rc" "$log"
  if [ $rc -ne 0 ]; then
    status=1
    grep -E -m3 'panicked|ERROR: libFuzzer|SUMMARY' "$log"
  fi
done
exit $status
