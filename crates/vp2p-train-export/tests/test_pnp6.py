"""The 6-DoF PnP losses: the solver recovers a general pose, the KL loss is finite and lower
for right correspondences, and its gradient reaches the descriptors."""

import math

import torch
import torch.nn.functional as F

from vp2p_train import pnp6
from vp2p_train.losses import gumbel_correspondences


def _scene6(n=80, seed=0, w=(0.05, 0.7, -0.04), t=(1.0, 0.2, 3.0)):
    """Camera-frame points in front of the camera, their pixels, and the perturbed-frame
    points x with ``cam = R x + t`` for a rotation off the y axis."""
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[180.0, 0, 64], [0, 180.0, 20], [0, 0, 1]], dtype=torch.float64)
    R = pnp6.exp_so3(torch.tensor([w], dtype=torch.float64))[0]
    tt = torch.tensor(t, dtype=torch.float64)
    cam = torch.stack([torch.rand(n, generator=g, dtype=torch.float64) * 16 - 8,
                       torch.rand(n, generator=g, dtype=torch.float64) * 3 - 1.5,
                       torch.rand(n, generator=g, dtype=torch.float64) * 20 + 5], 1)
    x = (cam - tt) @ R
    uv = torch.stack([K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2], K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]], 1)
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3], T[:3, 3] = R, tt
    return x, uv, K, T


def test_exp_and_log_are_inverse():
    g = torch.Generator().manual_seed(1)
    for _ in range(20):
        w = torch.randn(3, generator=g, dtype=torch.float64)
        w = w / w.norm() * float(torch.rand(1, generator=g)) * 3.1
        R = pnp6.exp_so3(w[None])[0]
        assert torch.allclose(R @ R.T, torch.eye(3, dtype=torch.float64), atol=1e-12)
        assert torch.allclose(pnp6.log_so3(R), w, atol=1e-7)


def test_solver_recovers_a_general_pose():
    x, uv, K, T = _scene6()
    w = torch.full((x.shape[0],), 0.1, dtype=torch.float64)
    R, t, H = pnp6.solve_pose(x, uv, w, K)
    assert torch.allclose(R, T[:3, :3], atol=1e-6) and torch.allclose(t, T[:3, 3], atol=1e-5)
    assert torch.linalg.eigvalsh(H).min() > 0
    assert float(pnp6.gauss_newton_pose_loss(x, uv, w, K, T)) < 1e-8


def test_kl_loss6_finite_and_lower_for_right_correspondences():
    x, uv, K, T = _scene6(seed=3)
    w = torch.full((x.shape[0],), 10.0 / x.shape[0], dtype=torch.float64)
    right = pnp6.pose_kl_loss(x, uv, w, K, T)
    g = torch.Generator().manual_seed(4)
    wrong = pnp6.pose_kl_loss(x[torch.randperm(x.shape[0], generator=g)], uv, w, K, T)
    assert math.isfinite(float(right)) and math.isfinite(float(wrong))
    assert right < wrong


def test_pnp6_gradient_reaches_descriptors():
    x, uv, K, T = _scene6(n=60, seed=5)
    n = x.shape[0]
    gd = torch.Generator().manual_seed(6)
    a = F.normalize(torch.randn(n, 32, generator=gd), dim=1)
    pix = a.clone().requires_grad_(True)
    pt = F.normalize(a + 0.3 * torch.randn(n, 32, generator=gd), dim=1).requires_grad_(True)
    idx = torch.arange(n)
    xs, w = gumbel_correspondences(pix, torch.full((n,), 0.9), pt, torch.full((n,), 0.9), x.float(), idx, idx, 0.1,
                                   torch.Generator().manual_seed(0))
    w = w / w.sum() * 10.0
    loss = pnp6.pose_kl_loss(xs, uv, w, K, T) + pnp6.gauss_newton_pose_loss(xs, uv, w, K, T)
    loss.backward()
    assert torch.isfinite(loss)
    assert pix.grad is not None and pix.grad.abs().sum() > 0
    assert pt.grad is not None and pt.grad.abs().sum() > 0


def test_pair_loss_in_6dof(tiny_pair):
    from vp2p_train.config import make_config
    from vp2p_train.data import to_tensors
    from vp2p_train.fit import train_step
    from vp2p_train.model import build_model

    cfg = make_config({"seed": 1, "preset": "tiny", "loss": {"pnp_dof": 6}})
    net = build_model(cfg)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
    losses = train_step(net, opt, [to_tensors(tiny_pair)], cfg, torch.Generator().manual_seed(0), torch.device("cpu"))
    assert math.isfinite(losses["total"]) and math.isfinite(losses["pnp_kl"]) and math.isfinite(losses["pose"])
