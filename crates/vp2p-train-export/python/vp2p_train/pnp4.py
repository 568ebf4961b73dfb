"""Differentiable 4-DoF PnP for the training losses: yaw about the camera y axis + translation,
the family of the protocol's mis-registration (``p_cam = R_y(yaw) p + t``).

- ``solve_pose``: detached solver. A grid over yaw, for each yaw the linear least-squares
  translation of the algebraic projection equations, the best by the robust cost, then
  Gauss-Newton (IRLS Huber) steps; returns the pose and the Gauss-Newton Hessian.
- ``pose_kl_loss``: EPro-PnP's KL divergence (Chen et al., CVPR 2022, eq. 7-9) in 4-DoF:
  ``cost(y_gt) + log int exp(-cost(y)) dy``, the integral by importance sampling (a few AMIS
  rounds, balance-heuristic weights) from a Gaussian around the solver's pose (covariance
  (J^T W J)^-1, inflated) mixed with a wide proposal (uniform yaw). Its gradient reaches the
  3D points and weights of the correspondences: ``d cost(y_gt) - E_p[d cost(y)]``.
- ``gauss_newton_pose_loss``: one differentiable Gauss-Newton step from the detached solution,
  then ``2 - 2 <q', q_gt>^2 + ||t' - t_gt||^2`` (the step carries the gradient).

The pieces shared with the 6-DoF form (``pnp6``) are in ``pnp_common``.

Shapes: ``x`` [J x 3] points (perturbed frame), ``uv`` [J x 2] grid pixels, ``w`` [J] weights,
``K`` [3 x 3]; a pose is ``y`` [4] = (yaw, tx, ty, tz) or a batch [S x 4].
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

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


def rot_y(yaw: Tensor) -> Tensor:
    """[S] -> [S x 3 x 3], ``R = [[c, 0, s], [0, 1, 0], [-s, 0, c]]``."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, z, s, z, o, z, -s, z, c], dim=-1).reshape(-1, 3, 3)


def pose_from_matrix(T) -> Tensor:
    """(yaw, tx, ty, tz) of a 4x4 yaw-about-y transform."""
    T = torch.as_tensor(T, dtype=torch.float64)
    return torch.stack([torch.atan2(T[0, 2], T[0, 0]), T[0, 3], T[1, 3], T[2, 3]])


def residuals(y: Tensor, x: Tensor, uv: Tensor, K: Tensor) -> Tensor:
    """Reprojection residuals: y [S x 4], x [J x 3], uv [J x 2] -> [S x J x 2] (grid pixels)."""
    return project(torch.einsum("sab,jb->sja", rot_y(y[:, 0]), x) + y[:, None, 1:4], K) - uv


def robust_cost(y: Tensor, x: Tensor, uv: Tensor, w: Tensor, K: Tensor, delta: float) -> Tensor:
    """Weighted Huber cost of the (saturated) residual norms: [S]."""
    return saturated_huber(residuals(y, x, uv, K).norm(dim=-1), w, delta)


def _jacobian(y: Tensor, x: Tensor, K: Tensor) -> Tensor:
    """d residual / d (yaw, t): y [4] -> [J x 2 x 4]."""
    c, s = torch.cos(y[0]), torch.sin(y[0])
    R = rot_y(y[:1])[0]
    dR = torch.stack([-s, 0 * s, c, 0 * s, 0 * s, 0 * s, -c, 0 * s, -s]).reshape(3, 3)
    dr_dp = projection_jacobian(x @ R.T + y[1:4], K)  # [J x 2 x 3]
    dp_dyaw = x @ dR.T  # [J x 3]
    return torch.cat([(dr_dp @ dp_dyaw.unsqueeze(-1)), dr_dp], dim=-1)  # [J x 2 x 4]


def _normal_equations(y: Tensor, x: Tensor, uv: Tensor, w: Tensor, K: Tensor, delta: float) -> tuple[Tensor, Tensor]:
    """IRLS-Huber Gauss-Newton system at y [4]: H [4 x 4], g [4] (H dy = -g)."""
    return irls_system(residuals(y[None], x, uv, K)[0], _jacobian(y, x, K), w, delta)


