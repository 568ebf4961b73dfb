"""Thin, typed wrappers over the Rust extension module ``vp2p_train._native``.

Everything geometric happens in Rust (vp2p-core, vp2p-synth); this module only turns Python
dicts into the JSON option objects the extension takes. Every call that does real work releases
the GIL on the Rust side.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import _native
from ._native import Dataset, Frame, SynthSequence, Vp2pError, load_frame_files  # noqa: F401

PLAN_VERSION: int = _native.PLAN_VERSION


def _json(d: Mapping[str, Any] | None) -> str | None:
    return None if d is None else json.dumps(dict(d))


def default_options() -> dict:
    """The library's defaults: ``{"pair": PairOptions, "plan": PlanOptions}`` (published sizes)."""
    return json.loads(_native.default_options_json())


def resolve_plan_options(plan_options: Mapping[str, Any] | None = None) -> dict:
    """The plan options after overlaying ``plan_options`` on the defaults."""
    return json.loads(_native.resolve_plan_options(_json(plan_options)))


def make_pair(
    frame: Frame,
    seed: int,
    mode: str = "eval",
    pair_options: Mapping[str, Any] | None = None,
    plan_options: Mapping[str, Any] | None = None,
) -> dict:
    """The protocol's pair of ``frame`` (dict of numpy arrays).

    Keys: ``image`` uint8 [H x W x 3], ``points`` f32 [N x 3] (perturbed camera frame),
    ``features`` f32 [N x 7] (xyz, intensity, normal), ``intensity`` f32 [N], ``normals`` f32
    [N x 3], ``point_cell`` i64 [N] (grid cell or -1), ``cell_in_overlap`` bool [Hg*Wg],
    ``cam_from_perturbed`` f64 [4 x 4], ``K`` and ``grid_K`` f64 [3 x 3], ``grid_size``
    (Hg, Wg), ``crop_offset``; with ``plan_options`` (``{}`` = defaults) also ``plan``, the
    GeometryPlan of ``points`` as ``name -> array``.
    """
    return _native.make_pair(frame, int(seed), mode, _json(pair_options), _json(plan_options))


def build_plan(points: np.ndarray, plan_options: Mapping[str, Any] | None = None) -> dict[str, np.ndarray]:
    """The GeometryPlan of ``points`` (f32 [N x 3]): ``name -> array``, names and shapes of
    ``GeometryPlan::arrays()``."""
    return _native.build_plan(np.ascontiguousarray(points, dtype=np.float32), _json(plan_options))


def plan_array_names(plan_options: Mapping[str, Any] | None = None) -> list[str]:
    """The plan's array names for these options, in ``GeometryPlan::arrays()`` order."""
    return list(_native.plan_array_names(_json(plan_options)))


def pose_error(pred: np.ndarray, gt: np.ndarray) -> dict:
    """RTE (m), RRE (published form, deg), geodesic RRE (deg), success (Acc criterion)."""
    return _native.pose_error(np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64))


def estimate_pose(
    pixels: np.ndarray,
    points: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
    threshold_px: float = 1.0,
    preset: str = "published_epnp",
    seed: int = 0,
) -> dict:
    """PnP in LO-RANSAC (vp2p-core ``estimate_pose``). ``pixels`` [M x 2] (u, v), ``points``
    [M x 3]; ``K`` [3 x 3]; ``image_size`` (width, height). Returns found, cam_from_world,
    num_inliers, inliers, iterations."""
    K = np.asarray(K, dtype=np.float64)
    w, h = image_size
    return _native.estimate_pose(
        np.ascontiguousarray(pixels, dtype=np.float64),
        np.ascontiguousarray(points, dtype=np.float64),
        (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(w), int(h)),
        float(threshold_px),
        preset,
        int(seed),
    )


def init_threads(threads: int) -> bool:
    """Size the Rust thread pool (first call of a process only)."""
    return _native.init_threads(int(threads))


def match_descriptors(
    pixel_desc: np.ndarray,
    pixel_scores: np.ndarray,
    grid_width: int,
    point_desc: np.ndarray,
    point_scores: np.ndarray,
    points: np.ndarray,
    options: Mapping[str, Any] | None = None,
    settings: Mapping[str, Any] | None = None,
) -> dict:
    """The ``vp2p`` pipeline's matcher (vp2p-core ``match_pixels_to_points``): threshold, caps,
    the ``min_kept`` floor, each kept pixel to its most similar kept point; under ``options``
    (vp2p-core ``MatchOptions`` keys) or the matcher of the inference ``settings`` (the JSON form
    of ``config.inference_settings``), not both. Returns pixel_xy [M x 2] (grid cell centres),
    pixel_index, point_index, points [M x 3], similarity."""
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    return _native.match_descriptors(
        f32(pixel_desc), f32(pixel_scores), int(grid_width), f32(point_desc), f32(point_scores), f32(points), _json(options),
        _json(settings),
    )


def register_outputs(
    pixel_desc: np.ndarray,
    pixel_scores: np.ndarray,
    point_desc: np.ndarray,
    point_scores: np.ndarray,
    points: np.ndarray,
    grid_K: np.ndarray,
    grid_size: tuple[int, int],
    settings: Mapping[str, Any],
    seed: int = 0,
) -> dict:
    """Stages 4-6 of ``vp2p register`` on the network's outputs (vp2p-core
    ``register_network_output``): the matcher, PnP-RANSAC and the refinement at the inference
    ``settings`` (the JSON form of ``config.inference_settings``, which an export records as
    ``vp2p.inference``). Returns found, cam_from_world (4x4 or None), num_inliers, num_matches,
    reason (why no pose was found, or None)."""
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    return _native.register_outputs(f32(pixel_desc), f32(pixel_scores), f32(point_desc), f32(point_scores), f32(points),
                                    _grid_intrinsics(grid_K, grid_size), _json(dict(settings)), int(seed))


def register_prepared(model: str | Path, image: np.ndarray, point_features: np.ndarray, grid_K: np.ndarray,
                      grid_size: tuple[int, int], seed: int = 0) -> dict:
    """Stages 2-6 of ``vp2p register`` on a prepared pair with the exported ONNX ``model``, at
    the inference settings of its metadata, as ``vp2p register`` builds its registrar (vp2p-core
    ``Registrar::register_prepared``, ONNX Runtime): the network's ``image`` [1 x 3 x H x W]
    and ``point_features`` [N x 7]. Returns the dict of ``register_outputs``."""
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    return _native.register_prepared(str(model), f32(image), f32(point_features), _grid_intrinsics(grid_K, grid_size), int(seed))


def _grid_intrinsics(grid_K: np.ndarray, grid_size: tuple[int, int]) -> tuple:
    """(fx, fy, cx, cy, width, height) of the feature grid."""
    K = np.asarray(grid_K, dtype=np.float64)
    return (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(grid_size[0]), int(grid_size[1]))
