"""ONNX export of a trained run: one graph, image + point features + GeometryPlan in,
descriptors and overlap scores out.

- inputs: ``image`` float32 [1 x 3 x H x W] (RGB in [0, 1]), ``point_features`` float32
  [N x 7] (x, y, z, intensity, normal; xyz in the frame the plan was built in), then every
  GeometryPlan array by its name, in ``GeometryPlan::arrays()`` order (i64 indices, f32
  weights), with dynamic point, voxel, pair and centre counts;
- outputs: ``pixel_descriptors`` [T x D], ``pixel_scores`` [T] (T = H/4 * W/4 cells,
  row-major), ``point_descriptors`` [N x D], ``point_scores`` [N]; descriptors L2-normalised;
- metadata (``metadata_props``, all strings): ``vp2p.plan_version``, the descriptor size, the
  pair and plan options (JSON: every size the runtime needs follows from them), the inference
  settings validation used (``vp2p.inference``, JSON: matcher, PnP, ground levelling), the
  full config (JSON), the git revision, and ``vp2p.ground_plane``
  (``nx,ny,nz,d``: the median ground plane of the training frames seen from the camera, which
  the registration levels users' clouds onto);
- checks: ``onnx.checker`` on the file, and a parity run of ONNX Runtime against PyTorch on a
  pair other than the one traced (other point, voxel and pair counts).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import bridge
from .config import Config, inference_settings, make_config, to_dict
from .data import SYNTHETIC, FrameSource, parse_named_sources, to_tensors
from .model import Vp2pNet, load_weights

OPSET = 17
OUTPUTS = ["pixel_descriptors", "pixel_scores", "point_descriptors", "point_scores"]


class ExportGraph(nn.Module):
    """Positional wrapper: forward(image, point_features, *plan arrays in name order)."""

    def __init__(self, net: Vp2pNet, names: list[str]):
        super().__init__()
        self.net, self.names = net, names

    def forward(self, image, point_features, *arrays):
        plan = dict(zip(self.names, arrays))
        out = self.net(image, point_features, plan)
        # Every plan input is part of the graph, also those this configuration does not read
        # (so the model's signature is the plan's, whatever the ablation): a zero-cost term.
        touch = sum((a.reshape(-1)[:1].sum() * 0).to(out["point_scores"].dtype) for a in arrays)
        return (out["pixel_descriptors"], out["pixel_scores"], out["point_descriptors"], out["point_scores"] + touch)


def dynamic_axes(names: list[str]) -> dict[str, dict[int, str]]:
    """Symbolic dimensions of every input and output."""
    axes: dict[str, dict[int, str]] = {"point_features": {0: "num_points"}}
    for n in names:
        if n.startswith("v") and "_" in n and n[1].isdigit():
            lvl, what = n[1 : n.index("_")], n[n.index("_") + 1 :]
            if what in ("point_index", "point_order"):
                axes[n] = {0: "num_points"}
            elif what == "segment_offsets":
                axes[n] = {0: f"v{lvl}_voxels_plus_one"}
            elif what == "neighbors":
                axes[n] = {0: f"v{lvl}_voxels"}
            elif what in ("kmap_in", "kmap_out"):
                axes[n] = {0: f"v{lvl}_pairs"}
            elif what in ("trilinear_index", "trilinear_weight"):
                axes[n] = {0: "num_points"}
        elif n.startswith("down"):
            lvl, what = int(n[4 : n.index("_")]), n[n.index("_") + 1 :]
            axes[n] = {0: f"v{lvl + 1}_voxels"} if what == "children" else {0: f"v{lvl}_voxels"}
        elif n in ("sa1_centers", "sa1_groups", "attn1_knn", "fp2_index", "fp2_weight"):
            axes[n] = {0: "sa1_centers"}
        elif n in ("sa2_centers", "sa2_groups", "attn2_knn"):
            axes[n] = {0: "sa2_centers"}
        elif n in ("fp1_index", "fp1_weight"):
            axes[n] = {0: "num_points"}
    axes["pixel_descriptors"] = {}
    axes["pixel_scores"] = {}
    axes["point_descriptors"] = {0: "num_points"}
    axes["point_scores"] = {0: "num_points"}
    return axes


def git_revision() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True, cwd=Path(__file__).parent)
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def sample_inputs(cfg: Config, data: str | None, which: int) -> dict:
    """A pair for tracing (``which`` 0) or for the parity check (1): eval mode."""
    src = FrameSource(cfg, data)
    train, val = src.split()
    keys = val or train
    key = keys[min(which, len(keys) - 1)]
    pair = bridge.make_pair(src.frame(key), cfg.seed + 7919 * which, "eval", cfg.data.pair, cfg.data.plan)
    return to_tensors(pair)


def training_ground_plane(cfg: Config, data: str | None, frames: int = 16) -> list[float] | None:
    """Where the training pairs' camera sees the ground: the median over the first ``frames``
    training frames of the plane fitted in each cloud seen from the camera (``Frame.ground_plane``),
    the normal renormalised; None when no frame has a ground."""
    src = FrameSource(cfg, data)
    train, _ = src.split()
    planes = [p for p in (src.frame(k).ground_plane() for k in train[:frames]) if p is not None]
    if not planes:
        return None
    m = np.median(np.asarray(planes, dtype=np.float64), axis=0)
    n = m[:3] / np.linalg.norm(m[:3])
    return [float(n[0]), float(n[1]), float(n[2]), float(m[3])]


def ground_plane_text(plane: list[float]) -> str:
    """``vp2p.ground_plane``'s value: ``nx,ny,nz,d`` with six decimals."""
    return ",".join(f"{v:.6f}" for v in plane)


