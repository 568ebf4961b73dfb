"""Sparse 3D operators over a GeometryPlan: gathers and matrix products (and a scatter-add for
the point-to-voxel mean), nothing else, so they train on a CPU and export to plain ONNX
(Gather, MatMul, CumSum; no scatter in the graph).

Conventions of the plan (vp2p-core ``plan`` module docs, plan version 1):
- ``v{l}_neighbors`` ``[V_l x 27]``: the voxel at offset ``k = (dx+1)*9 + (dy+1)*3 + (dz+1)``
  of each voxel (sentinel ``V_l``); a submanifold convolution is ``out[o] = sum_k W_k^T
  in[neighbors[o][k]]`` (the kernel maps ``v{l}_kmap_*`` list the same pairs, sorted by offset);
- ``down{l}_children`` ``[V_{l+1} x 8]``: the level-``l`` voxel in each child slot (sentinel
  ``V_l``);
- ``down{l}_parent/slot`` ``[V_l]``: the level-``l+1`` voxel of each level-``l`` voxel and its
  child slot ``(x&1)*4 + (y&1)*2 + (z&1)``;
- sentinels: the index ``V`` (one past the end) means "none": gathers append one zero row.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


def gather_rows(x: Tensor, index: Tensor) -> Tensor:
    """``x`` [V x C] at ``index`` (any shape) -> [*index.shape x C]. ``index_select`` rather
    than advanced indexing: its backward is an index-add, several times faster on a CPU than
    the accumulate-put of ``x[index]`` (both export as ONNX Gather)."""
    return x.index_select(0, index.reshape(-1)).reshape(*index.shape, x.shape[-1])


def num_voxels(plan: dict[str, Tensor], level: int) -> Tensor:
    """``V_l``: the length of ``v{l}_segment_offsets`` minus one (a traced size when
    exporting, so the voxel count stays dynamic in the graph)."""
    return plan[f"v{level}_segment_offsets"].shape[0] - 1


def scatter_mean(src: Tensor, index: Tensor, num_rows) -> Tensor:
    """Mean of the rows of ``src`` [M x C] falling on each of ``num_rows`` rows (0 where none)."""
    total = torch.zeros((num_rows, src.shape[1]), dtype=src.dtype, device=src.device)
    total = total.scatter_add(0, index.unsqueeze(1).expand(-1, src.shape[1]), src)
    count = torch.zeros((num_rows, 1), dtype=src.dtype, device=src.device)
    count = count.scatter_add(0, index.unsqueeze(1), torch.ones_like(src[:, :1]))
    return total / count.clamp(min=1.0)


def segment_mean(src: Tensor, order: Tensor, offsets: Tensor) -> Tensor:
    """Mean of the rows of ``src`` [M x C] per voxel from the plan's sorted segments:
    ``v{l}_point_order`` [M] (the points sorted by voxel) and ``v{l}_segment_offsets`` [V + 1]
    -> [V x C] (0 for an empty segment). Gathers and a cumulative sum (in float64, so the
    differences of large running sums stay exact to float32), no scatter: the same values as
    ``scatter_mean`` over ``v{l}_point_index``."""
    s = gather_rows(src, order).double()
    cs = torch.cat([s.new_zeros((1, s.shape[1])), s.cumsum(0)], dim=0)  # [M + 1 x C]
    sums = gather_rows(cs, offsets[1:]) - gather_rows(cs, offsets[:-1])
    count = (offsets[1:] - offsets[:-1]).clamp(min=1).to(s.dtype).unsqueeze(1)
    return (sums / count).to(src.dtype)


def gather_with_sentinel(feats: Tensor, index: Tensor) -> Tensor:
    """``feats`` [V x C] gathered at ``index`` (any shape, values in ``0..=V``, ``V`` = none)
    -> [*index.shape x C], the sentinel row being zeros."""
    padded = torch.cat([feats, feats.new_zeros((1, feats.shape[1]))], dim=0)
    return gather_rows(padded, index)


def trilinear_devoxelize(feats: Tensor, index: Tensor, weight: Tensor) -> Tensor:
    """Voxel features [V x C] at the points: ``v{l}_trilinear_index`` [N x 8] (sentinel V) and
    ``v{l}_trilinear_weight`` [N x 8] -> [N x C] (differentiable in ``feats``)."""
    return (gather_with_sentinel(feats, index) * weight.unsqueeze(-1)).sum(dim=1)


class SubmanifoldConv3d(nn.Module):
    """3x3x3 submanifold sparse convolution: ``out[o] = sum_k W_k^T in[neighbors[o][k]]``.

    ``weight`` [27 x Cin x Cout], offset ``k`` as in the plan. Two evaluations of the same sum:
    - training (``kmap`` given, not exporting): over the kernel-map pairs, one gather, product
      and index-add per offset (only the existing pairs: the fastest form for backward);
    - ONNX export (``torch.onnx.is_in_onnx_export()``, or no kernel maps): the inputs of every
      voxel's 27 neighbours (sentinel rows zeros) gathered into one [V x 27*Cin] matrix and
      multiplied once by the weights as [27*Cin x Cout] (one Gather and one MatMul in the
      graph, no ScatterElements, which ONNX Runtime runs element by element).
    """

    def __init__(self, c_in: int, c_out: int, bias: bool = False):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(27, c_in, c_out) * (2.0 / (27 * c_in)) ** 0.5)
        self.bias = nn.Parameter(torch.zeros(c_out)) if bias else None

    def forward(self, x: Tensor, neighbors: Tensor, kmap: tuple[Tensor, Tensor, Tensor] | None = None) -> Tensor:
        """x [V x Cin], neighbors ``v{l}_neighbors`` [V x 27] (sentinel V), optional kernel maps
        ``(v{l}_kmap_in, v{l}_kmap_out, v{l}_kmap_offsets)`` -> [V x Cout]."""
        c_in, c_out = self.weight.shape[1], self.weight.shape[2]
        if kmap is None or torch.onnx.is_in_onnx_export():
            cols = gather_with_sentinel(x, neighbors).reshape(-1, 27 * c_in)  # [V x 27*Cin]
            out = cols @ self.weight.reshape(27 * c_in, c_out)
        else:
            kmap_in, kmap_out, offsets = kmap
            bounds = offsets.tolist()
            out = x @ self.weight[13]
            for k in range(27):
                if k == 13 or bounds[k] == bounds[k + 1]:
                    continue
                i_in, i_out = kmap_in[bounds[k] : bounds[k + 1]], kmap_out[bounds[k] : bounds[k + 1]]
                out = out.index_add(0, i_out, gather_rows(x, i_in) @ self.weight[k])
        if self.bias is not None:
            out = out + self.bias
        return out


class DownConv3d(nn.Module):
    """Stride-2, 2x2x2 sparse convolution from level ``l`` to ``l+1``: each coarse voxel sums
    ``W_slot^T x`` over its children. ``weight`` [8 x Cin x Cout]. The children's inputs
    (``down{l}_children`` [V_{l+1} x 8], sentinel V_l: zeros) are gathered into one
    [V_{l+1} x 8*Cin] matrix and multiplied once: Gather + MatMul, no scatter."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(8, c_in, c_out) * (2.0 / (8 * c_in)) ** 0.5)

    def forward(self, x: Tensor, children: Tensor) -> Tensor:
        """x [V_l x Cin], children [V_{l+1} x 8] -> [V_{l+1} x Cout]."""
        c_in, c_out = self.weight.shape[1], self.weight.shape[2]
        return gather_with_sentinel(x, children).reshape(-1, 8 * c_in) @ self.weight.reshape(8 * c_in, c_out)


class UpConv3d(nn.Module):
    """Transposed stride-2 sparse convolution from level ``l+1`` back to ``l``: each fine voxel
    takes ``W_slot^T x[parent]``. ``weight`` [8 x Cin x Cout]."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(8, c_in, c_out) * (2.0 / c_in) ** 0.5)

    def forward(self, x: Tensor, parent: Tensor, slot: Tensor) -> Tensor:
        """x [V_{l+1} x Cin], parent/slot [V_l] -> [V_l x Cout]."""
        c_in, c_out = self.weight.shape[1], self.weight.shape[2]
        y = (x @ self.weight.permute(1, 0, 2).reshape(c_in, 8 * c_out)).reshape(-1, c_out)
        return gather_rows(y, parent * 8 + slot)
