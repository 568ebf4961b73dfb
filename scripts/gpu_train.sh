#!/usr/bin/env bash
# One training burst on a GPU host, run there in the repository root with `target/gpu/` copied
# beside the working tree (scripts/gpu_prepare.sh made it); by hand or as a cluster job's
# command. It unpacks the real frames, trains target/gpu/config.json from the shipped model's
# weights for MINUTES (7 by default) on them and synthetic scenes made there, validating on
# synthetic frames only (the validation drive stays behind), and puts into $OUT what is to be
# copied back: the log, the config and up to SNAPSHOTS (4) of the float16 snapshots, spread over
# the run. LIMIT_S (MINUTES x 60 + 120 s, at least 540 s, by default) stops fit should an
# epoch run long, for a job with a wall-clock limit; what it saved stays. A smoke test of the
# whole burst on a machine without a GPU, with the trainer's environment: ALLOW_CPU=1
# MINUTES=0.1 STEPS=1 PYTHON=.venv/bin/python OUT=$(mktemp -d) scripts/gpu_train.sh
set -euo pipefail
out=${OUT:?set OUT to the folder to copy back}
dev=target/gpu
minutes=${MINUTES:-7}
limit_s=${LIMIT_S:-$(awk -v m="$minutes" 'BEGIN { s = m * 60 + 120; printf "%d", s < 540 ? 540 : s }')}
snapshots=${SNAPSHOTS:-4}
py=${PYTHON:-python3}
export PYTHONPATH=$PWD/$dev/python PYTHONUNBUFFERED=1
"$py" - "${ALLOW_CPU:-0}" <<'PY'
import sys, torch
print("python", sys.version.split()[0], "torch", torch.__version__, "cuda", torch.cuda.is_available(),
      torch.cuda.get_device_name(0) if torch.cuda.is_available() else "")
sys.exit(0 if torch.cuda.is_available() or sys.argv[1] == "1" else 1)
PY
work=$(mktemp -d /tmp/vp2p-gpu.XXXXXX)
trap 'rm -rf "$work"' EXIT
data=$("$py" -m vp2p_train.cli unpack "$dev/pack" --out "$work/frames")
set +e
# Should an epoch run long, fit is stopped at LIMIT_S (what it saved stays).
timeout --signal=INT --kill-after=20 "$limit_s" \
  "$py" -m vp2p_train.cli fit --config "$dev/config.json" --data "synthetic,$data" --val-data synthetic \
  --init models/vp2p-small.onnx --out "$work/run" --max-minutes "$minutes" ${STEPS:+--max-steps "$STEPS"} --no-progress \
  > "$out/fit.log" 2>&1
rc=$?
set -e
cp "$work/run/config.json" "$work/run/log.csv" "$out/" 2>/dev/null || true
echo "synthetic,$data" | sed "s#$work/frames#REMOTE#g" > "$out/data.txt"
"$py" - "$work/run" "$out" "$snapshots" <<'PY'
import shutil, sys
from pathlib import Path
run, out, n = Path(sys.argv[1]), Path(sys.argv[2]), max(1, int(sys.argv[3]))
snaps = sorted(run.glob("epoch_*.pt"))
# n spread over the run (the first and the last among them), beside fit.log, config.json,
# log.csv and data.txt.
keep = sorted({snaps[round(i * (len(snaps) - 1) / max(1, n - 1))] for i in range(n)}) if len(snaps) > n else snaps
for p in keep:
    shutil.copy(p, out / p.name)
print("snapshots", len(snaps), "kept in OUT", [p.name for p in keep])
PY
tail -n 3 "$out/fit.log"
exit $rc