def inputs_of(t: dict, names: list[str]) -> tuple:
    return (t["image"], t["point_features"], *[t["plan"][n] for n in names])


def metadata(cfg: Config, names: list[str], ground: list[float] | None = None) -> dict[str, str]:
    d = bridge.default_options()
    pair = {**d["pair"], **cfg.data.pair}
    plan = bridge.resolve_plan_options(cfg.data.plan)
    extra = {"vp2p.ground_plane": ground_plane_text(ground)} if ground is not None else {}
    return extra | {
        "vp2p.plan_version": str(bridge.PLAN_VERSION),
        "vp2p.point_features": "x,y,z,intensity,nx,ny,nz",
        "vp2p.image_format": "float32 [1 x 3 x H x W] RGB in [0, 1]",
        "vp2p.descriptor_dim": str(cfg.model.head.descriptor_dim),
        "vp2p.pair_options": json.dumps(pair, sort_keys=True),
        "vp2p.plan_options": json.dumps(plan, sort_keys=True),
        "vp2p.inference": json.dumps(inference_settings(cfg.eval), sort_keys=True),
        "vp2p.config": json.dumps(to_dict(cfg), sort_keys=True),
        "vp2p.git_revision": git_revision(),
    }


def trace_graph(net: Vp2pNet, names: list[str], trace: dict, out: Path) -> None:
    """The bare graph of ``net`` traced on the pair ``trace`` into ``out`` (no metadata, no
    checks): the one ``torch.onnx.export`` call of the exporter, which ``onnx_weights`` replays
    to read a model's weights back."""
    graph = ExportGraph(net.eval(), names).eval()
    with torch.no_grad():
        torch.onnx.export(
            graph,
            inputs_of(trace, names),
            str(out),
            input_names=["image", "point_features", *names],
            output_names=OUTPUTS,
            dynamic_axes=dynamic_axes(names),
            opset_version=OPSET,
            do_constant_folding=True,
            dynamo=False,
        )


def export_model(net: Vp2pNet, cfg: Config, out: Path, data: str | None = None, check_parity: bool = True, tol: float = 1e-4) -> dict:
    """Exports ``net`` to ``out``; returns a report (names, parity figures)."""
    import onnx

    net = net.eval().cpu()
    names = bridge.plan_array_names(cfg.data.plan)
    input_names = ["image", "point_features", *names]
    out.parent.mkdir(parents=True, exist_ok=True)
    trace_graph(net, names, sample_inputs(cfg, data, 0), out)
    model = onnx.load(str(out))
    ground = training_ground_plane(cfg, data)
    for k, v in metadata(cfg, names, ground).items():
        e = model.metadata_props.add()
        e.key, e.value = k, v
    model.producer_name = "vp2p-train"
    onnx.save(model, str(out))
    onnx.checker.check_model(str(out), full_check=True)
    got_inputs = [i.name for i in onnx.load(str(out)).graph.input]
    report = {"path": str(out), "opset": OPSET, "inputs": got_inputs, "outputs": OUTPUTS, "plan_names": names, "ground_plane": ground}
    if got_inputs != input_names:
        raise RuntimeError(f"exported inputs {got_inputs} differ from the expected {input_names}")
    if check_parity:
        report["parity"] = parity(net, out, cfg, data, names, tol)
    return report


