"""Validation of a run: each validation pair through the network, then the ``vp2p``
pipeline's own matcher, PnP-RANSAC and refinement (vp2p-core through the bridge) at the
export's inference settings; the losses, pose errors and descriptor matching (``match_top1``)
averaged over the pairs (and by source); the figure that chooses ``best.pt``
(``selection_score``); and ``revalidate``: a run's checkpoints again on its own pairs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from . import bridge
from .config import Config, inference_settings, make_config
from .data import FrameSource, PairDataset, check_data, tensors_to
from .losses import pair_loss, pnp_scale
from .model import build_model, forward_pair


def match_and_register(out: dict, item: dict, cfg: Config) -> dict:
    """Inference on one pair as the ``vp2p`` pipeline does it after the network (vp2p-core's
    ``register_network_output`` through the bridge: the matcher, PnP-RANSAC, the refinement) at
    the inference settings the export records (``eval``, as ``vp2p.inference``), and the
    errors: a checkpoint is judged by the pipeline its export will run."""
    settings = inference_settings(cfg.eval)
    res = bridge.register_outputs(
        out["pixel_descriptors"].detach().cpu().numpy(), out["pixel_scores"].detach().cpu().numpy(),
        out["point_descriptors"].detach().cpu().numpy(), out["point_scores"].detach().cpu().numpy(),
        item["points"].cpu().numpy(), item["grid_K"].cpu().numpy(), (item["grid_width"], item["grid_height"]), settings,
    )
    found = bool(res["found"])
    if found:
        err = bridge.pose_error(res["cam_from_world"], item["cam_from_perturbed"])
    else:
        err = bridge.pose_error(np.eye(4), item["cam_from_perturbed"])
        err["success"] = False
    err["found"] = found
    err["inliers"] = res["num_inliers"]
    return err


def match_top1(out: dict, item: dict, radius: float, cells_allowed: torch.Tensor | None = None) -> float:
    """The share of a pair's points in the image (ground truth) whose most similar pixel
    descriptor, over every cell of the grid (or the cells of the boolean ``cells_allowed``),
    lies within ``radius`` cells (Chebyshev) of the point's projection: how well the
    descriptors match, before any selection or RANSAC. A steadier figure than Acc on a few
    dozen pairs (a pair counts by its many points, not as one success or failure). NaN for a
    pair with no point in the image."""
    cells = item["point_cell"]
    inside = torch.nonzero(cells >= 0).squeeze(1)
    if inside.numel() == 0:
        return float("nan")
    sim = out["point_descriptors"][inside] @ out["pixel_descriptors"].T
    if cells_allowed is not None:
        sim = sim.masked_fill(~cells_allowed, float("-inf"))
    best = sim.argmax(1)
    w = int(item["grid_width"])
    true = cells[inside]
    d = torch.maximum((best // w - true // w).abs(), (best % w - true % w).abs())
    return float((d <= radius).float().mean())


@torch.no_grad()
def validate(model, items, cfg: Config, device, step: int | None = None) -> dict[str, float]:
    """Validation rows' mean losses (the PnP losses weighted as at ``step``), pose figures and
    descriptor matching (``match_top1``)."""
    model.eval()
    pnp_weight = 1.0 if step is None else pnp_scale(cfg.loss, step)
    gen = torch.Generator().manual_seed(cfg.seed)
    rows = []
    for item in items:
        item = tensors_to(item, device)
        out = forward_pair(model, item)
        losses = pair_loss(out, item, cfg.loss, gen, pnp_weight)
        r = match_and_register(out, item, cfg)
        r.update({f"loss_{k}": float(v) for k, v in losses.items()})
        r["match_top1"] = match_top1(out, item, cfg.loss.positive_radius_cells)
        rows.append(r)
    if not rows:
        return {}
    agg = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k.startswith("loss_")}
    agg.update(_pose_stats(rows, ""))
    sources = sorted({item.get("source", "") for item in items})
    if len(sources) > 1:
        for src in sources:
            agg.update(_pose_stats([r for r, it in zip(rows, items) if it.get("source", "") == src], f"{src}_"))
    return agg


def _pose_stats(rows: list[dict], prefix: str) -> dict[str, float]:
    """Mean and median RTE / RRE, Acc and the share of pairs with a pose, of validation rows."""
    if not rows:
        return {}
    rte = [r["rte_m"] for r in rows]
    rre = [r["rre_deg"] for r in rows]
    top1 = [r["match_top1"] for r in rows]
    return {f"{prefix}rte_m": float(np.mean(rte)), f"{prefix}rre_deg": float(np.mean(rre)),
            f"{prefix}rte_median_m": float(np.median(rte)), f"{prefix}rre_median_deg": float(np.median(rre)),
            f"{prefix}acc": float(np.mean([r["success"] for r in rows])), f"{prefix}found": float(np.mean([r["found"] for r in rows])),
            f"{prefix}match_top1": float(np.nanmean(top1)) if any(m == m for m in top1) else float("nan")}


def validation_items(cfg: Config, data: str | None, val_data: str | None) -> list[dict]:
    """The validation pairs of a run: ``optim.val_pairs`` of ``val_data``'s frames, spread
    over the whole drive, or the held-out frames of ``data``; seeded by the run seed alone."""
    o = cfg.optim
    _, val_keys = FrameSource(cfg, data).split(hold_out=True) if val_data is None else FrameSource(cfg, val_data).split(hold_out=False)
    if val_data is not None and 0 < o.val_pairs < len(val_keys):
        # A held-out drive: frames spread over the whole drive, not its first ones.
        val_keys = [val_keys[(i * len(val_keys)) // o.val_pairs] for i in range(o.val_pairs)]
    if o.val_pairs <= 0 or not val_keys:
        return []
    vds = PairDataset(cfg, val_data if val_data is not None else data, val_keys, min(o.val_pairs, max(o.val_pairs, len(val_keys))), "eval")
    return [vds[i] for i in range(min(o.val_pairs, len(vds)))]


def revalidate(run: Path, checkpoints: list[Path], val_data: str | None = None, val_pairs: int | None = None) -> list[dict]:
    """Each checkpoint of ``run`` (its ``checkpoint.pt``, ``best.pt``, a kept epoch's or a
    snapshot) on the run's own validation pairs (its config, ``data.txt`` and
    ``val_data.txt``), as the run validated: the rows of ``validate`` with the checkpoint's
    name and epoch. For choosing among checkpoints by a figure the run did not select by
    (``match_top1``). ``val_data`` / ``val_pairs`` replace the run's validation sources and pair
    count (a run made where the validation drive was not: a remote GPU host's)."""
    for name in ("config.json", "data.txt"):
        if not (run / name).is_file():
            raise FileNotFoundError(f"{run / name}: not found (not a run folder)")
    stored = json.loads((run / "config.json").read_text())
    if val_pairs is not None and val_pairs < 1:
        raise ValueError(f"--val-pairs {val_pairs}: at least 1")
    if val_pairs is not None:
        stored.setdefault("optim", {})["val_pairs"] = val_pairs
    cfg = make_config(stored)
    data = (run / "data.txt").read_text().strip()
    data = None if data == "synthetic" else data
    val_path = run / "val_data.txt"
    if val_data is None and val_path.is_file():
        val_data = val_path.read_text().strip()
    if val_data is not None:
        check_data(val_data)
    from .onnx_weights import load_weights_file

    items = validation_items(cfg, data, val_data)
    if not items:
        raise ValueError(f"{run}: the run has no validation pairs (optim.val_pairs = 0)")
    if cfg.optim.threads > 0:
        torch.set_num_threads(cfg.optim.threads)
    net = build_model(cfg)
    rows = []
    for path in checkpoints:
        if not path.is_file():
            raise FileNotFoundError(f"{path} does not exist")
        # An exported model too (the shipped one, as the reference on the same pairs).
        ck = load_weights_file(net, path, cfg)
        # An exported model carries no epoch: None (null), not a made-up 0.
        row = {"checkpoint": str(path), "epoch": int(ck["epoch"]) + 1 if "epoch" in ck else None}
        row.update({f"val_{k}": v for k, v in validate(net, items, cfg, torch.device("cpu")).items()})
        rows.append(row)
    return rows


def selection_score(row: dict, select_by: str) -> float:
    """The figure best.pt minimises: the validation loss, for ``acc`` minus the validation
    Acc with the loss as a tie-break (Acc moves in steps of 1 / pairs, the loss far less), for
    ``match`` minus the validation ``match_top1`` (likewise)."""
    loss = row.get("val_loss_total", row.get("train_total", float("inf")))
    if select_by == "acc" and "val_acc" in row:
        return -float(row["val_acc"]) + 1e-6 * float(loss)
    if select_by == "match" and "val_match_top1" in row and row["val_match_top1"] == row["val_match_top1"]:
        return -float(row["val_match_top1"]) + 1e-6 * float(loss)
    return float(loss)
