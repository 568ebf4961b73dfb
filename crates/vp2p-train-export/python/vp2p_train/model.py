"""The VP2P-Match triplet network: pixel branch, voxel branch, point branch, heads.

One forward handles one image-cloud pair (the plan is per cloud); a training batch runs its
pairs one after the other and adds the gradients. Inputs:
- ``image`` [1 x 3 x H x W] float32 RGB in [0, 1] (normalised inside the network);
- ``point_features`` [N x 7]: x, y, z (perturbed camera frame), intensity, normal;
- ``plan``: the GeometryPlan arrays by name (vp2p-core ``GeometryPlan::arrays()``).
Outputs (dict): ``pixel_descriptors`` [T x D] (T = Hg*Wg cells, row-major), ``pixel_scores``
[T], ``point_descriptors`` [N x D], ``point_scores`` [N], and the global features.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from . import bridge
from .config import Config, ModelConfig
from .sparse import (
    DownConv3d,
    SubmanifoldConv3d,
    UpConv3d,
    gather_rows,
    segment_mean,
    trilinear_devoxelize,
)

# ImageNet statistics: the image is normalised inside the graph, so the exported model takes
# plain [0, 1] RGB.
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


def mlp(widths: list[int], last_act: bool = True) -> nn.Sequential:
    """Shared MLP over rows: Linear + BatchNorm + ReLU per layer ([M x C] or [M x K x C])."""
    layers: list[nn.Module] = []
    for i in range(len(widths) - 1):
        layers.append(nn.Linear(widths[i], widths[i + 1], bias=not (last_act or i < len(widths) - 2)))
        if last_act or i < len(widths) - 2:
            layers.append(RowNorm(widths[i + 1]))
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class RowNorm(nn.Module):
    """BatchNorm over every leading dimension of [..., C]."""

    def __init__(self, c: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(c)

    def forward(self, x: Tensor) -> Tensor:
        shape = x.shape
        return self.bn(x.reshape(-1, shape[-1])).reshape(shape)


# ----------------------------------------------------------------------------------------------
# Pixel branch: ResNet encoder + U-Net decoder to 1/4 resolution.


class BasicBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.short = None
        if stride != 1 or c_in != c_out:
            self.short = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x: Tensor) -> Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.short is None else self.short(x)))


class UpBlock(nn.Module):
    """Bilinear x2, concatenation with the skip, two 3x3 residual blocks."""

    def __init__(self, c_in: int, c_skip: int, c_out: int):
        super().__init__()
        self.block1 = BasicBlock(c_in + c_skip, c_out)
        self.block2 = BasicBlock(c_out, c_out)

    def forward(self, x: Tensor, skip: Tensor) -> Tensor:
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.block2(self.block1(torch.cat([x, skip], dim=1)))


class PixelBranch(nn.Module):
    def __init__(self, widths, blocks, stem: int, out_channels: int):
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(3, stem, 7, 2, 3, bias=False), nn.BatchNorm2d(stem), nn.ReLU(inplace=True))
        self.pool = nn.MaxPool2d(3, 2, 1)
        stages, c = [], stem
        for i, (w, b) in enumerate(zip(widths, blocks)):
            layers = [BasicBlock(c, w, 1 if i == 0 else 2)] + [BasicBlock(w, w) for _ in range(b - 1)]
            stages.append(nn.Sequential(*layers))
            c = w
        self.stages = nn.ModuleList(stages)
        self.up3 = UpBlock(widths[3], widths[2], widths[2])
        self.up2 = UpBlock(widths[2], widths[1], widths[1])
        self.up1 = UpBlock(widths[1], widths[0], out_channels)
        self.register_buffer("mean", torch.tensor(_MEAN).reshape(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).reshape(1, 3, 1, 1), persistent=False)
        self.global_dim = widths[3]

    def forward(self, image: Tensor) -> tuple[Tensor, Tensor]:
        """image [1 x 3 x H x W] in [0, 1] -> (features [1 x C x H/4 x W/4], global [1 x C4])."""
        x = self.pool(self.stem((image - self.mean) / self.std))  # [1 x stem x H/4 x W/4]
        skips = []
        for s in self.stages:
            x = s(x)
            skips.append(x)  # strides 4, 8, 16, 32
        g = torch.amax(x, dim=(2, 3))  # [1 x C4]
        y = self.up3(x, skips[2])
        y = self.up2(y, skips[1])
        y = self.up1(y, skips[0])  # [1 x C x H/4 x W/4]
        return y, g


# ----------------------------------------------------------------------------------------------
# Voxel branch: sparse U-Net with point-voxel fusion (SPVCNN-style).


class SparseResBlock(nn.Module):
    """Two submanifold 3x3x3 convolutions with BatchNorm, residual."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv1 = SubmanifoldConv3d(c_in, c_out)
        self.bn1 = nn.BatchNorm1d(c_out)
        self.conv2 = SubmanifoldConv3d(c_out, c_out)
        self.bn2 = nn.BatchNorm1d(c_out)
        self.short = None if c_in == c_out else nn.Linear(c_in, c_out, bias=False)

    def forward(self, x: Tensor, level: tuple) -> Tensor:
        """x [V x Cin], level = (neighbors, kernel maps) -> [V x Cout]."""
        y = F.relu(self.bn1(self.conv1(x, *level)))
        y = self.bn2(self.conv2(y, *level))
        return F.relu(y + (x if self.short is None else self.short(x)))


