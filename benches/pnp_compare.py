"""The Python half of `make bench-pnp`: runs OpenCV and PoseLib on the correspondence sets that
`examples/pnp_bench.rs` wrote, on one thread, and compares them with vp2p's results from the
same run.

    python benches/pnp_compare.py [--dir target/bench/pnp] [--out target/bench]

Writes `pnp.json` (per scenario, per method: success_rate, median_rot_deg, median_trans_m,
median_ms, and more) and `pnp.md` (the table, with the done-criteria checked).

Success: rotation error < 1 deg and translation error < 0.1 m, errors of
T_err = T_pred^-1 T_gt (geodesic angle, norm of the translation); a problem without a pose
fails and has infinite errors (medians include them).
"""

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import poselib  # noqa: E402

cv2.setNumThreads(1)

SUCCESS_ROT_DEG = 1.0
SUCCESS_TRANS_M = 0.1


def pose_errors(est, gt):
    """Geodesic rotation error (deg) and translation error (m) of two 3x4 [R|t]."""
    if est is None:
        return float("inf"), float("inf")
    est = np.asarray(est, dtype=np.float64).reshape(3, 4)
    gt = np.asarray(gt, dtype=np.float64).reshape(3, 4)
    r = est[:, :3].T @ gt[:, :3]
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    rot = float(np.degrees(np.arccos(cos)))
    trans = float(np.linalg.norm(est[:, :3].T @ (gt[:, 3] - est[:, 3])))
    return rot, trans


def summarize(poses, ms, gts):
    errs = [pose_errors(p, g) for p, g in zip(poses, gts)]
    rot = np.array([e[0] for e in errs])
    trans = np.array([e[1] for e in errs])
    ok = (rot < SUCCESS_ROT_DEG) & (trans < SUCCESS_TRANS_M)
    return {
        "success_rate": float(ok.mean() * 100.0),
        "median_rot_deg": float(np.median(rot)),
        "median_trans_m": float(np.median(trans)),
        "median_ms": float(np.median(ms)),
        "mean_ms": float(np.mean(ms)),
        "found_rate": float(np.mean([p is not None for p in poses]) * 100.0),
        "n_problems": len(poses),
    }


def run_opencv(data, k, thr):
    poses, ms = [], []
    kmat = np.array([[k["fx"], 0, k["cx"]], [0, k["fy"], k["cy"]], [0, 0, 1]], dtype=np.float64)
    for prob in data:
        t0 = time.perf_counter()
        obj = np.ascontiguousarray(prob[:, 2:5])
        img = np.ascontiguousarray(prob[:, 0:2])
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj, img, kmat, None, iterationsCount=500, reprojectionError=thr,
            confidence=0.99, flags=cv2.SOLVEPNP_EPNP)
        ms.append((time.perf_counter() - t0) * 1e3)
        if ok and inliers is not None and np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec)):
            r, _ = cv2.Rodrigues(rvec)
            poses.append(np.hstack([r, tvec.reshape(3, 1)]).tolist())
        else:
            poses.append(None)
    return poses, ms