def parity(net: Vp2pNet, path: Path, cfg: Config, data: str | None, names: list[str], tol: float) -> dict:
    """Max |ONNX Runtime - PyTorch| per output on the pair not traced; raises above ``tol``."""
    import onnxruntime as ort

    t = sample_inputs(cfg, data, 1)
    with torch.no_grad():
        ref = ExportGraph(net, names).eval()(*inputs_of(t, names))
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feed = {"image": t["image"].numpy(), "point_features": t["point_features"].numpy()}
    feed.update({n: t["plan"][n].numpy() for n in names})
    got = sess.run(OUTPUTS, feed)
    diffs = {n: float(np.max(np.abs(g - r.numpy()))) if g.size else 0.0 for n, g, r in zip(OUTPUTS, got, ref)}
    shapes = {n: list(g.shape) for n, g in zip(OUTPUTS, got)}
    rep = {"max_abs_diff": diffs, "shapes": shapes, "num_points": int(t["point_features"].shape[0]),
           "v0_voxels": int(t["plan"]["v0_segment_offsets"].shape[0] - 1), "tolerance": tol}
    if max(diffs.values()) > tol:
        raise RuntimeError(f"ONNX Runtime and PyTorch differ: {diffs} (tolerance {tol})")
    return rep


def export_run(run: Path, out: Path, checkpoint: str = "checkpoint.pt", data: str | None = None) -> dict:
    """Exports a run folder's checkpoint."""
    ck = torch.load(run / checkpoint, map_location="cpu", weights_only=False)
    cfg = make_config(_config_overrides(ck["config"]))
    net = Vp2pNet(cfg.model, bridge.resolve_plan_options(cfg.data.plan))
    load_weights(net, ck["model"])
    if data is None:
        d = (run / "data.txt").read_text().strip() if (run / "data.txt").is_file() else "synthetic"
        # The run's sources that exist here (a dataset folder may be absent on this machine).
        kept = [(n, s) for n, s in parse_named_sources(d) if s == SYNTHETIC or Path(s).is_dir()]
        data = ",".join(s if s == SYNTHETIC else f"{n}={s}" for n, s in kept) if kept and kept != [(SYNTHETIC, SYNTHETIC)] else None
    rep = export_model(net, cfg, out, data)
    (out.parent / (out.stem + ".export.json")).write_text(json.dumps(rep, indent=2))
    return rep


def _config_overrides(d: dict) -> dict:
    """A stored (resolved) config as overrides that rebuild the same config."""
    return d


# The inference settings (``EvalConfig`` fields) that `retune` may change without touching the
# graph: type and valid range.
EVAL_KEYS = {
    "score_threshold": (float, lambda v: 0.0 <= v <= 1.0),
    "max_pixels": (int, lambda v: v > 0),
    "max_points": (int, lambda v: v > 0),
    "ransac_threshold_px": (float, lambda v: v > 0.0),
    "matcher": (str, lambda v: v in ("arg_max", "dual_softmax")),
    "temperature": (float, lambda v: v > 0.0),
    "selection": (str, lambda v: v in ("top_score", "first_in_order")),
    "min_kept": (int, lambda v: v >= 0),
    "solver": (str, lambda v: v in ("upright", "p3p", "epnp")),
    "ransac_iterations": (int, lambda v: v > 0),
    "local_optimization": (bool, lambda v: True),
    "refine": (bool, lambda v: True),
    "level_ground": (bool, lambda v: True),
    "ground_band_m": (float, lambda v: 0.0 < v <= 1.0),
}

# Keys that older exports wrote beside ``vp2p.pair_options``, ``vp2p.plan_options`` and
# ``vp2p.inference``, restating parts of them; `retune` removes them.
RESTATED_KEYS = (
    "vp2p.image_height", "vp2p.image_width", "vp2p.grid_height", "vp2p.grid_width", "vp2p.grid_stride",
    "vp2p.num_points", "vp2p.voxel_size_m", "vp2p.pair_voxel_size_m", "vp2p.plan_inputs",
    "vp2p.score_threshold", "vp2p.max_pixels", "vp2p.max_points", "vp2p.ransac_threshold_px",
)