@torch.no_grad()
def solve_pose(
    x: Tensor, uv: Tensor, w: Tensor, K: Tensor, delta: float = 1.0, yaw_steps: int = 36, iterations: int = 10
) -> tuple[Tensor, Tensor]:
    """Detached 4-DoF pose of weighted correspondences: (y [4], Hessian [4 x 4])."""
    x, uv, w, K = (t.detach().double() for t in (x, uv, w, K))
    yaws = torch.arange(yaw_steps, dtype=torch.float64) * (2 * math.pi / yaw_steps) - math.pi
    R = rot_y(yaws)  # [Y x 3 x 3]
    q = torch.einsum("yab,jb->yja", R, x)  # [Y x J x 3]
    a = (uv[:, 0] - K[0, 2]) / K[0, 0]
    b = (uv[:, 1] - K[1, 2]) / K[1, 1]
    # tx - a tz = a qz - qx ; ty - b tz = b qz - qy
    one, zero = torch.ones_like(a), torch.zeros_like(a)
    A = torch.cat([torch.stack([one, zero, -a], -1), torch.stack([zero, one, -b], -1)], 0)  # [2J x 3]
    rhs = torch.cat([a * q[..., 2] - q[..., 0], b * q[..., 2] - q[..., 1]], dim=1)  # [Y x 2J]
    ww = torch.cat([w, w]) + 1e-9
    AtA = (A * ww[:, None]).T @ A + 1e-6 * torch.eye(3, dtype=A.dtype)
    t = torch.linalg.solve(AtA, ((A * ww[:, None]).T @ rhs.T)).T  # [Y x 3]
    cand = [torch.cat([yaws[:, None], t], dim=1)]
    # The algebraic solution ignores cheirality; also a grid over tz, with tx and ty in closed
    # form for each (yaw, tz): tx = mean_w(a (qz + tz) - qx), ty = mean_w(b (qz + tz) - qy).
    tzs = torch.linspace(-20.0, 30.0, 26, dtype=torch.float64)
    wn = w / w.sum().clamp(min=1e-12)
    qz = q[:, None, :, 2] + tzs[None, :, None]  # [Y x Z x J]
    tx = ((a * qz - q[:, None, :, 0]) * wn).sum(-1)
    ty = ((b * qz - q[:, None, :, 1]) * wn).sum(-1)
    grid = torch.stack([yaws[:, None].expand(-1, tzs.numel()), tx, ty, tzs[None].expand(yaw_steps, -1)], -1)
    cand.append(grid.reshape(-1, 4))
    cand = torch.cat(cand)
    costs = robust_cost(cand, x, uv, w, K, delta)
    y = cand[torch.argmin(costs)].clone()
    damping = 1e-3
    cost = robust_cost(y[None], x, uv, w, K, delta)[0]
    for _ in range(iterations):
        H, g = _normal_equations(y, x, uv, w, K, delta)
        step = damped_step(H, g, damping)
        y_new = y + step
        c_new = robust_cost(y_new[None], x, uv, w, K, delta)[0]
        if c_new < cost:
            y, cost, damping = y_new, c_new, max(damping * 0.3, 1e-6)
        else:
            damping *= 10.0
    y[0] = torch.remainder(y[0] + math.pi, 2 * math.pi) - math.pi
    H, _ = _normal_equations(y, x, uv, w, K, delta)
    return y, H


def _wrap(a: Tensor) -> Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


class _Proposal(MixtureProposal):
    """Over (yaw, t): the Gaussian's yaw wrapped; the wide component has a uniform yaw and an
    isotropic Gaussian translation."""

    def difference(self, y: Tensor, ref: Tensor) -> Tensor:
        d = y - ref
        d[:, 0] = _wrap(d[:, 0])
        return d

    def _wrap(self, s: Tensor) -> Tensor:
        s[:, 0] = _wrap(s[:, 0])
        return s

    def _sample_wide(self, n: int, gen: torch.Generator) -> Tensor:
        yaw = (torch.rand(n, 1, dtype=torch.float64, generator=gen) * 2 - 1) * math.pi
        return torch.cat([yaw, self._translation_normal(n, gen)], dim=1)

    def _log_prob_wide(self, y: Tensor) -> Tensor:
        return -math.log(2 * math.pi) + self._translation_log_prob(y)


def pose_kl_loss(
    x: Tensor,
    uv: Tensor,
    w: Tensor,
    K: Tensor,
    y_gt: Tensor,
    delta: float = 1.0,
    rounds: int = 2,
    samples: int = 128,
    generator: torch.Generator | None = None,
    solution: tuple[Tensor, Tensor] | None = None,
) -> Tensor:
    """EPro-PnP KL loss in 4-DoF (differentiable in ``x`` and ``w``): a scalar."""
    gen = generator if generator is not None else torch.Generator().manual_seed(0)
    y_hat, H = solution if solution is not None else solve_pose(x, uv, w, K, delta)
    cov = torch.linalg.pinv(H + 1e-6 * torch.eye(4, dtype=H.dtype))
    cov = 0.5 * (cov + cov.T) * 4.0 + torch.diag(torch.tensor([0.05**2, 0.2**2, 0.2**2, 0.2**2], dtype=torch.float64))
    xd, uvd, wd, Kd = x.double(), uv.double(), w.double(), K.double()

    def cost(ys: Tensor, detached: bool) -> Tensor:
        return robust_cost(ys, xd.detach() if detached else xd, uvd, wd.detach() if detached else wd, Kd, delta)

    floor = torch.diag(torch.tensor([0.02**2, 0.1**2, 0.1**2, 0.1**2], dtype=torch.float64))
    log_z = amis_log_evidence(_Proposal(y_hat, cov, wide=0.25, wide_sigma_m=5.0), cost, rounds, samples, gen, floor)
    cost_gt = robust_cost(y_gt.double()[None], xd, uvd, wd, Kd, delta)[0]
    return (cost_gt + log_z).float()


def gauss_newton_pose_loss(
    x: Tensor, uv: Tensor, w: Tensor, K: Tensor, y_gt: Tensor, delta: float = 1.0, solution: tuple[Tensor, Tensor] | None = None
) -> Tensor:
    """One differentiable Gauss-Newton step from the detached solution, then
    ``2 - 2 <q', q_gt>^2 + ||t' - t_gt||^2`` (for yaw-only rotations
    ``<q', q_gt> = cos((yaw' - yaw_gt) / 2)``), the translation term Huber beyond
    ``POSE_HUBER_M`` (a solution tens of metres off would otherwise dominate every loss)."""
    y_hat, _ = solution if solution is not None else solve_pose(x, uv, w, K, delta)
    H, g = _normal_equations(y_hat, x.double(), uv.double(), w.double(), K.double(), delta)
    y = y_hat + capped_step(damped_step(H, g, 1e-3), slice(1, 4))
    dq = torch.cos(0.5 * (y[0] - y_gt[0]))
    return (2 - 2 * dq * dq + translation_term(y[1:] - y_gt[1:])).float()
