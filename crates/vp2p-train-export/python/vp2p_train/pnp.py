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

Shapes: ``x`` [J x 3] points (perturbed frame), ``uv`` [J x 2] grid pixels, ``w`` [J] weights,
``K`` [3 x 3]; a pose is ``y`` [4] = (yaw, tx, ty, tz) or a batch [S x 4].
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

_MIN_Z = 0.1
# Residual norms saturate smoothly at this many grid cells in the cost (``R tanh(r / R)``):
# a point behind the camera at the true pose (wrong match) costs a bounded amount instead of
# thousands of cells, so early, random correspondences do not drown the other losses.
SATURATION_CELLS = 64.0
# The pose loss's translation term is Huber beyond this (metres), for the same reason.
POSE_HUBER_M = 1.0


def rot_y(yaw: Tensor) -> Tensor:
    """[S] -> [S x 3 x 3], ``R = [[c, 0, s], [0, 1, 0], [-s, 0, c]]``."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, z, s, z, o, z, -s, z, c], dim=-1).reshape(-1, 3, 3)


def pose_from_matrix(T) -> Tensor:
    """(yaw, tx, ty, tz) of a 4x4 yaw-about-y transform."""
    T = torch.as_tensor(T, dtype=torch.float64)
    return torch.stack([torch.atan2(T[0, 2], T[0, 0]), T[0, 3], T[1, 3], T[2, 3]])


# The pieces below are shared with the 6-DoF form (``pnp6``): projection, its Jacobian, the
# saturated Huber cost, the IRLS system, the damped solve and the pose loss's terms.


def project(p: Tensor, K: Tensor) -> Tensor:
    """Camera-frame points [... x 3] -> grid pixels [... x 2] (depth clamped at ``_MIN_Z``)."""
    z = p[..., 2].clamp(min=_MIN_Z)
    return torch.stack([K[0, 0] * p[..., 0] / z + K[0, 2], K[1, 1] * p[..., 1] / z + K[1, 2]], dim=-1)


def projection_jacobian(p: Tensor, K: Tensor) -> Tensor:
    """d pixel / d p of camera-frame points p [J x 3]: [J x 2 x 3]."""
    z = p[:, 2].clamp(min=_MIN_Z)
    fx, fy = K[0, 0], K[1, 1]
    zero = torch.zeros_like(z)
    du = torch.stack([fx / z, zero, -fx * p[:, 0] / (z * z)], dim=-1)
    dv = torch.stack([zero, fy / z, -fy * p[:, 1] / (z * z)], dim=-1)
    return torch.stack([du, dv], dim=1)


def saturated_huber(r: Tensor, w: Tensor, delta: float) -> Tensor:
    """Weighted Huber cost of residual norms r [S x J], saturated at ``SATURATION_CELLS``: [S]."""
    r = SATURATION_CELLS * torch.tanh(r / SATURATION_CELLS)
    h = torch.where(r < delta, 0.5 * r * r, delta * (r - 0.5 * delta))
    return (h * w).sum(dim=-1)


def irls_system(r: Tensor, Jm: Tensor, w: Tensor, delta: float) -> tuple[Tensor, Tensor]:
    """IRLS-Huber Gauss-Newton system of residuals r [J x 2] with Jacobian Jm [J x 2 x D]:
    H [D x D], g [D] (H dy = -g)."""
    n = r.norm(dim=-1).clamp(min=1e-9)
    irls = w * torch.where(n < delta, torch.ones_like(n), delta / n)  # [J]
    H = torch.einsum("j,jai,jak->ik", irls, Jm, Jm)
    g = torch.einsum("j,jai,ja->i", irls, Jm, r)
    return H, g


def damped_step(H: Tensor, g: Tensor, damping: float) -> Tensor:
    """Levenberg-Marquardt step ``-(H + damping diag(H)) ^-1 g`` (any size)."""
    eye = torch.eye(H.shape[0], dtype=H.dtype, device=H.device)
    return -torch.linalg.solve(H + damping * (eye * H.diagonal().clamp(min=1e-6) + 1e-9 * eye), g)


def capped_step(step: Tensor, t_slice: slice) -> Tensor:
    """A near-singular system (a degenerate early solution) can step kilometres: the step
    scaled so its translation part is at most 5 m."""
    return step * torch.clamp(5.0 / (step[t_slice].detach().norm() + 1e-9), max=1.0)


def translation_term(dt: Tensor) -> Tensor:
    """``||dt||^2``, Huber beyond ``POSE_HUBER_M`` metres."""
    e2 = (dt * dt).sum()
    d = POSE_HUBER_M
    return torch.where(e2 < d * d, e2, 2 * d * torch.sqrt(e2 + 1e-12) - d * d)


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
def solve_pose(x: Tensor, uv: Tensor, w: Tensor, K: Tensor, delta: float = 1.0, yaw_steps: int = 36, iterations: int = 10) -> tuple[Tensor, Tensor]:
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


class MixtureProposal:
    """Importance-sampling proposal over pose coordinates: a Gaussian N(mean, cov) with weight
    ``1 - wide`` mixed with a wide component. Subclasses give the wide component
    (``_sample_wide``, ``_log_prob_wide``), the offset from the mean (``_offset``) and the map
    of samples back into the coordinate domain (``_wrap``)."""

    def __init__(self, mean: Tensor, cov: Tensor, wide: float, wide_sigma_m: float):
        self.mean, self.wide, self.sigma = mean, wide, wide_sigma_m
        self.chol = torch.linalg.cholesky(cov)
        self.cov_inv = torch.cholesky_inverse(self.chol)
        self.logdet = 2 * self.chol.diagonal().log().sum()

    def sample(self, n: int, gen: torch.Generator) -> Tensor:
        n_wide = int(round(n * self.wide))
        g = self.mean + torch.randn(n - n_wide, self.mean.numel(), dtype=torch.float64, generator=gen) @ self.chol.T
        return self._wrap(torch.cat([g, self._sample_wide(n_wide, gen)], dim=0))

    def log_prob(self, y: Tensor) -> Tensor:
        d = self._offset(y)
        lg = -0.5 * (d @ self.cov_inv * d).sum(-1) - 0.5 * self.logdet - 0.5 * self.mean.numel() * math.log(2 * math.pi)
        return torch.logaddexp(lg + math.log(1 - self.wide), self._log_prob_wide(y) + math.log(self.wide))

    def _translation_normal(self, n: int, gen: torch.Generator) -> Tensor:
        """Translations of the wide component: N(mean's translation, sigma^2 I) [n x 3]."""
        return self.mean[-3:] + self.sigma * torch.randn(n, 3, dtype=torch.float64, generator=gen)

    def _translation_log_prob(self, y: Tensor) -> Tensor:
        dt = y[:, -3:] - self.mean[-3:]
        return -0.5 * (dt * dt).sum(-1) / self.sigma**2 - 3 * math.log(self.sigma) - 1.5 * math.log(2 * math.pi)

    def _offset(self, y: Tensor) -> Tensor:
        return self.difference(y, self.mean)

    def difference(self, y: Tensor, ref: Tensor) -> Tensor:
        """``y - ref`` in the coordinates (angles wrapped where the subclass wraps them)."""
        return y - ref

    def _wrap(self, s: Tensor) -> Tensor:
        return s

    def _sample_wide(self, n: int, gen: torch.Generator) -> Tensor:
        raise NotImplementedError

    def _log_prob_wide(self, y: Tensor) -> Tensor:
        raise NotImplementedError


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


def amis_log_evidence(first: MixtureProposal, cost, rounds: int, samples: int, gen: torch.Generator, floor: Tensor) -> Tensor:
    """``log int exp(-cost(y)) dy`` by adaptive multiple importance sampling (AMIS): ``rounds``
    rounds of ``samples`` draws, each round from the previous round's proposal refitted to the
    importance-weighted draws so far (their weighted mean and covariance, ``floor`` added to
    the diagonal), every draw weighted by the balance heuristic over all the proposals.
    ``cost(ys, detached)``: the costs of the draws [S], detached from the network for the
    refits, differentiable for the estimate. Shared by the 4-DoF and 6-DoF KL losses."""
    props = [first]
    drawn = []
    for r in range(rounds):
        drawn.append(props[-1].sample(samples, gen))
        if r + 1 < rounds:
            ys = torch.cat(drawn)
            with torch.no_grad():
                a = torch.softmax(-cost(ys, True) - _mixture_log_prob(props, ys), 0)
                ref = ys[torch.argmax(a)]
                d = first.difference(ys, ref)
                mean = ref + (a[:, None] * d).sum(0)
                dc = d - (a[:, None] * d).sum(0)
                c = (a[:, None, None] * dc[:, :, None] * dc[:, None, :]).sum(0) + floor
            props.append(type(first)(mean, c, wide=first.wide, wide_sigma_m=first.sigma))
    ys = torch.cat(drawn)
    with torch.no_grad():
        logq = _mixture_log_prob(props, ys)
    return torch.logsumexp(-cost(ys, False) - logq, 0) - math.log(ys.shape[0])


def _mixture_log_prob(props: list[MixtureProposal], ys: Tensor) -> Tensor:
    """The balance heuristic: log of the equal-weight mixture of the proposals at ``ys``."""
    return torch.logsumexp(torch.stack([p.log_prob(ys) for p in props]), 0) - math.log(len(props))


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
