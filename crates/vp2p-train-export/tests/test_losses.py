"""Each loss on toy inputs: finite, right sign; the PnP losses send gradient to descriptors."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from vp2p_train import pnp4
from vp2p_train.config import LossConfig
from vp2p_train.losses import circle_loss, detection_loss, gumbel_correspondences, pair_loss, positives


def _descs(n, d=64, noise=0.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    a = F.normalize(torch.randn(n, d, generator=g), dim=1)
    b = F.normalize(a + noise * torch.randn(n, d, generator=g), dim=1)
    return a, b


def test_positives_within_one_cell():
    cells = torch.tensor([0, 1, 129, 3])  # grid width 128: (0,0), (0,1), (1,1), (0,3)
    pos = positives(cells, cells, 128, 1.0)
    assert pos[0, 1] and pos[0, 2] and not pos[0, 3] and pos.diagonal().all()


def test_circle_loss_prefers_matching_descriptors():
    i = torch.arange(64)
    cells = (2 * (i // 32)) * 128 + 3 * (i % 32)  # no two cells adjacent: positives = diagonal
    pos = positives(cells, cells, 128, 1.0)
    assert pos.sum() == 64
    a, b = _descs(64, noise=0.05)
    good = circle_loss(a @ b.T, pos, 0.25, 32.0)
    _, r = _descs(64, seed=1)
    bad = circle_loss(a @ r.T, pos, 0.25, 32.0)
    assert torch.isfinite(good) and torch.isfinite(bad) and good >= 0
    assert good < 0.5 * bad
    uniform = circle_loss(a @ r.T, pos, 0.25, 32.0, adaptive=False)
    assert torch.isfinite(uniform) and uniform > circle_loss(a @ b.T, pos, 0.25, 32.0, adaptive=False)


def test_detection_loss_sign():
    s = {"in_cells": torch.tensor([0, 1]), "out_cells": torch.tensor([2, 3]),
         "in_points": torch.tensor([0]), "out_points": torch.tensor([1])}
    right = detection_loss(torch.tensor([1.0, 1.0, 0.0, 0.0]), torch.tensor([1.0, 0.0]), s)
    wrong = detection_loss(torch.tensor([0.0, 0.0, 1.0, 1.0]), torch.tensor([0.0, 1.0]), s)
    assert right == 0 and wrong == 4


def _scene(n=80, seed=0, yaw=0.7, t=(1.0, 0.2, 3.0)):
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[180.0, 0, 64], [0, 180.0, 20], [0, 0, 1]], dtype=torch.float64)
    y_gt = torch.tensor([yaw, *t], dtype=torch.float64)
    cam = torch.stack([torch.rand(n, generator=g, dtype=torch.float64) * 16 - 8,
                       torch.rand(n, generator=g, dtype=torch.float64) * 3 - 1.5,
                       torch.rand(n, generator=g, dtype=torch.float64) * 20 + 5], 1)
    R = pnp4.rot_y(y_gt[:1])[0]
    x = (cam - y_gt[1:]) @ R  # perturbed-frame points: cam = R x + t
    uv = torch.stack([K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2], K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]], 1)
    return x, uv, K, y_gt


def test_solver_recovers_the_pose():
    x, uv, K, y_gt = _scene()
    w = torch.full((x.shape[0],), 0.1, dtype=torch.float64)
    y, H = pnp4.solve_pose(x, uv, w, K)
    assert torch.allclose(y, y_gt, atol=1e-6)
    assert torch.linalg.eigvalsh(H).min() > 0
    assert float(pnp4.gauss_newton_pose_loss(x, uv, w, K, y_gt)) < 1e-8


def test_kl_loss_finite_and_lower_for_right_correspondences():
    x, uv, K, y_gt = _scene(seed=3)
    w = torch.full((x.shape[0],), 10.0 / x.shape[0], dtype=torch.float64)
    right = pnp4.pose_kl_loss(x, uv, w, K, y_gt)
    g = torch.Generator().manual_seed(4)
    wrong = pnp4.pose_kl_loss(x[torch.randperm(x.shape[0], generator=g)], uv, w, K, y_gt)
    assert math.isfinite(float(right)) and math.isfinite(float(wrong))
    assert right < wrong


def test_pnp_loss_gradient_reaches_descriptors():
    x, uv, K, y_gt = _scene(n=60, seed=5)
    n = x.shape[0]
    pix, pt = _descs(n, noise=0.3, seed=6)
    pix = pix.clone().requires_grad_(True)
    pt = pt.clone().requires_grad_(True)
    cells = torch.arange(n)
    cand = torch.arange(n)
    gen = torch.Generator().manual_seed(0)
    scores_pix, scores_pt = torch.full((n,), 0.9), torch.full((n,), 0.9)
    xs, w = gumbel_correspondences(pix, scores_pix, pt, scores_pt, x.float(), cells, cand, 0.1, gen)
    w = w / w.sum() * 10.0
    loss = pnp4.pose_kl_loss(xs, uv, w, K, y_gt) + pnp4.gauss_newton_pose_loss(xs, uv, w, K, y_gt)
    loss.backward()
    assert torch.isfinite(loss)
    assert pix.grad is not None and pix.grad.abs().sum() > 0
    assert pt.grad is not None and pt.grad.abs().sum() > 0


def test_pair_loss_on_the_network(tiny_cfg, tiny_pair):
    from vp2p_train.data import to_tensors
    from vp2p_train.model import build_model

    t = to_tensors(tiny_pair)
    net = build_model(tiny_cfg)
    out = net(t["image"], t["point_features"], t["plan"])
    losses = pair_loss(out, t, LossConfig(num_in=64, num_out=64, pnp_correspondences=32, is_samples=32), torch.Generator().manual_seed(0))
    for k in ("descriptor", "detection", "pnp_kl", "pose", "total"):
        assert torch.isfinite(losses[k]), k
    losses["pnp_kl"].backward()
    g = [p.grad for p in net.point_desc.parameters() if p.grad is not None]
    assert g and sum(float(x.abs().sum()) for x in g) > 0
    assert np.isfinite(float(losses["total"].detach()))


@pytest.mark.parametrize(
    "ablation",
    [{"model": {"use_voxel_branch": False}}, {"model": {"use_point_branch": False}},
     {"loss": {"descriptor_loss": "contrastive"}}, {"loss": {"use_pnp": False}}],
)
def test_ablations_train(ablation, tiny_pair):
    from vp2p_train.config import make_config
    from vp2p_train.data import to_tensors
    from vp2p_train.fit import train_step
    from vp2p_train.model import build_model

    cfg = make_config({"seed": 1, "preset": "tiny", **ablation})
    net = build_model(cfg)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
    losses = train_step(net, opt, [to_tensors(tiny_pair)], cfg, torch.Generator().manual_seed(0), torch.device("cpu"))
    assert np.isfinite(losses["total"])
    assert ("pnp_kl" in losses) == cfg.loss.use_pnp


def test_pnp_warm_up_schedule(tiny_pair):
    from vp2p_train.config import make_config
    from vp2p_train.data import to_tensors
    from vp2p_train.fit import train_step
    from vp2p_train.losses import pnp_scale
    from vp2p_train.model import build_model

    cfg = make_config({"seed": 1, "preset": "tiny", "loss": {"pnp_start_step": 10, "pnp_ramp_steps": 4}})
    assert [pnp_scale(cfg.loss, s) for s in (0, 9, 10, 11, 13, 100)] == [0.0, 0.0, 0.25, 0.5, 1.0, 1.0]
    assert pnp_scale(make_config({"seed": 1, "preset": "tiny"}).loss, 0) == 1.0
    net = build_model(cfg)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
    pair = to_tensors(tiny_pair)
    # Before the start the PnP losses are not computed; from it on they are.
    before = train_step(net, opt, [pair], cfg, torch.Generator().manual_seed(0), torch.device("cpu"), step=3)
    after = train_step(net, opt, [pair], cfg, torch.Generator().manual_seed(0), torch.device("cpu"), step=12)
    assert "pnp_kl" not in before and "pnp_kl" in after
    assert np.isfinite(before["total"]) and np.isfinite(after["total"])


def test_match_top1_counts_points_whose_nearest_pixel_is_at_their_projection():
    from vp2p_train.validation import match_top1

    w, h = 8, 4  # a grid of 32 cells, one descriptor each
    pix = F.normalize(torch.randn(w * h, 16, generator=torch.Generator().manual_seed(1)), dim=1)
    cells = torch.tensor([0, 5, 9, 31, -1, -1])  # four points in the image, two outside
    item = {"point_cell": cells, "grid_width": w}
    pts = torch.zeros(6, 16)
    pts[:4] = pix[cells[:4]]  # each at its own cell's descriptor
    assert match_top1({"pixel_descriptors": pix, "point_descriptors": pts}, item, 1.0) == 1.0
    # One point matched to a cell 1 away (within the radius), one to a cell 3 away (not).
    pts[1], pts[2] = pix[6], pix[12]
    assert match_top1({"pixel_descriptors": pix, "point_descriptors": pts}, item, 1.0) == 0.75
    assert match_top1({"pixel_descriptors": pix, "point_descriptors": pts}, item, 0.0) == 0.5
    none = {"point_cell": torch.tensor([-1, -1]), "grid_width": w}
    assert math.isnan(match_top1({"pixel_descriptors": pix, "point_descriptors": pts[:2]}, none, 1.0))
