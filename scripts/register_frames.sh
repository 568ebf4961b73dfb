#!/usr/bin/env bash
# Registers every frame of a KITTI odometry sequence through `vp2p register` (cloud in the LiDAR
# frame, nominal axes, ground levelling: what a user runs), both colour cameras, and prints
# one line per frame and camera, then Acc (RTE < 2 m and RRE < 5 deg) and the medians.
#
#   scripts/register_frames.sh ROOT SEQUENCE MODEL.onnx OUT [VP2P]
#
# ROOT holds sequences/SEQUENCE/{calib.txt,image_2,image_3,velodyne}; OUT is a new folder for
# the JSON results (one per frame and camera); VP2P defaults to target/release/vp2p.
set -euo pipefail
[ $# -ge 4 ] || { echo "usage: $0 ROOT SEQUENCE MODEL.onnx OUT [VP2P]" >&2; exit 2; }
root=$1; seq=$2; model=$3; out=$4; vp2p=${5:-target/release/vp2p}
d=$root/sequences/$seq
[ -f "$d/calib.txt" ] || { echo "$d/calib.txt: not found" >&2; exit 2; }
[ ! -e "$out" ] || { echo "$out: exists (choose a new folder)" >&2; exit 2; }
mkdir -p "$out"
for bin in "$d"/velodyne/*.bin; do
  f=$(basename "$bin" .bin)
  for cam in 2 3; do
    img=$d/image_$cam/$f.png
    [ -f "$img" ] || continue
    rc=0
    "$vp2p" register --image "$img" --cloud "$bin" --calib "$d/calib.txt" --camera "$cam" --model "$model" \
      --json "$out/$f-$cam.json" >/dev/null 2>"$out/$f-$cam.err" || rc=$?
    echo "$f $cam rc=$rc"
  done
done | tee "$out/runs.txt"
python3 - "$out" <<'PY'
import json, pathlib, statistics, sys
out = pathlib.Path(sys.argv[1])
rows = []
for p in sorted(out.glob("*.json")):
    j = json.loads(p.read_text())
    e = j.get("error") or {}
    rows.append((p.stem, e.get("rte_m"), e.get("rre_deg")))
runs = [l.split() for l in (out / "runs.txt").read_text().splitlines()]
n = len(runs)
ok = [r for r in rows if r[1] is not None and r[1] < 2.0 and r[2] < 5.0]
rte = [r[1] for r in rows if r[1] is not None]
rre = [r[2] for r in rows if r[2] is not None]
print(f"{n} frame-camera registrations, {len(rows)} with a pose: Acc {100.0 * len(ok) / max(1, n):.1f} % "
      f"(RTE < 2 m, RRE < 5 deg; no pose counts as a failure), median RTE {statistics.median(rte) if rte else float('nan'):.2f} m, "
      f"median RRE {statistics.median(rre) if rre else float('nan'):.2f} deg")
PY