def retune(src: Path, out: Path, refit_ground: str | None = None, focal_px: float | None = None, **settings) -> dict:
    """Copies the ONNX model ``src`` to ``out`` with new inference settings (``EVAL_KEYS``;
    ``None`` keeps one) in its metadata (``vp2p.inference``, written anew from the recorded
    config's ``eval`` section, which a model exported before it gains) and
    in the ``eval`` section of its recorded config (the keys of older exports that restate the
    options, ``RESTATED_KEYS``, are removed), and
    with ``refit_ground`` (``synthetic`` or a dataset folder: the model's training data) its
    ``vp2p.ground_plane`` fitted anew on the recorded config's training frames, as the export
    fits it (after a change to the ground fit); the graph and its weights are not touched.
    ``focal_px`` (pixels; 0 off) records the training camera's focal length after the resize
    in the pair options (``vp2p.pair_options`` and the recorded config's ``data.pair``), so
    that the runtime scales the images of cameras of other focal lengths to it; the training
    pairs it describes are those the model was trained on where every training camera had
    that focal length. Returns ``{setting: [old, new]}`` of the changes."""
    import onnx

    unknown = sorted(set(settings) - set(EVAL_KEYS))
    if unknown:
        raise ValueError(f"unknown inference settings {unknown} (known: {sorted(EVAL_KEYS)})")
    if not src.is_file():
        raise FileNotFoundError(f"{src}: no such model file")
    model = onnx.load(str(src))
    meta = {p.key: p for p in model.metadata_props}
    if "vp2p.config" not in meta:
        raise ValueError(f"{src}: not a vp2p model (no 'vp2p.config' metadata)")
    cfg = json.loads(meta["vp2p.config"].value)
    before = make_config(_config_overrides(cfg)).eval
    changes = {}
    for name, value in settings.items():
        if value is None:
            continue
        kind, valid = EVAL_KEYS[name]
        value = kind(value)
        if not valid(value):
            raise ValueError(f"{name} = {value} is out of range")
        changes[name] = [getattr(before, name), value]
        cfg.setdefault("eval", {})[name] = value
    _set_meta(model, meta, "vp2p.inference", json.dumps(inference_settings(make_config(_config_overrides(cfg)).eval), sort_keys=True))
    if focal_px is not None:
        focal_px = float(focal_px)
        if not (0.0 <= focal_px <= 1e6):
            raise ValueError(f"focal_px = {focal_px} is out of range (0 off, else pixels)")
        pair = json.loads(meta["vp2p.pair_options"].value)
        old = pair.get("focal_px", 0.0)
        if focal_px > 0.0:
            pair["focal_px"] = focal_px
            cfg.setdefault("data", {}).setdefault("pair", {})["focal_px"] = focal_px
        else:
            pair.pop("focal_px", None)
            cfg.get("data", {}).get("pair", {}).pop("focal_px", None)
        if old != focal_px:
            changes["focal_px"] = [old, focal_px]
        meta["vp2p.pair_options"].value = json.dumps(pair, sort_keys=True)
    if refit_ground is not None:
        data = None if refit_ground == SYNTHETIC else refit_ground
        plane = training_ground_plane(make_config(_config_overrides(cfg)), data)
        if plane is None:
            raise ValueError(f"no ground found in the training frames of {refit_ground}")
        value = ground_plane_text(plane)
        changes["ground_plane"] = [meta["vp2p.ground_plane"].value if "vp2p.ground_plane" in meta else None, value]
        _set_meta(model, meta, "vp2p.ground_plane", value)
    meta["vp2p.config"].value = json.dumps(cfg, sort_keys=True)
    kept = [p for p in model.metadata_props if p.key not in RESTATED_KEYS]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(out))
    onnx.checker.check_model(str(out), full_check=True)
    return changes


def _set_meta(model, meta: dict, key: str, value: str) -> None:
    """Sets the metadata entry ``key`` of ``model`` (``meta``: its entries by key), adding it
    when absent."""
    if key not in meta:
        e = model.metadata_props.add()
        e.key = key
        meta[key] = e
    meta[key].value = value
