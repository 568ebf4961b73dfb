"""Differentiable 6-DoF PnP for the training losses (the general pose; ``pnp4`` has the 4-DoF
form that matches the protocol's yaw + planar perturbation, ``pnp_common`` the pieces both
share).

A pose is parametrised around a reference ``(R_ref, t_ref)`` by ``y = (w, t)`` [6]:
``p_cam = exp([w]x) R_ref p + t`` (left perturbation, ``w`` an axis-angle vector, |w| < pi).

- ``solve_pose``: detached solver. Starts from the 4-DoF solution (``pnp4.solve_pose``: yaw
  grid + closed-form translation + Gauss-Newton), then Levenberg-Marquardt on all six degrees
  of freedom (IRLS Huber, the reference moved to the solution after every accepted step);
  returns ``(R, t, H)`` with ``H`` the Gauss-Newton Hessian in the (w, t) coordinates at the
  solution.
- ``pose_kl_loss``: EPro-PnP's KL divergence (Chen et al., CVPR 2022, eq. 7-9) in 6-DoF:
  ``cost(y_gt) + log int exp(-cost(y)) dy`` over the (w, t) coordinates around the solution,
  by importance sampling (AMIS rounds, balance-heuristic weights) from a Gaussian with the
  inflated inverse Hessian as covariance, mixed with a wide proposal (w uniform in the ball of
  radius pi, translation Gaussian of 5 m). The measure is Lebesgue in (w, t), not the Haar
  measure of SO(3): they differ by a Jacobian that is ~1 near the solution, where the mass is.
- ``gauss_newton_pose_loss``: one differentiable Gauss-Newton step from the detached
  solution, then ``(1 - cos angle(R' R_gt^T)) + huber(||t' - t_gt||^2)`` (the quaternion form
  ``2 - 2 <q', q_gt>^2`` of the same quantity).

Shapes: ``x`` [J x 3] points, ``uv`` [J x 2] grid pixels, ``w`` [J] weights, ``K`` [3 x 3].
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from . import pnp4
from .pnp_common import (
    MixtureProposal,
    amis_log_evidence,
    capped_step,
    damped_step,
    irls_system,
    project,
    projection_jacobian,
    saturated_huber,
    translation_term,
)


def skew(v: Tensor) -> Tensor:
    """[... x 3] -> [... x 3 x 3] cross-product matrices."""
    z = torch.zeros_like(v[..., 0])
    return torch.stack([z, -v[..., 2], v[..., 1], v[..., 2], z, -v[..., 0], -v[..., 1], v[..., 0], z], dim=-1).reshape(*v.shape[:-1], 3, 3)


def exp_so3(w: Tensor) -> Tensor:
    """Rodrigues: [S x 3] axis-angle -> [S x 3 x 3] (smooth at 0)."""
    th2 = (w * w).sum(-1, keepdim=True)[..., None]  # [S x 1 x 1]
    th = th2.clamp(min=1e-12).sqrt()
    small = th2 < 1e-8
    a = torch.where(small, 1 - th2 / 6, torch.sin(th) / th)
    b = torch.where(small, 0.5 - th2 / 24, (1 - torch.cos(th)) / th2.clamp(min=1e-12))
    K = skew(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(K)
    return eye + a * K + b * (K @ K)


def log_so3(R: Tensor) -> Tensor:
    """[3 x 3] rotation -> [3] axis-angle (angle in [0, pi])."""
    c = ((R.trace() - 1) / 2).clamp(-1.0, 1.0)
    th = torch.arccos(c)
    v = torch.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-6:
        return 0.5 * v
    if th > math.pi - 1e-4:
        # Near pi: the axis from the symmetric part.
        M = (R + R.T) / 2 - c * torch.eye(3, dtype=R.dtype)
        axis = M[torch.argmax(M.diagonal())]
        axis = axis / axis.norm().clamp(min=1e-12)
        if (axis * v).sum() < 0:
            axis = -axis
        return th * axis
    return th / (2 * torch.sin(th)) * v


def residuals(y: Tensor, R_ref: Tensor, x: Tensor, uv: Tensor, K: Tensor) -> Tensor:
    """y [S x 6] around R_ref [3 x 3], x [J x 3], uv [J x 2] -> [S x J x 2] grid pixels."""
    R = exp_so3(y[:, :3]) @ R_ref  # [S x 3 x 3]
    return project(torch.einsum("sab,jb->sja", R, x) + y[:, None, 3:6], K) - uv


def robust_cost(y: Tensor, R_ref: Tensor, x: Tensor, uv: Tensor, w: Tensor, K: Tensor, delta: float) -> Tensor:
    """Weighted Huber cost of the saturated residual norms (as ``pnp4.robust_cost``): [S]."""
    return saturated_huber(residuals(y, R_ref, x, uv, K).norm(dim=-1), w, delta)


def _normal_equations(R: Tensor, t: Tensor, x: Tensor, uv: Tensor, w: Tensor, K: Tensor, delta: float) -> tuple[Tensor, Tensor]:
    """IRLS-Huber Gauss-Newton system at (R, t) in the (w, t) coordinates: H [6 x 6], g [6]."""
    q = x @ R.T  # [J x 3]
    p = q + t
    dr_dp = projection_jacobian(p, K)  # [J x 2 x 3]
    dp_dw = -skew(q)  # d(exp(w) q)/dw at 0
    Jm = torch.cat([dr_dp @ dp_dw, dr_dp], dim=-1)  # [J x 2 x 6]
    return irls_system(project(p, K) - uv, Jm, w, delta)


@torch.no_grad()
def solve_pose(x: Tensor, uv: Tensor, w: Tensor, K: Tensor, delta: float = 1.0, iterations: int = 12) -> tuple[Tensor, Tensor, Tensor]:
    """Detached 6-DoF pose of weighted correspondences: (R [3 x 3], t [3], H [6 x 6])."""
    x, uv, w, K = (a.detach().double() for a in (x, uv, w, K))
    y4, _ = pnp4.solve_pose(x, uv, w, K, delta)
    R, t = pnp4.rot_y(y4[:1])[0], y4[1:].clone()
    zero6 = torch.zeros(1, 6, dtype=torch.float64)

    def cost_at(R_: Tensor, t_: Tensor) -> Tensor:
        y = zero6.clone()
        y[0, 3:] = t_
        return robust_cost(y, R_, x, uv, w, K, delta)[0]

    cost, damping = cost_at(R, t), 1e-3
    for _ in range(iterations):
        H, g = _normal_equations(R, t, x, uv, w, K, delta)
        s = damped_step(H, g, damping)
        R_new = exp_so3(s[None, :3])[0] @ R
        t_new = t + s[3:]
        c_new = cost_at(R_new, t_new)
        if c_new < cost:
            R, t, cost, damping = R_new, t_new, c_new, max(damping * 0.3, 1e-6)
        else:
            damping *= 10.0
    H, _ = _normal_equations(R, t, x, uv, w, K, delta)
    return R, t, H


def _wrap_ball(w: Tensor) -> Tensor:
    """Axis-angle vectors with |w| > pi mapped to the equivalent rotation with |w| <= pi."""
    th = w.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    over = th > math.pi
    return torch.where(over, w / th * (th - 2 * math.pi), w)


class _Proposal(MixtureProposal):
    """Over (w, t): the wide component has w uniform in the ball of radius pi and a Gaussian
    translation of ``wide_sigma_m``."""

    def _wrap(self, s: Tensor) -> Tensor:
        s[:, :3] = _wrap_ball(s[:, :3])
        return s

    def _sample_wide(self, n: int, gen: torch.Generator) -> Tensor:
        d = torch.randn(n, 3, dtype=torch.float64, generator=gen)
        d = d / d.norm(dim=-1, keepdim=True).clamp(min=1e-12)
        rad = math.pi * torch.rand(n, 1, dtype=torch.float64, generator=gen) ** (1 / 3)
        return torch.cat([d * rad, self._translation_normal(n, gen)], dim=1)

    def _log_prob_wide(self, y: Tensor) -> Tensor:
        inside = y[:, :3].norm(dim=-1) <= math.pi + 1e-9
        log_ball = -math.log(4.0 / 3.0 * math.pi**4)
        lt = self._translation_log_prob(y)
        return torch.where(inside, torch.full_like(lt, log_ball), torch.full_like(lt, -1e30)) + lt


def pose_kl_loss(
    x: Tensor,
    uv: Tensor,
    w: Tensor,
    K: Tensor,
    cam_from_perturbed_gt: Tensor,
    delta: float = 1.0,
    rounds: int = 2,
    samples: int = 128,
    generator: torch.Generator | None = None,
    solution: tuple[Tensor, Tensor, Tensor] | None = None,
) -> Tensor:
    """EPro-PnP KL loss in 6-DoF (differentiable in ``x`` and ``w``); the ground truth as a
    4x4 ``cam_from_perturbed``: a scalar."""
    gen = generator if generator is not None else torch.Generator().manual_seed(0)
    R_hat, t_hat, H = solution if solution is not None else solve_pose(x, uv, w, K, delta)
    T = torch.as_tensor(cam_from_perturbed_gt, dtype=torch.float64)
    y_gt = torch.cat([log_so3(T[:3, :3] @ R_hat.T), T[:3, 3]])
    cov = torch.linalg.pinv(H + 1e-6 * torch.eye(6, dtype=H.dtype))
    cov = 0.5 * (cov + cov.T) * 4.0 + torch.diag(torch.tensor([0.03**2] * 3 + [0.2**2] * 3, dtype=torch.float64))
    mean0 = torch.cat([torch.zeros(3, dtype=torch.float64), t_hat])
    xd, uvd, wd, Kd = x.double(), uv.double(), w.double(), K.double()

    def cost(ys: Tensor, detached: bool) -> Tensor:
        return robust_cost(ys, R_hat, xd.detach() if detached else xd, uvd, wd.detach() if detached else wd, Kd, delta)

    floor = torch.diag(torch.tensor([0.01**2] * 3 + [0.1**2] * 3, dtype=torch.float64))
    log_z = amis_log_evidence(_Proposal(mean0, cov, wide=0.25, wide_sigma_m=5.0), cost, rounds, samples, gen, floor)
    cost_gt = robust_cost(y_gt[None], R_hat, xd, uvd, wd, Kd, delta)[0]
    return (cost_gt + log_z).float()


def gauss_newton_pose_loss(
    x: Tensor, uv: Tensor, w: Tensor, K: Tensor, cam_from_perturbed_gt: Tensor, delta: float = 1.0,
    solution: tuple[Tensor, Tensor, Tensor] | None = None,
) -> Tensor:
    """One differentiable Gauss-Newton step from the detached solution, then
    ``(1 - cos angle) + huber(||t' - t_gt||^2)``."""
    R_hat, t_hat, _ = solution if solution is not None else solve_pose(x, uv, w, K, delta)
    H, g = _normal_equations(R_hat, t_hat, x.double(), uv.double(), w.double(), K.double(), delta)
    s = capped_step(damped_step(H, g, 1e-3), slice(3, 6))
    R = exp_so3(s[None, :3])[0] @ R_hat
    t = t_hat + s[3:]
    T = torch.as_tensor(cam_from_perturbed_gt, dtype=torch.float64)
    cos_angle = ((R @ T[:3, :3].T).trace() - 1) / 2
    return ((1 - cos_angle) + translation_term(t - T[:3, 3])).float()