def run_poselib(data, k, thr, ransac_opt):
    poses, ms = [], []
    camera = {"model": "PINHOLE", "width": k["width"], "height": k["height"],
              "params": [k["fx"], k["fy"], k["cx"], k["cy"]]}
    for i, prob in enumerate(data):
        opt = dict(ransac_opt, max_reproj_error=thr, seed=i)
        t0 = time.perf_counter()
        pts2d = np.ascontiguousarray(prob[:, 0:2])
        pts3d = np.ascontiguousarray(prob[:, 2:5])
        pose, info = poselib.estimate_absolute_pose(pts2d, pts3d, camera, opt, {})
        ms.append((time.perf_counter() - t0) * 1e3)
        if info.get("num_inliers", 0) >= 6:
            m = pose.Rt
            poses.append(np.asarray(m).tolist())
        else:
            poses.append(None)
    return poses, ms


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default="target/bench/pnp")
    ap.add_argument("--out", default="target/bench")
    args = ap.parse_args()

    scenarios = json.load(open(os.path.join(args.dir, "scenarios.json")))
    ours = json.load(open(os.path.join(args.dir, "vp2p.json")))
    # PoseLib with vp2p's default stopping options (confidence 0.99, no minimum, multiplier 1,
    # at most 10,000 iterations), so both stop by the same rule.
    poselib_opt = {"success_prob": 0.99, "min_iterations": 0, "max_iterations": 10000, "dyn_num_trials_mult": 1.0}

    report = {"machine": {"cpu": cpu_name(), "cores": os.cpu_count(), "python": platform.python_version(),
                          "opencv": cv2.__version__, "poselib": poselib.__version__, "numpy": np.__version__,
                          "threads": 1},
              "poselib_ransac_options": poselib_opt,
              "opencv_options": {"flags": "SOLVEPNP_EPNP", "iterationsCount": 500, "confidence": 0.99},
              "scenarios": {}}
    for s in scenarios:
        name = s["name"]
        raw = np.fromfile(os.path.join(args.dir, s["file"]), dtype="<f8")
        data = raw.reshape(s["n_problems"], s["n_points"], 5)
        gts = s["gt_cam_from_world"]
        thr = s["threshold_px"]
        entry = {"threshold_px": thr, "n_points": s["n_points"], "outlier_ratio": s["outlier_ratio"],
                 "noise_px": s["noise_px"]}
        for method, res in ours[name].items():
            entry[method] = summarize(res["poses"], res["ms"], gts)
            entry[method]["median_iterations"] = float(np.median(res["iterations"]))
        poses, ms = run_opencv(data, s, thr)
        entry["opencv"] = summarize(poses, ms, gts)
        poses, ms = run_poselib(data, s, thr, poselib_opt)
        entry["poselib"] = summarize(poses, ms, gts)
        entry["criteria"] = criteria(entry)
        report["scenarios"][name] = entry
        print(f"{name}: " + ", ".join(
            f"{m} {entry[m]['success_rate']:.1f}% {entry[m]['median_ms']:.2f} ms"
            for m in ("vp2p", "vp2p_epnp", "opencv", "poselib")), flush=True)

    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "pnp.json"), "w") as f:
        json.dump(report, f, indent=1)
    with open(os.path.join(args.out, "pnp.md"), "w") as f:
        f.write(markdown(report))
    print(markdown(report))


def criteria(e):
    """The done-criteria of vp2p against the better of OpenCV and PoseLib."""
    ref = [e["opencv"], e["poselib"]]
    ours = e["vp2p"]
    best_success = max(r["success_rate"] for r in ref)
    best_rot = min(r["median_rot_deg"] for r in ref)
    best_trans = min(r["median_trans_m"] for r in ref)
    return {
        "success": ours["success_rate"] >= best_success - 0.5,
        "rot": ours["median_rot_deg"] <= 1.05 * best_rot,
        "trans": ours["median_trans_m"] <= 1.05 * best_trans,
        "time_vs_opencv": ours["median_ms"] / e["opencv"]["median_ms"],
        "time_vs_poselib": ours["median_ms"] / e["poselib"]["median_ms"],
        "time": ours["median_ms"] <= 0.5 * e["opencv"]["median_ms"] and ours["median_ms"] <= e["poselib"]["median_ms"],
    }


def cpu_name():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def markdown(report):
    m = report["machine"]
    lines = [
        "# PnP side by side",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, one thread per problem for every method; "
        f"OpenCV {m['opencv']}, PoseLib {m['poselib']}, NumPy {m['numpy']}, Python {m['python']}.",
        "",
        "Success: rotation error < 1 deg and translation error < 0.1 m. Medians over all problems "
        "(a missing pose counts as an infinite error). `vp2p`: P3P LO-RANSAC + Cauchy refinement "
        "(default); `vp2p_epnp`: the published EPnP preset; `opencv`: solvePnPRansac SOLVEPNP_EPNP, "
        "500 iterations, confidence 0.99; `poselib`: estimate_absolute_pose with "
        f"{json.dumps(report['poselib_ransac_options'])}. Same threshold for all.",
        "",
        "| scenario | method | success % | median rot (deg) | median trans (m) | median ms |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for name, e in report["scenarios"].items():
        for method in ("vp2p", "vp2p_epnp", "opencv", "poselib"):
            r = e[method]
            lines.append(f"| {name} (thr {e['threshold_px']} px) | {method} | {r['success_rate']:.1f} | "
                         f"{r['median_rot_deg']:.4f} | {r['median_trans_m']:.4f} | {r['median_ms']:.3f} |")
    lines += ["", "| scenario | success >= best - 0.5 | rot <= 1.05 best | trans <= 1.05 best | "
              "time / OpenCV | time / PoseLib | time met |", "|---|---|---|---|---:|---:|---|"]
    for name, e in report["scenarios"].items():
        c = e["criteria"]
        yn = lambda b: "yes" if b else "no"  # noqa: E731
        lines.append(f"| {name} | {yn(c['success'])} | {yn(c['rot'])} | {yn(c['trans'])} | "
                     f"{c['time_vs_opencv']:.3f} | {c['time_vs_poselib']:.3f} | {yn(c['time'])} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
