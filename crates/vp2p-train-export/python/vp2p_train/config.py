"""The trainer's typed configuration: frozen dataclasses with commented defaults.

A config is a preset (``tiny``, ``small``, ``paper``) overlaid with a JSON file's keys
(nested by section) and frozen; the seed is required. ``load_config`` validates unknown keys
loudly, so a typo never silently trains another model.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class PixelConfig:
    # Channels of the four ResNet stages (strides 4, 8, 16, 32); the global 2D feature has the
    # last width. Paper: ResNet-34, 64-128-256-512, blocks 3-4-6-3.
    widths: tuple[int, ...] = (64, 128, 256, 512)
    blocks: tuple[int, ...] = (3, 4, 6, 3)
    # Stem channels (7x7 stride-2 conv, then 3x3 max-pool stride 2).
    stem: int = 64
    # Channels of the U-Net decoder output at 1/4 resolution (40 x 128).
    out_channels: int = 64


@dataclass(frozen=True)
class VoxelConfig:
    # Channels of the sparse U-Net: stem, then each down stage, then each up stage
    # (SPVCNN with width ratio 0.5: 16 | 16 32 64 128 | 128 64 48 48).
    stem: int = 16
    down: tuple[int, ...] = (16, 32, 64, 128)
    up: tuple[int, ...] = (128, 64, 48, 48)
    # Output width after the final Linear (48 -> 128), added to the point features.
    out_channels: int = 128


@dataclass(frozen=True)
class PointConfig:
    # PointNet++ set-abstraction MLPs (SA1, SA2, SA3 = group all) and feature propagation.
    sa1: tuple[int, ...] = (64, 64, 128)
    sa2: tuple[int, ...] = (128, 128, 256)
    sa3: tuple[int, ...] = (256, 512, 512)
    fp3: tuple[int, ...] = (256, 256)
    fp2: tuple[int, ...] = (256, 128)
    fp1: tuple[int, ...] = (128, 128, 128)
    # Self-attention (point-transformer) blocks after SA1 and SA2.
    attention: bool = True
    # Width of the per-point output (f_point; f3d = f_point + trilinear(f_voxel)).
    out_channels: int = 128


@dataclass(frozen=True)
class HeadConfig:
    # Descriptor size (both modalities, L2-normalised).
    descriptor_dim: int = 64
    # Hidden widths of the overlap heads (1x1 convs / shared MLPs, then 1 -> sigmoid).
    overlap_hidden: tuple[int, ...] = (128, 64)
    # Hidden widths of the descriptor heads (pixel 64-64-64, point 128-128-128 in the paper).
    pixel_hidden: tuple[int, ...] = (64, 64)
    point_hidden: tuple[int, ...] = (128, 128)


@dataclass(frozen=True)
class ModelConfig:
    pixel: PixelConfig = field(default_factory=PixelConfig)
    voxel: VoxelConfig = field(default_factory=VoxelConfig)
    point: PointConfig = field(default_factory=PointConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
    # Ablations: drop the voxel branch (f3d = f_point) or the point branch (f3d = voxels only).
    use_voxel_branch: bool = True
    use_point_branch: bool = True
    # BatchNorm by each pair's own statistics at inference too, as in training (one pair per
    # forward), instead of running averages; needed when the training pairs come from several
    # domains (synthetic and real), whose mixed averages fit neither.
    sample_norm: bool = False


@dataclass(frozen=True)
class DataConfig:
    # Pair protocol options (vp2p-core PairOptions keys; {} = the published values).
    pair: dict = field(default_factory=dict)
    # GeometryPlan options (vp2p-core PlanOptions keys; {} = the published sizes). The number
    # of levels must be len(voxel.down) + 1.
    plan: dict = field(default_factory=dict)
    # Synthetic scenes on the fly (vp2p-synth) when no data folder is given: sequences and
    # frames per sequence for training, and for validation (other sequences).
    synth_seed: int = 1
    synth_train_sequences: int = 2
    synth_frames_per_sequence: int = 8
    synth_val_sequences: int = 1
    synth_val_frames: int = 4
    # Domain randomisation of the synthetic training streets (vp2p-synth SceneParams::randomise:
    # greenery and parked-car density drawn per street); validation streets never have it.
    synth_randomise: bool = False
    # With a data folder: sequences held out for validation (KITTI: 09, 10); when none of them
    # is present, the last `val_fraction` of the frames.
    val_sequences: tuple[str, ...] = ("09", "10")
    val_fraction: float = 0.1
    # Frames dropped between the training frames and that last block (near-repeats at 10 Hz).
    val_gap: int = 0
    # With several sources (``--data synthetic,DIR``): draw each in proportion to its weight.
    balance_sources: bool = True
    # Weights of the sources by name (``synthetic``, a folder's last component, or NAME of
    # ``NAME=DIR``); a source not named weighs 1. {"synthetic": 1, "drive_a": 2}: drive A makes
    # two thirds of the draws.
    source_weights: dict = field(default_factory=dict)
    # Cameras used per frame (KITTI: "2" and "3"; synthetic scenes have "2").
    cameras: tuple[str, ...] = ("2",)
    # Frames kept in memory (synthetic ones cost a render).
    frame_cache: int = 64
    # DataLoader worker processes (0: in the main process; the Rust side is parallel anyway).
    workers: int = 0


@dataclass(frozen=True)
class LossConfig:
    # Adaptive-weighted circle-style loss: margin, scale, positive radius (cells).
    margin: float = 0.25
    gamma: float = 32.0
    positive_radius_cells: float = 1.0
    # "adaptive" (circle loss) or "contrastive" (same form, uniform weights): ablation.
    descriptor_loss: str = "adaptive"
    # Samples per pair: in-points (with their cells), out-points, out-cells.
    num_in: int = 512
    num_out: int = 512
    # Loss weights.
    w_descriptor: float = 1.0
    w_detection: float = 1.0
    w_pnp_kl: float = 0.1
    # The pose loss is in metres squared: small, or it drowns the others while poses are wrong.
    w_pose: float = 0.01
    # Differentiable PnP (EPro-PnP-style KL + Gauss-Newton pose loss); False: ablation.
    use_pnp: bool = True
    # The PnP losses join after this many optimiser steps, their weights then ramping linearly
    # to w_pnp_kl / w_pose over pnp_ramp_steps (0, 0: from the first step, the published
    # end-to-end form). On random descriptors the PnP terms grew while the descriptor loss
    # stalled (the shipped model's log), so a run may let the descriptors settle first.
    pnp_start_step: int = 0
    pnp_ramp_steps: int = 0
    # Degrees of freedom of the PnP losses: 4 (yaw about y + translation, the protocol's
    # perturbation family) or 6 (any rotation; for rigs whose mis-registration is general).
    pnp_dof: int = 4
    # Correspondences into the PnP losses (straight-through Gumbel-softmax over similarities).
    gumbel_tau: float = 0.1
    pnp_correspondences: int = 256
    # Robust reprojection cost: Huber threshold (grid cells) and the sum of the weights (the
    # sharpness of the pose distribution).
    huber_cells: float = 1.0
    pnp_weight_scale: float = 10.0
    # Importance sampling of the pose integral: rounds x samples.
    is_rounds: int = 2
    is_samples: int = 128


@dataclass(frozen=True)
class OptimConfig:
    epochs: int = 25
    # Pairs per optimiser step (each pair runs forward/backward on its own; gradients add up).
    batch_size: int = 12
    # Pairs drawn per epoch (each with a new perturbation and crop).
    pairs_per_epoch: int = 1000
    lr: float = 1e-3
    min_lr: float = 1e-5
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    grad_clip: float = 10.0
    # Validation pairs (eval mode, a fixed seed) after each epoch; 0 skips validation.
    val_pairs: int = 50
    # What best.pt keeps: the epoch of the lowest validation loss ("loss"), of the highest
    # validation Acc ("acc") or of the highest validation match_top1 (the share of points
    # whose nearest pixel descriptor is at their projection; "match"), ties going to the
    # lower loss.
    select_by: str = "loss"
    # Torch threads (0: leave torch's default).
    threads: int = 0
    # The network's forward under autocast ("bf16": bfloat16 matrix products and
    # convolutions, the weights, losses and optimiser in float32) or not ("off"). Only CPUs
    # with bfloat16 arithmetic (AMX, AVX-512 BF16) or GPUs gain: elsewhere it is emulated, and
    # slower (`vp2p-train bench --autocast bf16` measures both).
    autocast: str = "off"
    # Parts of the network whose weights stay as they are (not trained): any of "pixel",
    # "point", "voxel" (the branches) and "heads" (descriptor and overlap heads); "weights":
    # every parameter but the normalisation layers' scales and shifts (BatchNorm affine), which
    # alone train: a few thousand numbers that re-normalise the features for new data.
    freeze: tuple = ()
    # Exponential moving average of the weights (and BatchNorm buffers), updated after every
    # optimiser step with this decay (0: off; 0.99 averages over about the last 100 steps):
    # validation, best.pt and so the export use the average, training steps the raw weights.
    ema: float = 0.0
    # Every this many epochs (0: never) the weights that validation scores (the average, with
    # ``ema``) are also kept as ``epoch_NNN.pt``, in float16 (half the size: less to copy back from
    # a remote GPU host), for choosing among them later on a drive that host does not hold
    # (``vp2p-train validate``).
    snapshot_every: int = 0
    device: str = "auto"


@dataclass(frozen=True)
class EvalConfig:
    # Inference settings: validation registers with them, and the export records them in the
    # model's metadata (``vp2p.inference``, the JSON of ``inference_settings``), where
    # ``vp2p register``, ``vp2p bench`` and the library read them. The defaults are this
    # project's pipeline (vp2p-core ``InferenceSettings::default``).
    score_threshold: float = 0.95
    max_pixels: int = 2800
    max_points: int = 8500
    ransac_threshold_px: float = 1.0
    # Matcher: "dual_softmax" (at ``temperature``) or "arg_max" (the published one); which
    # pixels and points the caps keep ("top_score" or "first_in_order"); mutual best matches
    # only; at least ``min_kept`` of the highest scores when fewer pass the threshold.
    matcher: str = "dual_softmax"
    temperature: float = 0.1
    selection: str = "top_score"
    mutual: bool = False
    min_kept: int = 256
    # PnP-RANSAC on the feature grid: "upright" (two points), "p3p" or "epnp" (five-point
    # samples and a refit, as OpenCV); at most ``ransac_iterations``; local optimisation; the
    # robust refinement on the inliers after it.
    solver: str = "upright"
    ransac_iterations: int = 10000
    local_optimization: bool = False
    refine: bool = False
    # Ground levelling of a registered cloud onto the training plane, and the band of its fit.
    level_ground: bool = True
    ground_band_m: float = 0.03


def inference_settings(e: EvalConfig) -> dict:
    """The inference settings of ``e`` in the JSON form vp2p-core reads
    (``InferenceSettings::from_json``): matcher, pnp and ground sections."""
    matcher = {"kind": e.matcher, "score_threshold": e.score_threshold, "max_pixels": e.max_pixels, "max_points": e.max_points,
               "selection": e.selection, "mutual": e.mutual, "min_kept": e.min_kept}
    if e.matcher == "dual_softmax":
        matcher["temperature"] = e.temperature
    pnp = {"solver": e.solver, "max_iterations": e.ransac_iterations, "threshold_px": e.ransac_threshold_px,
           "local_optimization": e.local_optimization, "refine": e.refine}
    return {"matcher": matcher, "pnp": pnp, "ground": {"level": e.level_ground, "band_m": e.ground_band_m}}


@dataclass(frozen=True)
class Config:
    # Seed of everything (pairs, sampling, initialisation). Required.
    seed: int
    preset: str = "paper"
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


def _tiny() -> dict:
    return {
        "model": {
            "pixel": {"widths": [16, 32, 48, 64], "blocks": [1, 1, 1, 1], "stem": 16, "out_channels": 32},
            "voxel": {"stem": 16, "down": [16, 32], "up": [32, 16], "out_channels": 32},
            "point": {"sa1": [32, 32], "sa2": [64, 64], "sa3": [64, 64], "fp3": [64], "fp2": [64],
                      "fp1": [32], "attention": True, "out_channels": 32},
            "head": {"descriptor_dim": 32, "overlap_hidden": [32], "pixel_hidden": [32], "point_hidden": [32]},
        },
        "data": {
            "pair": {"num_points": 4096},
            "plan": {"voxel_size_m": 0.4, "levels": 3, "trilinear_levels": [0, 1, 2], "sa1_centers": 256,
                     "sa1_neighbors": 16, "sa1_radius_m": 20.0, "sa2_centers": 64, "sa2_neighbors": 16,
                     "sa2_radius_m": 40.0, "attention_neighbors": 8},
            "synth_train_sequences": 1, "synth_frames_per_sequence": 2, "synth_val_sequences": 1, "synth_val_frames": 1,
        },
        "loss": {"num_in": 128, "num_out": 128, "pnp_correspondences": 64, "is_samples": 64},
        "optim": {"epochs": 2, "batch_size": 1, "pairs_per_epoch": 8, "lr": 2e-3, "warmup_steps": 2, "val_pairs": 1},
    }


def _small() -> dict:
    # Sized for the 190 ms per-frame budget on a 2-core CPU and for training there: 8,192
    # points, 0.3 m voxels, narrow voxel channels, one residual block per ResNet stage.
    return {
        "model": {
            "pixel": {"widths": [32, 64, 128, 256], "blocks": [1, 1, 1, 1], "stem": 32, "out_channels": 64},
            "voxel": {"stem": 16, "down": [16, 32, 48, 64], "up": [64, 48, 32, 32], "out_channels": 64},
            "point": {"sa1": [32, 64], "sa2": [64, 128], "sa3": [128, 256], "fp3": [128], "fp2": [128],
                      "fp1": [64, 64], "attention": True, "out_channels": 64},
            "head": {"descriptor_dim": 64, "overlap_hidden": [64], "pixel_hidden": [64], "point_hidden": [64]},
        },
        "data": {
            "pair": {"num_points": 8192},
            "plan": {"voxel_size_m": 0.3, "levels": 5, "trilinear_levels": [0, 2, 4], "sa1_centers": 512,
                     "sa1_neighbors": 32, "sa2_centers": 128, "sa2_neighbors": 16, "attention_neighbors": 16},
        },
        "optim": {"epochs": 10, "batch_size": 4, "pairs_per_epoch": 400, "val_pairs": 20},
    }


PRESETS = {"tiny": _tiny, "small": _small, "paper": dict}


def _merge(base: dict, over: dict, path: str = "") -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k not in ("pair", "plan", "source_weights"):
            out[k] = _merge(out[k], v, f"{path}{k}.")
        else:
            out[k] = v
    return out


def _build(cls, values: dict, path: str):
    """Instantiates dataclass ``cls`` from ``values``; unknown keys are errors."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(values) - set(fields)
    if unknown:
        raise ValueError(f"unknown config key(s) {sorted(path + u for u in unknown)}; known: {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        if name not in values:
            continue
        v = values[name]
        sub = f.default_factory if f.default_factory is not dataclasses.MISSING else None  # type: ignore[misc]
        if sub is not None and dataclasses.is_dataclass(sub):
            kwargs[name] = _build(sub, v, f"{path}{name}.")
        elif isinstance(v, list):
            kwargs[name] = tuple(v)
        else:
            kwargs[name] = v
    return cls(**kwargs)


def make_config(overrides: dict[str, Any]) -> Config:
    """A frozen config from ``overrides`` (needs ``seed``; ``preset`` picks the base)."""
    if "seed" not in overrides:
        raise ValueError("the config needs a 'seed' (an integer): runs are seeded and reproducible")
    preset = overrides.get("preset", "paper")
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {sorted(PRESETS)}")
    values = _merge(PRESETS[preset](), overrides)
    values["preset"] = preset
    cfg = _build(Config, values, "")
    validate(cfg)
    return cfg


def load_config(path: str | Path, **extra: Any) -> Config:
    """A config from a JSON file (plus ``extra`` top-level keys)."""
    with open(path) as f:
        values = json.load(f)
    values.update(extra)
    return make_config(values)


def validate(cfg: Config) -> None:
    levels = cfg.data.plan.get("levels", 5)
    if len(cfg.model.voxel.down) + 1 != levels:
        raise ValueError(f"model.voxel.down has {len(cfg.model.voxel.down)} stages but the plan has {levels} levels")
    if len(cfg.model.voxel.up) != len(cfg.model.voxel.down):
        raise ValueError("model.voxel.up and model.voxel.down need the same number of stages")
    if len(cfg.model.pixel.widths) != 4 or len(cfg.model.pixel.blocks) != 4:
        raise ValueError("model.pixel.widths and blocks have four stages")
    if cfg.loss.descriptor_loss not in ("adaptive", "contrastive"):
        raise ValueError("loss.descriptor_loss is 'adaptive' or 'contrastive'")
    if cfg.optim.select_by not in ("loss", "acc", "match"):
        raise ValueError("optim.select_by is 'loss', 'acc' or 'match'")
    if not set(cfg.optim.freeze) <= {"pixel", "point", "voxel", "heads", "weights"}:
        raise ValueError("optim.freeze lists parts among 'pixel', 'point', 'voxel', 'heads', 'weights'")
    if cfg.optim.snapshot_every < 0:
        raise ValueError("optim.snapshot_every is a number of epochs (0: no snapshots)")
    if not 0.0 <= cfg.optim.ema < 1.0:
        raise ValueError("optim.ema is a decay in [0, 1) (0: no weight average)")
    if cfg.optim.autocast not in ("off", "bf16"):
        raise ValueError("optim.autocast is 'off' or 'bf16'")
    if any(not isinstance(w, (int, float)) or w < 0 for w in cfg.data.source_weights.values()):
        raise ValueError("data.source_weights are non-negative numbers")
    if cfg.loss.pnp_dof not in (4, 6):
        raise ValueError("loss.pnp_dof is 4 or 6")
    if not (cfg.model.use_voxel_branch or cfg.model.use_point_branch):
        raise ValueError("at least one of the voxel and point branches is needed")
    tilted = cfg.data.pair.get("train_tilt_rad", 0) > 0 or cfg.data.pair.get("train_height_m", 0) > 0
    if tilted and cfg.loss.use_pnp and cfg.loss.pnp_dof == 4:
        raise ValueError("data.pair.train_tilt_rad / train_height_m tilt the training poses out of the 4-DoF family: "
                         "set loss.pnp_dof to 6 or loss.use_pnp to false")


def to_dict(cfg: Config) -> dict:
    """The resolved config as plain JSON-able data."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))