class VoxelBranch(nn.Module):
    def __init__(self, in_channels: int, stem: int, down, up, out_channels: int, trilinear_levels):
        super().__init__()
        self.levels = len(down) + 1
        self.fusion_levels = sorted(set(trilinear_levels), reverse=True)
        if 0 not in self.fusion_levels:
            raise ValueError("the voxel branch devoxelises at level 0: trilinear_levels must contain 0")
        self.stem = SparseResBlock(in_channels, stem)
        self.downs = nn.ModuleList()
        self.enc = nn.ModuleList()
        c, enc_channels = stem, [stem]
        for w in down:
            self.downs.append(DownConv3d(c, w))
            self.enc.append(SparseResBlock(w, w))
            c = w
            enc_channels.append(w)
        self.ups = nn.ModuleList()
        self.dec = nn.ModuleList()
        dec_channels = {self.levels - 1: c}
        for i, w in enumerate(up):
            level = self.levels - 2 - i
            self.ups.append(UpConv3d(c, w))
            self.dec.append(SparseResBlock(w + enc_channels[level], w))
            c = w
            dec_channels[level] = w
        # Point stream: initialised from the stem's voxels at level 0, updated at each fusion
        # level on the way up (coarsest first): z = devox(x_l) + MLP(z).
        self.point_in = mlp([in_channels, stem])
        self.fuse = nn.ModuleDict()
        z = stem
        for level in self.fusion_levels:
            cl = dec_channels[level]
            self.fuse[str(level)] = mlp([z, cl])
            z = cl
        self.out = nn.Linear(z, out_channels)

    def forward(self, feats: Tensor, plan: dict[str, Tensor]) -> Tensor:
        """feats [N x Cin] per point -> [N x out_channels] per point (devoxelised)."""
        L = self.levels
        kmaps = [(plan[f"v{i}_neighbors"], (plan[f"v{i}_kmap_in"], plan[f"v{i}_kmap_out"], plan[f"v{i}_kmap_offsets"])) for i in range(L)]
        x = segment_mean(feats, plan["v0_point_order"], plan["v0_segment_offsets"])  # [V0 x Cin]
        x = self.stem(x, kmaps[0])  # [V0 x stem]
        z = trilinear_devoxelize(x, plan["v0_trilinear_index"], plan["v0_trilinear_weight"]) + self.point_in(feats)
        skips = [x]
        for lv in range(L - 1):
            x = self.downs[lv](x, plan[f"down{lv}_children"])
            x = self.enc[lv](x, kmaps[lv + 1])  # [V_{lv+1} x C]
            skips.append(x)
        if L - 1 in self.fusion_levels and L - 1 > 0:
            x, z = self._fuse(x, z, L - 1, plan)
        for i in range(L - 1):
            level = L - 2 - i
            x = self.ups[i](x, plan[f"down{level}_parent"], plan[f"down{level}_slot"])  # [V_level x C]
            x = self.dec[i](torch.cat([x, skips[level]], dim=1), kmaps[level])
            if level in self.fusion_levels:
                x, z = self._fuse(x, z, level, plan)
        return self.out(z)

    def _fuse(self, x: Tensor, z: Tensor, level: int, plan: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Point-voxel fusion at ``level``: z = devox(x) + MLP(z); x += voxelise(z) (except at 0)."""
        z = trilinear_devoxelize(x, plan[f"v{level}_trilinear_index"], plan[f"v{level}_trilinear_weight"]) + self.fuse[str(level)](z)
        if level > 0:
            x = x + segment_mean(z, plan[f"v{level}_point_order"], plan[f"v{level}_segment_offsets"])
        return x, z


# ----------------------------------------------------------------------------------------------
# Point branch: PointNet++ with point-transformer blocks.


class PointAttention(nn.Module):
    """Vector self-attention over kNN (point transformer): for centre i and neighbours j,
    a_ij = softmax_j(MLP(q_i - k_j + d_ij)), out_i = x_i + sum_j a_ij * (v_j + d_ij),
    d_ij = MLP(p_i - p_j)."""

    def __init__(self, c: int):
        super().__init__()
        self.qkv = nn.Linear(c, 3 * c, bias=False)
        self.pos = nn.Sequential(nn.Linear(3, c), nn.ReLU(inplace=True), nn.Linear(c, c))
        self.attn = nn.Sequential(nn.Linear(c, c), nn.ReLU(inplace=True), nn.Linear(c, c))
        self.norm = RowNorm(c)

    def forward(self, x: Tensor, xyz: Tensor, knn: Tensor) -> Tensor:
        """x [M x C], xyz [M x 3], knn [M x A] -> [M x C]."""
        q, k, v = self.qkv(x).chunk(3, dim=-1)
        d = self.pos(xyz.unsqueeze(1) - gather_rows(xyz, knn))  # [M x A x C]
        a = torch.softmax(self.attn(q.unsqueeze(1) - gather_rows(k, knn) + d), dim=1)
        return F.relu(self.norm(x + (a * (gather_rows(v, knn) + d)).sum(dim=1)))


class SetAbstraction(nn.Module):
    """Groups -> relative xyz (scaled by the radius) + features -> shared MLP -> max."""

    def __init__(self, c_in: int, widths, radius: float):
        super().__init__()
        self.mlp = mlp([c_in + 3] + list(widths))
        self.radius = radius

    def forward(self, xyz: Tensor, feats: Tensor, centers_xyz: Tensor, groups: Tensor) -> Tensor:
        """xyz [M x 3], feats [M x C], centers_xyz [S x 3], groups [S x K] -> [S x C']."""
        rel = (gather_rows(xyz, groups) - centers_xyz.unsqueeze(1)) / self.radius  # [S x K x 3]
        return self.mlp(torch.cat([rel, gather_rows(feats, groups)], dim=-1)).amax(dim=1)


def three_interpolate(feats: Tensor, index: Tensor, weight: Tensor) -> Tensor:
    """feats [S x C], index/weight [M x 3] -> [M x C]."""
    return (gather_rows(feats, index) * weight.unsqueeze(-1)).sum(dim=1)


class PointBranch(nn.Module):
    def __init__(self, in_channels: int, cfg, sa1_radius: float, sa2_radius: float):
        super().__init__()
        self.sa1 = SetAbstraction(in_channels, cfg.sa1, sa1_radius)
        self.sa2 = SetAbstraction(cfg.sa1[-1], cfg.sa2, sa2_radius)
        self.sa3 = mlp([cfg.sa2[-1] + 3] + list(cfg.sa3))
        self.attn1 = PointAttention(cfg.sa1[-1]) if cfg.attention else None
        self.attn2 = PointAttention(cfg.sa2[-1]) if cfg.attention else None
        self.fp3 = mlp([cfg.sa2[-1] + cfg.sa3[-1]] + list(cfg.fp3))
        self.fp2 = mlp([cfg.fp3[-1] + cfg.sa1[-1]] + list(cfg.fp2))
        self.fp1 = mlp([cfg.fp2[-1] + in_channels] + list(cfg.fp1))
        self.out = nn.Linear(cfg.fp1[-1], cfg.out_channels)
        self.global_dim = cfg.sa3[-1]
        self.scale = sa2_radius

    def forward(self, feats: Tensor, plan: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """feats [N x Cin] (xyz first) -> (per point [N x C], global [1 x G])."""
        xyz = feats[:, :3]
        c1 = plan["sa1_centers"]
        xyz1 = gather_rows(xyz, c1)  # [M1 x 3]
        f1 = self.sa1(xyz, feats, xyz1, plan["sa1_groups"])  # [M1 x C1]
        if self.attn1 is not None:
            f1 = self.attn1(f1, xyz1, plan["attn1_knn"])
        c2 = plan["sa2_centers"]
        xyz2 = gather_rows(xyz1, c2)  # [M2 x 3]
        f2 = self.sa2(xyz1, f1, xyz2, plan["sa2_groups"])  # [M2 x C2]
        if self.attn2 is not None:
            f2 = self.attn2(f2, xyz2, plan["attn2_knn"])
        g = self.sa3(torch.cat([xyz2 / self.scale, f2], dim=-1)).amax(dim=0, keepdim=True)  # [1 x G]
        f2 = self.fp3(torch.cat([f2, g.expand(f2.shape[0], -1)], dim=-1))  # [M2 x F3]
        f1 = self.fp2(torch.cat([three_interpolate(f2, plan["fp2_index"], plan["fp2_weight"]), f1], dim=-1))
        f0 = self.fp1(torch.cat([three_interpolate(f1, plan["fp1_index"], plan["fp1_weight"]), feats], dim=-1))
        return self.out(f0), g  # [N x C], [1 x G]


# ----------------------------------------------------------------------------------------------
# Normalisation by each pair's own statistics (``model.sample_norm``).


class _SampleStatistics:
    """BatchNorm that normalises by the statistics of its input alone, in training and at
    inference alike (no running statistics). A forward is one pair, so the statistics are
    those of one image (per channel over its pixels) or one cloud (over its points, voxels or
    groups): what BatchNorm used while training anyway. With running statistics instead, the
    eval-mode network of a model trained on synthetic and real pairs normalised both with a
    mixture of the two (100 synthetic pairs: 6 % against 81 % of 16 with the pairs' own)."""

    def forward(self, x: Tensor) -> Tensor:
        if not torch.onnx.is_in_onnx_export():
            return F.batch_norm(x, None, None, self.weight, self.bias, True, 0.0, self.eps)
        # The exporter's BatchNormalization needs running statistics. One image ([1 x C x H x W])
        # or one set of rows ([M x C], as [1 x C x M]) normalised by its own statistics is
        # InstanceNormalization, one fused kernel in ONNX Runtime.
        if x.dim() == 4:
            return F.instance_norm(x, weight=self.weight, bias=self.bias, eps=self.eps)
        return F.instance_norm(x.t().unsqueeze(0), weight=self.weight, bias=self.bias, eps=self.eps).squeeze(0).t()


class SampleBatchNorm1d(_SampleStatistics, nn.BatchNorm1d):
    pass


class SampleBatchNorm2d(_SampleStatistics, nn.BatchNorm2d):
    pass


def use_sample_statistics(net: nn.Module) -> None:
    """Every BatchNorm of ``net`` normalises by its input's own statistics from now on; the
    affine parameters stay, the running statistics are dropped."""
    for m in net.modules():
        if isinstance(m, nn.BatchNorm1d | nn.BatchNorm2d) and not isinstance(m, _SampleStatistics):
            m.__class__ = SampleBatchNorm2d if isinstance(m, nn.BatchNorm2d) else SampleBatchNorm1d
            m.track_running_stats = False
            m.running_mean = m.running_var = m.num_batches_tracked = None


def load_checkpoint(net: nn.Module, path, device="cpu") -> dict:
    """The weights of a checkpoint file (a run's ``checkpoint.pt`` or ``best.pt``, or a bare
    state dict) into ``net`` (``load_weights``); returns the checkpoint. A network that does not
    fit is a ValueError naming the file."""
    ck = torch.load(path, map_location=device, weights_only=False)
    try:
        load_weights(net, ck.get("model", ck))
    except RuntimeError as err:
        raise ValueError(f"{path} does not fit this config's network: {str(err).splitlines()[0]}") from None
    return ck


def load_weights(net: nn.Module, state: dict) -> None:
    """``net.load_state_dict(state)``, where running statistics of ``state`` that ``net`` does
    not keep (``model.sample_norm``) are left out; any other mismatch is an error."""
    own = net.state_dict()
    stats = ("running_mean", "running_var", "num_batches_tracked")
    kept = {k: v for k, v in state.items() if k in own or not k.endswith(stats)}
    net.load_state_dict(kept)


# ----------------------------------------------------------------------------------------------
# The whole network.


class Vp2pNet(nn.Module):
    def __init__(self, cfg: ModelConfig, plan_options: dict):
        super().__init__()
        self.cfg = cfg
        p, h = cfg.pixel, cfg.head
        self.pixel = PixelBranch(p.widths, p.blocks, p.stem, p.out_channels)
        c3d = cfg.point.out_channels if cfg.use_point_branch else cfg.voxel.out_channels
        if cfg.use_point_branch and cfg.use_voxel_branch and cfg.point.out_channels != cfg.voxel.out_channels:
            raise ValueError("point.out_channels and voxel.out_channels must agree (f3d = f_point + f_voxel)")
        self.point = PointBranch(7, cfg.point, plan_options["sa1_radius_m"], plan_options["sa2_radius_m"]) if cfg.use_point_branch else None
        self.voxel = (
            VoxelBranch(7, cfg.voxel.stem, cfg.voxel.down, cfg.voxel.up, cfg.voxel.out_channels, plan_options["trilinear_levels"])
            if cfg.use_voxel_branch
            else None
        )
        # Without the point branch the global 3D feature is a max over the voxel output.
        g3d = self.point.global_dim if self.point is not None else c3d
        g2d = self.pixel.global_dim
        self.pixel_desc = mlp([p.out_channels] + list(h.pixel_hidden) + [h.descriptor_dim], last_act=False)
        self.point_desc = mlp([c3d] + list(h.point_hidden) + [h.descriptor_dim], last_act=False)
        self.pixel_overlap = mlp([p.out_channels + g3d] + list(h.overlap_hidden) + [1], last_act=False)
        self.point_overlap = mlp([c3d + g2d] + list(h.overlap_hidden) + [1], last_act=False)
        if cfg.sample_norm:
            use_sample_statistics(self)

    def forward(self, image: Tensor, point_features: Tensor, plan: dict[str, Tensor]) -> dict[str, Tensor]:
        """image [1 x 3 x H x W], point_features [N x 7], plan: name -> array.

        Returns pixel_descriptors [T x D], pixel_scores [T], point_descriptors [N x D],
        point_scores [N] (T = H/4 * W/4, row-major cells), pixel_global [1 x G2],
        point_global [1 x G3]."""
        fmap, g2d = self.pixel(image)  # [1 x C x Hg x Wg], [1 x G2]
        fpix = fmap.flatten(2).squeeze(0).transpose(0, 1)  # [T x C]
        f3d = None
        g3d = None
        if self.point is not None:
            f3d, g3d = self.point(point_features, plan)  # [N x C], [1 x G3]
        if self.voxel is not None:
            fv = self.voxel(point_features, plan)  # [N x C]
            f3d = fv if f3d is None else f3d + fv
        if g3d is None:
            g3d = f3d.amax(dim=0, keepdim=True)
        pix_desc = F.normalize(self.pixel_desc(fpix), dim=-1)
        pt_desc = F.normalize(self.point_desc(f3d), dim=-1)
        pix_score = torch.sigmoid(self.pixel_overlap(torch.cat([fpix, g3d.expand(fpix.shape[0], -1)], dim=-1))).squeeze(-1)
        pt_score = torch.sigmoid(self.point_overlap(torch.cat([f3d, g2d.expand(f3d.shape[0], -1)], dim=-1))).squeeze(-1)
        return {
            "pixel_descriptors": pix_desc,
            "pixel_scores": pix_score,
            "point_descriptors": pt_desc,
            "point_scores": pt_score,
            "pixel_global": g2d,
            "point_global": g3d,
        }


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def build_model(cfg: Config) -> Vp2pNet:
    """The network of ``cfg``, its initial weights drawn from the run seed."""
    torch.manual_seed(cfg.seed)
    return Vp2pNet(cfg.model, bridge.resolve_plan_options(cfg.data.plan))


def forward_pair(model: Vp2pNet, item: dict, autocast: str = "off") -> dict:
    """The network on one pair; ``autocast = "bf16"``: under bfloat16 autocast, the outputs
    returned in float32 (the losses and the matcher always run in float32)."""
    if autocast == "off":
        return model(item["image"], item["point_features"], item["plan"])
    device = item["image"].device.type
    with torch.autocast(device, dtype=torch.bfloat16):
        out = model(item["image"], item["point_features"], item["plan"])
    return {k: v.float() for k, v in out.items()}
