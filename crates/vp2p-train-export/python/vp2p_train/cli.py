"""``vp2p-train``: fit, export, retune, validate, diagnose, bench, pack, unpack, config.

    vp2p-train config --preset tiny --seed 1 > tiny.json
    vp2p-train fit --config tiny.json --data synthetic --out runs/tiny
    vp2p-train fit --config tiny.json --data synthetic --out runs/tiny --resume
    vp2p-train export runs/tiny --out model.onnx
    vp2p-train retune model.onnx --out retuned.onnx --score-threshold 0.8 --refit-ground synthetic
    vp2p-train validate runs/tiny runs/tiny/checkpoint.pt runs/tiny/best.pt
    vp2p-train diagnose --model model.onnx --data synthetic,drive=DIR --pairs 24
    vp2p-train bench --preset tiny small paper
    vp2p-train pack --config run.json --data drive=DIR --out pack
    vp2p-train unpack pack --out frames
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="vp2p-train", description="Train and export the vp2p registration network.")
    sub = p.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fit", help="train a config into a run folder")
    f.add_argument("--config", required=True, help="JSON config (needs 'seed'; 'preset' picks the base: tiny, small, paper)")
    f.add_argument("--data", default="synthetic",
                   help="dataset folder of any layout vp2p reads, 'synthetic' (default), NAME=FOLDER, or several joined by commas "
                        "(drawn by data.source_weights, equally by default)")
    f.add_argument("--val-data", default=None,
                   help="validation sources of their own (a held-out drive; same syntax as --data); every frame of --data then trains")
    f.add_argument("--max-minutes", type=float, default=None, help="stop after the epoch that passes this time (resume later)")
    f.add_argument("--out", required=True, help="run folder")
    f.add_argument("--resume", action="store_true", help="go on from the run folder's checkpoint")
    f.add_argument("--init", default=None,
                   help="start from the weights of another run's checkpoint or of an exported .onnx model "
                        "(same architecture; new optimiser and schedule)")
    f.add_argument("--max-steps", type=int, default=None, help="at most this many optimiser steps an epoch (a smoke test of a config)")
    f.add_argument("--no-progress", action="store_true")
    e = sub.add_parser("export", help="export a run to ONNX (with checker and parity check)")
    e.add_argument("run", help="run folder")
    e.add_argument("--out", required=True, help="ONNX file to write")
    e.add_argument("--checkpoint", default="checkpoint.pt", help="checkpoint in the run folder (checkpoint.pt or best.pt)")
    e.add_argument("--data", default=None, help="data for the trace and parity pairs (default: the run's)")
    r = sub.add_parser("retune",
                       help="copy an ONNX model with other inference settings in its metadata (the graph unchanged)")
    r.add_argument("model", help="ONNX model file")
    r.add_argument("--out", required=True, help="ONNX file to write (may be the same file)")
    r.add_argument("--score-threshold", type=float, default=None, help="overlap score a pixel or point must exceed to be matched")
    r.add_argument("--max-pixels", type=int, default=None, help="most pixels kept")
    r.add_argument("--max-points", type=int, default=None, help="most points kept")
    r.add_argument("--ransac-threshold-px", type=float, default=None, help="PnP-RANSAC inlier threshold on the feature grid")
    r.add_argument("--matcher", choices=["arg_max", "dual_softmax"], default=None,
                   help="matcher: the published arg-max or the dual softmax")
    r.add_argument("--temperature", type=float, default=None, help="dual-softmax temperature")
    r.add_argument("--selection", choices=["top_score", "first_in_order"], default=None, help="which pixels and points the caps keep")
    r.add_argument("--min-kept", type=int, default=None,
                   help="at least this many of the highest scores when fewer pass the threshold")
    r.add_argument("--solver", choices=["upright", "p3p", "epnp"], default=None, help="minimal solver of PnP-RANSAC")
    r.add_argument("--ransac-iterations", type=int, default=None, help="most RANSAC iterations")
    for flag, what in (("local-optimization", "local optimisation in RANSAC"), ("refine", "the refinement after RANSAC"),
                       ("level-ground", "the ground levelling of registered clouds")):
        r.add_argument(f"--{flag}", choices=["true", "false"], default=None, help=what)
    r.add_argument("--ground-band-m", type=float, default=None, help="half-width of the ground fit's band, metres")
    r.add_argument("--focal-px", type=float, default=None,
                   help="the training camera's focal length after the resize, pixels (0: off): images of cameras "
                        "of other focal lengths are scaled to it")
    r.add_argument("--refit-ground", metavar="DATA", default=None,
                   help="fit the training ground plane anew on the recorded config's frames of DATA "
                        "(synthetic or the training dataset folder)")
    b = sub.add_parser("bench", help="seconds per training step and parameter counts of presets")
    b.add_argument("--preset", nargs="+", default=["tiny", "small", "paper"])
    b.add_argument("--steps", type=int, default=3)
    b.add_argument("--threads", type=int, default=0)
    b.add_argument("--autocast", nargs="+", choices=["off", "bf16"], default=["off"],
                   help="run the bench under each of these (optim.autocast), one after another in this run")
    b.add_argument("--breakdown", action="store_true",
                   help="also the CPU seconds of each branch's forward and backward, the losses and AdamW")
    v = sub.add_parser("validate", help="score checkpoints of a run on the run's own validation pairs (one JSON line each)")
    v.add_argument("run", help="run folder")
    v.add_argument("checkpoints", nargs="+",
                   help="checkpoint files (the run's checkpoint.pt, best.pt, kept epochs or snapshots) "
                        "or exported .onnx models of the run's config")
    v.add_argument("--val-data", default=None, help="validation sources instead of the run's val_data.txt (syntax of fit --data)")
    v.add_argument("--val-pairs", type=int, default=None, help="validation pairs instead of the run's optim.val_pairs")
    d = sub.add_parser("diagnose", help="overlap AUCs and descriptor matching of a model on each source (one JSON line each)")
    d.add_argument("--model", required=True, help="an exported .onnx model or a run's checkpoint")
    d.add_argument("--config", default=None, help="the config of a checkpoint (default: the .onnx model's own)")
    d.add_argument("--data", required=True, help="sources as for fit --data (every frame of each is drawn from)")
    d.add_argument("--pairs", type=int, default=24, help="pairs per source")
    d.add_argument("--seed", type=int, default=0, help="seed of the pairs")
    k = sub.add_parser("pack", help="real frames in a few tens of megabytes (scans voxelised, images JPEG) for another machine")
    k.add_argument("--config", required=True, help="the training config (its data.cameras)")
    k.add_argument("--data", required=True, help="dataset sources as for fit --data ('synthetic' is left out)")
    k.add_argument("--out", required=True, help="new folder to write")
    k.add_argument("--voxel-m", type=float, default=0.1, help="voxel of the scans' downsampling (the pair protocol's, 0.1 m)")
    k.add_argument("--jpeg-quality", type=int, default=80, help="JPEG quality of the images")
    u = sub.add_parser("unpack", help="a pack as KITTI odometry folders; prints their --data string")
    u.add_argument("pack", help="folder written by vp2p-train pack")
    u.add_argument("--out", required=True, help="new folder to write")
    c = sub.add_parser("config", help="print a preset's resolved config as JSON")
    c.add_argument("--preset", default="tiny")
    c.add_argument("--seed", type=int, required=True)
    a = p.parse_args(argv)
    try:
        return _run(a)
    except (ValueError, FileNotFoundError, FileExistsError, RuntimeError) as err:
        print(f"vp2p-train: {err}", file=sys.stderr)
        return 2


def _run(a) -> int:
    from .config import load_config, make_config, to_dict

    if a.cmd == "config":
        print(json.dumps(to_dict(make_config({"seed": a.seed, "preset": a.preset})), indent=2))
        return 0
    if a.cmd == "fit":
        from .fit import fit

        cfg = load_config(a.config)
        data = None if a.data == "synthetic" else a.data
        if a.max_steps is not None and a.max_steps < 1:
            raise ValueError("--max-steps: at least 1")
        fit(cfg, data, Path(a.out), resume=a.resume, progress=not a.no_progress, max_minutes=a.max_minutes, max_steps=a.max_steps,
            init=Path(a.init) if a.init else None, val_data=a.val_data)
        return 0
    if a.cmd == "validate":
        from .run_log import json_line
        from .validation import revalidate

        for row in revalidate(Path(a.run), [Path(c) for c in a.checkpoints], a.val_data, a.val_pairs):
            print(json_line(row), flush=True)
        return 0
    if a.cmd == "diagnose":
        from .diagnose import diagnose
        from .onnx_weights import model_config
        from .run_log import json_line

        cfg = load_config(a.config) if a.config else model_config(Path(a.model))
        cfg = make_config({**to_dict(cfg), "seed": a.seed})
        for row in diagnose(cfg, Path(a.model), a.data, a.pairs):
            print(json_line(row), flush=True)
        return 0
    if a.cmd == "export":
        from .export import export_run

        rep = export_run(Path(a.run), Path(a.out), a.checkpoint, a.data)
        parity = rep.get("parity", {}).get("max_abs_diff")
        print(json.dumps({"path": rep["path"], "inputs": len(rep["inputs"]), "parity": parity}, indent=2))
        return 0
    if a.cmd == "retune":
        from .export import retune

        from .export import EVAL_KEYS

        given = {k: getattr(a, k) for k in EVAL_KEYS}
        given.update({k: given[k] == "true" for k in ("local_optimization", "refine", "level_ground") if given[k] is not None})
        changes = retune(Path(a.model), Path(a.out), refit_ground=a.refit_ground, focal_px=a.focal_px, **given)
        print(json.dumps({"path": a.out, "changed": changes}, indent=2))
        return 0
    if a.cmd == "pack":
        from .pack import pack

        def progress(name, done, total):
            if done == total or done % 10 == 0:
                print(f"{name}: {done}/{total} frames", file=sys.stderr, flush=True)

        manifest = pack(load_config(a.config), a.data, Path(a.out), a.voxel_m, a.jpeg_quality, progress)
        size = sum(p.stat().st_size for p in Path(a.out).rglob("*") if p.is_file())
        print(json.dumps({**manifest, "bytes": size}, indent=2))
        return 0
    if a.cmd == "unpack":
        from .pack import unpack

        print(unpack(Path(a.pack), Path(a.out)))
        return 0
    if a.cmd == "bench":
        import torch

        from .fit import bf16_hardware
        from .step_bench import step_time

        if a.threads:
            torch.set_num_threads(a.threads)

        if "bf16" in a.autocast and not bf16_hardware():
            print("note: this CPU has no bfloat16 arithmetic (AMX, AVX-512 BF16): autocast bf16 is emulated here", file=sys.stderr)
        for preset in a.preset:
            for mode in a.autocast:
                print(json.dumps(step_time(preset, a.steps, overrides={"optim": {"autocast": mode}}, breakdown=a.breakdown)), flush=True)
        return 0
    return 2


if __name__ == "__main__":
    sys.exit(main())
