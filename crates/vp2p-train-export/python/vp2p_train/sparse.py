"""Sparse 3D operators over a GeometryPlan: gathers, one matrix product per kernel offset and
scatter-adds, nothing else, so they train on a CPU and export to plain ONNX
(Gather, MatMul, ScatterElements(add)).

Conventions of the plan (vp2p-core ``plan`` module docs, plan version 1):
- ``v{l}_kmap_in/out`` ``[P_l]``: the existing ``(in, out)`` pairs of the 3x3x3 neighbourhood,
  sorted by offset ``k = (dx+1)*9 + (dy+1)*3 + (dz+1)``; ``v{l}_kmap_offsets`` ``[28]``;
  a submanifold convolution is ``out[o] += W_k^T in[i]`` over every pair;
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
    """3x3x3 submanifold sparse convolution over a level's kernel maps.

    ``weight`` [27 x Cin x Cout], offset ``k`` as in the plan; offset 13 (the voxel itself) is a
    plain product, the other 26 gather their inputs, multiply and scatter-add into the outputs.
    """

    def __init__(self, c_in: int, c_out: int, bias: bool = False):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(27, c_in, c_out) * (2.0 / (27 * c_in)) ** 0.5)
        self.bias = nn.Parameter(torch.zeros(c_out)) if bias else None

    def forward(self, x: Tensor, kmap_in: Tensor, kmap_out: Tensor, kmap_offsets: Tensor) -> Tensor:
        """x [V x Cin], kmap_in/out [P], kmap_offsets [28] -> [V x Cout]."""
        out = x @ self.weight[13]
        c = out.shape[1]
        for k in range(27):
            if k == 13:
                continue
            start, stop = kmap_offsets[k], kmap_offsets[k + 1]
            i_in = kmap_in[start:stop]
            i_out = kmap_out[start:stop]
            out = out.scatter_add(0, i_out.unsqueeze(1).expand(-1, c), gather_rows(x, i_in) @ self.weight[k])
        if self.bias is not None:
            out = out + self.bias
        return out


class DownConv3d(nn.Module):
    """Stride-2, 2x2x2 sparse convolution from level ``l`` to ``l+1``: each fine voxel adds
    ``W_slot^T x`` to its parent. ``weight`` [8 x Cin x Cout]."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(8, c_in, c_out) * (2.0 / (8 * c_in)) ** 0.5)

    def forward(self, x: Tensor, parent: Tensor, slot: Tensor, num_coarse) -> Tensor:
        """x [V_l x Cin], parent/slot [V_l], num_coarse = V_{l+1} -> [V_{l+1} x Cout]."""
        c_in, c_out = self.weight.shape[1], self.weight.shape[2]
        # One product for all slots, then each voxel's own slot: [V_l x 8*Cout] -> [V_l x Cout].
        y = (x @ self.weight.permute(1, 0, 2).reshape(c_in, 8 * c_out)).reshape(-1, c_out)
        rows = torch.arange(x.shape[0], device=x.device) * 8 + slot
        y = gather_rows(y, rows)
        out = torch.zeros((num_coarse, c_out), dtype=x.dtype, device=x.device)
        return out.scatter_add(0, parent.unsqueeze(1).expand(-1, c_out), y)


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
