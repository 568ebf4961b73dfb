"""Collects the geometry benchmark into target/bench/geometry.json.

Reads criterion's medians for geometry/{pair,plan,match,match_gemm,match_full,gemm}, the
interleaved medians of plan / match / match_gemm / gemm the bench also writes (the ratios come from those), and times NumPy's
`a @ b.T` followed by `argmax(1)` on the very matrices the Rust bench wrote (same run, same
machine), and counts the rows where the Rust arg-max and NumPy's pick the same point.
Usage: python benches/geometry_report.py --target target
"""
import argparse
import json
import os
import platform
import statistics
import time

import numpy as np


def criterion_median_ms(target, name):
    path = os.path.join(target, "criterion", "geometry", name, "new", "estimates.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)["median"]["point_estimate"] / 1e6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--target", default="target")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    d = os.path.join(args.target, "bench", "geometry")
    a = np.fromfile(os.path.join(d, "pixels_2800x64.f32"), dtype="<f4").reshape(2800, 64)
    b = np.fromfile(os.path.join(d, "points_8500x64.f32"), dtype="<f4").reshape(8500, 64)
    bt = np.ascontiguousarray(b.T)
    times = []
    for _ in range(args.repeats + 2):
        t0 = time.perf_counter()
        best = (a @ bt).argmax(1)
        times.append((time.perf_counter() - t0) * 1e3)
    numpy_ms = statistics.median(times[2:])
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} logical CPUs",
        "numpy": np.__version__,
        "pair_ms": criterion_median_ms(args.target, "pair"),
        "plan_ms": criterion_median_ms(args.target, "plan"),
        "match_ms": criterion_median_ms(args.target, "match"),
        "match_gemm_ms": criterion_median_ms(args.target, "match_gemm"),
        "match_full_ms": criterion_median_ms(args.target, "match_full"),
        "gemm_ms": criterion_median_ms(args.target, "gemm"),
        "numpy_ms": numpy_ms,
    }
    inter_path = os.path.join(d, "interleaved.json")
    if os.path.exists(inter_path):
        with open(inter_path) as f:
            inter = json.load(f)
        res["interleaved"] = inter
        res["match_over_gemm"] = inter["match_ms"] / inter["gemm_ms"]
        res["match_over_numpy"] = inter["match_ms"] / numpy_ms
        if "match_gemm_ms" in inter:
            res["match_gemm_over_gemm"] = inter["match_gemm_ms"] / inter["gemm_ms"]
            res["match_gemm_over_numpy"] = inter["match_gemm_ms"] / numpy_ms
    rust_path = os.path.join(d, "argmax_2800.u32")
    if os.path.exists(rust_path):
        rust = np.fromfile(rust_path, dtype="<u4")
        res["rows_agreeing_with_numpy"] = f"{int((rust == best).sum())} of {len(best)}"
    out = os.path.join(args.target, "bench", "geometry.json")
    with open(out, "w") as f:
        json.dump(res, f, indent=2)
    print(json.dumps(res, indent=2))
    print(f"wrote {out}; checksum of numpy arg-max: {int(best.sum())}")


if __name__ == "__main__":
    main()
