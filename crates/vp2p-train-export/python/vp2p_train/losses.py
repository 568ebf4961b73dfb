"""The training losses of one pair; ``pair_loss`` returns a dict whose ``total`` is optimised.

- descriptor loss: circle-loss form with adaptive weights (Sun et al. CVPR 2020; VP2P-Match
  eq. 6) on the cosine similarities of S in-pixels x S in-points, margin m, scale gamma,
  positives within ``positive_radius_cells`` of the projected point (Chebyshev distance on the
  grid), over rows and columns; ``contrastive`` is the same form with uniform weights (the
  "without adaptive weighting" ablation);
- detection loss: mean(1 - score) over in-samples + mean(score) over out-samples, pixels and
  points;
- PnP losses (``pnp4``, ``pnp6``): correspondences from a straight-through Gumbel-softmax over each
  in-pixel's similarities to the sampled points (hard one-hot forward, softmax gradient), so
  the 3D point of a correspondence carries gradient to the descriptors; weights are the
  pixel's overlap score times the chosen point's (normalised); then EPro-PnP's KL loss and the
  Gauss-Newton pose loss, in 4-DoF (``pnp4``, the protocol's yaw + translation family) or 6-DoF
  (``pnp6``) by ``loss.pnp_dof``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from . import pnp4, pnp6
from .config import LossConfig


def sample_pair(point_cell: Tensor, cell_in_overlap: Tensor, num_in: int, num_out: int, gen: torch.Generator) -> dict[str, Tensor]:
    """Samples of one pair: ``in_points`` [S] (with ``in_cells`` [S], their projected cells),
    ``out_points`` [S'] and ``out_cells`` [S''] (at most num_in / num_out each)."""

    def pick(idx: Tensor, n: int) -> Tensor:
        if idx.numel() <= n:
            return idx
        return idx[torch.randperm(idx.numel(), generator=gen)[:n].to(idx.device)]

    in_pts = pick(torch.nonzero(point_cell >= 0).squeeze(1), num_in)
    out_pts = pick(torch.nonzero(point_cell < 0).squeeze(1), num_out)
    out_cells = pick(torch.nonzero(~cell_in_overlap).squeeze(1), num_out)
    return {"in_points": in_pts, "in_cells": point_cell[in_pts], "out_points": out_pts, "out_cells": out_cells}


def positives(cells_a: Tensor, cells_b: Tensor, grid_width: int, radius: float) -> Tensor:
    """[A x B] bool: Chebyshev distance between the cells at most ``radius``."""
    ra, ca = cells_a // grid_width, cells_a % grid_width
    rb, cb = cells_b // grid_width, cells_b % grid_width
    d = torch.maximum((ra[:, None] - rb[None]).abs(), (ca[:, None] - cb[None]).abs())
    return d <= radius


def circle_loss(sim: Tensor, pos: Tensor, margin: float, gamma: float, adaptive: bool = True) -> Tensor:
    """sim [A x B] cosine similarities, pos [A x B] bool -> scalar, over rows and columns.

    logit_p = -gamma * a_p * (s - (1 - m)), logit_n = gamma * a_n * (s - m), with
    a_p = [1 + m - s]_+ and a_n = [s + m]_+ (detached) when adaptive, 1 otherwise;
    loss of a row = softplus(logsumexp(logit_n) + logsumexp(logit_p))."""
    if adaptive:
        a_p = (1 + margin - sim).clamp(min=0).detach()
        a_n = (sim + margin).clamp(min=0).detach()
    else:
        a_p = a_n = torch.ones_like(sim)
    neg_inf = torch.finfo(sim.dtype).min
    lp = torch.where(pos, -gamma * a_p * (sim - (1 - margin)), torch.full_like(sim, neg_inf))
    ln = torch.where(~pos, gamma * a_n * (sim - margin), torch.full_like(sim, neg_inf))

    def side(lp: Tensor, ln: Tensor, p: Tensor) -> Tensor:
        ok = p.any(1) & (~p).any(1)
        if not ok.any():
            return sim.sum() * 0
        return F.softplus(torch.logsumexp(lp[ok], 1) + torch.logsumexp(ln[ok], 1)).mean()

    return 0.5 * (side(lp, ln, pos) + side(lp.T, ln.T, pos.T))


def detection_loss(pix_scores: Tensor, pt_scores: Tensor, s: dict[str, Tensor]) -> Tensor:
    def m(x: Tensor) -> Tensor:
        return x.mean() if x.numel() else x.sum()

    return (
        m(1 - pix_scores[s["in_cells"]]) + m(pix_scores[s["out_cells"]]) + m(1 - pt_scores[s["in_points"]]) + m(pt_scores[s["out_points"]])
    )


def cell_centres(cells: Tensor, grid_width: int) -> Tensor:
    """Grid-pixel coordinates (u, v) = (col + 0.5, row + 0.5) of cells [J] -> [J x 2]."""
    return torch.stack([(cells % grid_width).double() + 0.5, (cells // grid_width).double() + 0.5], dim=-1)


def gumbel_correspondences(
    pix_desc: Tensor, pix_scores: Tensor, pt_desc: Tensor, pt_scores: Tensor, xyz: Tensor,
    cells: Tensor, cand: Tensor, tau: float, gen: torch.Generator,
) -> tuple[Tensor, Tensor]:
    """For each cell in ``cells`` [J], a candidate point of ``cand`` [Q] by a straight-through
    Gumbel-softmax over logits sim / tau: (3D points [J x 3], weights [J]); both carry the
    soft gradient to the descriptors and scores."""
    logits = (pix_desc[cells] @ pt_desc[cand].T) / tau  # [J x Q]
    u = torch.rand(logits.shape, generator=gen, dtype=logits.dtype).to(logits.device).clamp(1e-9, 1 - 1e-9)
    y_soft = torch.softmax(logits - torch.log(-torch.log(u)), dim=-1)
    y_hard = F.one_hot(y_soft.argmax(-1), y_soft.shape[-1]).to(y_soft.dtype)
    y = y_hard - y_soft.detach() + y_soft
    x = y @ xyz[cand]  # [J x 3]
    w = pix_scores[cells] * (y @ pt_scores[cand])
    return x, w


def pnp_scale(cfg: LossConfig, step: int) -> float:
    """The factor on the PnP losses' weights at optimiser step ``step`` (0 before
    ``pnp_start_step``, then a linear ramp over ``pnp_ramp_steps`` to 1)."""
    if step < cfg.pnp_start_step:
        return 0.0
    if cfg.pnp_ramp_steps <= 0:
        return 1.0
    return min(1.0, (step - cfg.pnp_start_step + 1) / cfg.pnp_ramp_steps)


def pair_loss(
    out: dict[str, Tensor], pair: dict[str, Tensor], cfg: LossConfig, gen: torch.Generator, pnp_weight: float = 1.0
) -> dict[str, Tensor]:
    """Losses of one pair. ``out``: the network's outputs; ``pair``: point_cell [N],
    cell_in_overlap [T], points [N x 3], grid_K [3 x 3], grid_width, y_gt [4]
    (yaw, t of cam_from_perturbed). ``pnp_weight`` scales the PnP losses' weights
    (``pnp_scale``); at 0 they are not computed."""
    gw = int(pair["grid_width"])
    s = sample_pair(pair["point_cell"], pair["cell_in_overlap"], cfg.num_in, cfg.num_out, gen)
    pix_d, pt_d = out["pixel_descriptors"], out["point_descriptors"]
    zero = pix_d.sum() * 0
    losses: dict[str, Tensor] = {}
    if s["in_points"].numel() >= 2:
        sim = pix_d[s["in_cells"]] @ pt_d[s["in_points"]].T
        pos = positives(s["in_cells"], s["in_cells"], gw, cfg.positive_radius_cells)
        losses["descriptor"] = circle_loss(sim, pos, cfg.margin, cfg.gamma, cfg.descriptor_loss == "adaptive")
    else:
        losses["descriptor"] = zero
    losses["detection"] = detection_loss(out["pixel_scores"], out["point_scores"], s)
    total = cfg.w_descriptor * losses["descriptor"] + cfg.w_detection * losses["detection"]
    if cfg.use_pnp and pnp_weight > 0 and s["in_points"].numel() >= 8:
        j = s["in_cells"][: cfg.pnp_correspondences]
        cand = torch.cat([s["in_points"], s["out_points"]])
        x, w = gumbel_correspondences(pix_d, out["pixel_scores"], pt_d, out["point_scores"], pair["points"], j, cand, cfg.gumbel_tau, gen)
        # Weights normalised to sum to ``pnp_weight_scale`` (EPro-PnP's global weight scale), so
        # the cost's scale does not depend on the number of correspondences.
        w = w / w.sum().clamp(min=1e-9) * cfg.pnp_weight_scale
        # The 4-DoF PnP is small (J x 4): it runs on the CPU whatever the device (the copies
        # are differentiable), and its losses come back to the device.
        dev = pix_d.device
        x, w = x.cpu(), w.cpu()
        uv = cell_centres(j.cpu(), gw)
        K = pair["grid_K"].double().cpu()
        if cfg.pnp_dof == 6:
            T_gt = torch.as_tensor(pair["cam_from_perturbed"], dtype=torch.float64)
            sol6 = pnp6.solve_pose(x, uv, w, K, cfg.huber_cells)
            losses["pnp_kl"] = pnp6.pose_kl_loss(x, uv, w, K, T_gt, cfg.huber_cells, cfg.is_rounds, cfg.is_samples, gen, sol6).to(dev)
            losses["pose"] = pnp6.gauss_newton_pose_loss(x, uv, w, K, T_gt, cfg.huber_cells, sol6).to(dev)
        else:
            y_gt = pair["y_gt"].cpu()
            sol = pnp4.solve_pose(x, uv, w, K, cfg.huber_cells)
            losses["pnp_kl"] = pnp4.pose_kl_loss(x, uv, w, K, y_gt, cfg.huber_cells, cfg.is_rounds, cfg.is_samples, gen, sol).to(dev)
            losses["pose"] = pnp4.gauss_newton_pose_loss(x, uv, w, K, y_gt, cfg.huber_cells, sol).to(dev)
        total = total + pnp_weight * (cfg.w_pnp_kl * losses["pnp_kl"] + cfg.w_pose * losses["pose"])
    losses["total"] = total
    return losses
