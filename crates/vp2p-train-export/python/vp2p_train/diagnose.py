"""``vp2p-train diagnose``: where a model's registrations fail on a source, before RANSAC.

For pairs of the published protocol drawn from each source (seeded, eval mode), with the
network's outputs and the ground truth of the pair:
- ``point_auc`` / ``pixel_auc``: how well the overlap scores rank the points that project into
  the image (and the grid cells that some point projects into) above the others (ROC AUC);
- ``match_top1``: the share of in-image points whose most similar pixel descriptor, over the
  whole grid, is within ``loss.positive_radius_cells`` of the point's projection (the trainer's
  validation figure);
- ``match_top1_true_cells``: the same with the pixels restricted to the true overlap cells (the
  pixel overlap head replaced by the ground truth): what a perfect pixel head would give;
- ``point_precision`` / ``pixel_precision``: the share of the top quarter by score that is
  truly in the overlap;
- ``match_inliers``: the share of the correspondences that the ``vp2p`` pipeline's matcher
  gives PnP-RANSAC (vp2p-core's, at the model's inference settings: threshold, caps, dual
  softmax) whose point truly projects within ``loss.positive_radius_cells`` of its pixel: the
  inlier ratio RANSAC works against. ``match_pairs`` is how many correspondences that was;
  of those whose point lies in the image, ``match_row_ok`` / ``match_col_ok`` are the shares
  whose pixel is within the radius of the projection's row / column alone (either coordinate
  may be right while the other is not), and ``match_row_offset`` the median signed row offset
  (pixel row less projection row, in cells: a bias of the matches up or down the image).
Medians over the pairs of each source, one JSON line per source.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np
import torch

from . import bridge
from .config import Config, EvalConfig, inference_settings
from .data import FrameSource, PairDataset, parse_named_sources
from .model import build_model, forward_pair
from .validation import match_top1


def roc_auc(score: torch.Tensor, label: torch.Tensor) -> float:
    """Area under the ROC curve of ``score`` for the boolean ``label`` (ties broken by order;
    NaN when one class is empty)."""
    s, pos = score.double().numpy(), label.numpy().astype(bool)
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = np.empty(len(s))
    ranks[s.argsort(kind="stable")] = np.arange(1, len(s) + 1)
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def match_inliers(out: dict, item: dict, radius: float, e: EvalConfig) -> dict[str, float]:
    """Figures of the pipeline matcher's correspondences on this pair (module docs): the share
    whose point projects within ``radius`` cells (Chebyshev) of the matched pixel's cell, their
    number, and for those with the point in the image the shares right in row and in column
    alone and the median row offset (NaN where there are none)."""
    w = int(item["grid_width"])
    m = bridge.match_descriptors(out["pixel_descriptors"].numpy(), out["pixel_scores"].numpy(), w,
                                 out["point_descriptors"].numpy(), out["point_scores"].numpy(), item["points"].numpy(),
                                 settings=inference_settings(e))
    pix, pts = torch.as_tensor(m["pixel_index"]).long(), torch.as_tensor(m["point_index"]).long()
    nan = float("nan")
    fig = {"match_inliers": nan, "match_pairs": float(pix.numel()), "match_row_ok": nan, "match_col_ok": nan, "match_row_offset": nan}
    if pix.numel() == 0:
        return fig
    true = item["point_cell"][pts]
    dy, dx = pix // w - true // w, pix % w - true % w
    inside = true >= 0
    fig["match_inliers"] = float((inside & (torch.maximum(dy.abs(), dx.abs()) <= radius)).float().mean())
    if inside.any():
        fig["match_row_ok"] = float((dy[inside].abs() <= radius).float().mean())
        fig["match_col_ok"] = float((dx[inside].abs() <= radius).float().mean())
        fig["match_row_offset"] = float(dy[inside].float().median())
    return fig


def pair_figures(out: dict, item: dict, radius: float, e: EvalConfig) -> dict[str, float]:
    """The figures of one pair (see the module docs)."""
    cells, overlap = item["point_cell"], item["cell_in_overlap"]
    quarter_pts = out["point_scores"].topk(max(1, cells.numel() // 4)).indices
    quarter_px = out["pixel_scores"].topk(max(1, overlap.numel() // 4)).indices
    return {
        "point_auc": roc_auc(out["point_scores"], cells >= 0),
        "pixel_auc": roc_auc(out["pixel_scores"], overlap),
        "match_top1": match_top1(out, item, radius),
        "match_top1_true_cells": match_top1(out, item, radius, cells_allowed=overlap),
        "point_precision": float((cells[quarter_pts] >= 0).float().mean()),
        "pixel_precision": float(overlap[quarter_px].float().mean()),
        "points_in_image": float((cells >= 0).float().mean()),
        **match_inliers(out, item, radius, e),
    }


def load_network(cfg: Config, model: Path) -> torch.nn.Module:
    """The network of ``cfg`` with the weights of an exported ``.onnx`` model or a run's
    checkpoint, in eval mode."""
    from .onnx_weights import load_weights_file

    net = build_model(cfg)
    load_weights_file(net, model, cfg)
    return net.eval()


@torch.no_grad()
def diagnose(cfg: Config, model: Path, data: str, pairs: int) -> list[dict]:
    """One row per source of ``data`` (the syntax of ``fit --data``): ``pairs`` pairs spread over
    all of its frames and cameras (training frames included), seeded by ``cfg.seed``."""
    if not model.is_file():
        raise FileNotFoundError(f"{model} does not exist")
    if pairs < 1:
        raise ValueError("--pairs must be at least 1")
    net = load_network(cfg, model)
    rows = []
    for name, source in parse_named_sources(data):
        spec = source if source == "synthetic" else f"{name}={source}"
        keys, _ = FrameSource(cfg, spec).split(hold_out=False)
        keys = [keys[(i * len(keys)) // pairs] for i in range(min(pairs, len(keys)))]
        ds = PairDataset(cfg, spec, keys, len(keys), "eval")
        figures = []
        for i in range(len(ds)):
            item = ds[i]
            figures.append(pair_figures(forward_pair(net, item), item, cfg.loss.positive_radius_cells, cfg.eval))
        row: dict = {"source": name or source, "pairs": len(figures)}
        for k in figures[0]:
            vals = [f[k] for f in figures if f[k] == f[k]]
            row[k] = statistics.median(vals) if vals else float("nan")
        rows.append(row)
    return rows
