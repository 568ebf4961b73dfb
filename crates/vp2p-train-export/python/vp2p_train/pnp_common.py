"""The pieces the 4-DoF (``pnp4``) and 6-DoF (``pnp6``) PnP losses share: projection and its
Jacobian, the saturated Huber cost, the IRLS Gauss-Newton system, the damped and capped
steps, the pose loss's translation term, and the importance-sampling proposal and AMIS
evidence estimate of the KL losses.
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
