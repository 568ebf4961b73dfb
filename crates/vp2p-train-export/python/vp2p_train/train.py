"""The training loop: AdamW, linear warm-up then cosine decay, gradient accumulation over the
pairs of a batch, checkpoints and resume, validation with the Rust matcher settings, PnP and
metrics (through the bridge), a CSV log per epoch and a PNG plot.

Run folder:
- ``config.json``: the resolved, frozen config;
- ``checkpoint.pt``: model, optimiser, schedule, epoch, step (the latest; ``--resume`` goes on
  from it), ``best.pt`` (lowest validation loss);
- ``log.csv``: one row per epoch; ``loss.png``: the curves.

Multi-GPU: ``torchrun --nproc_per_node G -m vp2p_train.cli fit ...`` (PyTorch DDP, one process
per GPU; ``optim.batch_size`` pairs per process and step; rank 0 validates and writes).
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torch.utils.data import DataLoader
from tqdm import tqdm

from . import bridge
from .config import Config, inference_settings, load_config, make_config, to_dict
from .data import (
    FrameSource,
    PairDataset,
    check_data,
    identity_collate,
    parse_named_sources,
)
from .losses import pair_loss, pnp_scale
from .model import Vp2pNet, count_parameters


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class Distributed:
    """Data-parallel training under ``torchrun`` (PyTorch DDP): one process per GPU (or per
    CPU process with gloo), each on its own share of the epoch's pairs; rank 0 validates and
    writes the run folder. Without torchrun's environment: one process, nothing changes."""

    def __init__(self, device_name: str):
        import os

        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.device = pick_device(device_name)
        if self.world > 1:
            import torch.distributed as dist

            if self.device.type == "cuda":
                self.device = torch.device("cuda", self.local_rank)
                torch.cuda.set_device(self.device)
            dist.init_process_group(backend="nccl" if self.device.type == "cuda" else "gloo")

    @property
    def active(self) -> bool:
        return self.world > 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    def wrap(self, model: Vp2pNet):
        if not self.active:
            return model
        from torch.nn.parallel import DistributedDataParallel

        # A pair with few in-points skips the PnP losses: some parameters then get no gradient.
        ids = [self.device.index] if self.device.type == "cuda" else None
        return DistributedDataParallel(model, device_ids=ids, find_unused_parameters=True)

    LOSS_KEYS = ("descriptor", "detection", "pnp_kl", "pose", "total")

    def mean(self, values: dict[str, float]) -> dict[str, float]:
        """The mean over ranks of the per-rank losses (a loss a rank did not compute counts 0)."""
        if not self.active:
            return values
        import torch.distributed as dist

        t = torch.tensor([values.get(k, 0.0) for k in self.LOSS_KEYS], dtype=torch.float64, device=self.device)
        dist.all_reduce(t)
        return {k: float(v) / self.world for k, v in zip(self.LOSS_KEYS, t.tolist())}

    def per_source_means(self, per_source: dict[str, dict[str, float]], names: list[str]) -> dict[str, float]:
        """``train_<source>_<loss>``: each source's mean losses over all ranks' pairs of the
        epoch (``per_source``: this rank's sums and count ``n`` by source; every rank passes the
        same ``names``)."""
        keys = [k for k in self.LOSS_KEYS if k != "total"] + ["total", "n"]
        t = torch.tensor([[per_source.get(s, {}).get(k, 0.0) for k in keys] for s in names], dtype=torch.float64, device=self.device)
        if self.active:
            import torch.distributed as dist

            dist.all_reduce(t)
        out = {}
        for s, r in zip(names, t.tolist()):
            if r[-1] > 0:
                out.update({f"train_{s}_{k}": v / r[-1] for k, v in zip(keys[:-1], r[:-1]) if k in ("descriptor", "detection", "total")})
        return out

    def any(self, flag: bool) -> bool:
        """Whether ``flag`` holds on any rank (every rank calls it at the same point)."""
        if not self.active:
            return flag
        import torch.distributed as dist

        t = torch.tensor([1.0 if flag else 0.0], device=self.device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return bool(t.item() > 0)

    def barrier(self) -> None:
        if self.active:
            import torch.distributed as dist

            dist.barrier()

    def close(self) -> None:
        if self.active:
            import torch.distributed as dist

            dist.destroy_process_group()


def unwrap(model) -> Vp2pNet:
    return model.module if hasattr(model, "module") else model


def build_model(cfg: Config) -> Vp2pNet:
    torch.manual_seed(cfg.seed)
    return Vp2pNet(cfg.model, bridge.resolve_plan_options(cfg.data.plan))


def lr_factor(step: int, cfg: Config, total_steps: int) -> float:
    """Linear warm-up, then cosine from lr to min_lr."""
    o = cfg.optim
    if step < o.warmup_steps:
        return (step + 1) / max(1, o.warmup_steps)
    p = min(1.0, (step - o.warmup_steps) / max(1, total_steps - o.warmup_steps))
    lo = o.min_lr / o.lr
    return lo + (1 - lo) * 0.5 * (1 + math.cos(math.pi * p))


def to_device(item: dict, device: torch.device) -> dict:
    out = {}
    for k, v in item.items():
        if isinstance(v, torch.Tensor):
            out[k] = v.to(device)
        elif k == "plan":
            out[k] = {n: a.to(device) for n, a in v.items()}
        else:
            out[k] = v
    return out


HEADS = ("pixel_desc", "point_desc", "pixel_overlap", "point_overlap")


def trainable_parameters(net: Vp2pNet, freeze) -> list[torch.nn.Parameter]:
    """The parameters the optimiser steps: all but those of the frozen parts (``optim.freeze``),
    which get ``requires_grad = False`` and stay in eval mode while training (``train_step``),
    so that running BatchNorm statistics, where a model keeps them, do not move either.
    ``"weights"`` freezes every parameter outside the BatchNorm layers (their modules stay in
    training mode: their scales and shifts are what trains)."""
    frozen = set()
    net.frozen_modules = []
    if "weights" in freeze:
        norms = {id(p) for m in net.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm) for p in m.parameters()}
        for p in net.parameters():
            if id(p) not in norms:
                p.requires_grad_(False)
                frozen.add(id(p))
    for part in (f for f in freeze if f != "weights"):
        modules = [getattr(net, h) for h in HEADS] if part == "heads" else [getattr(net, part)]
        for m in modules:
            if m is None:
                continue
            net.frozen_modules.append(m)
            for p in m.parameters():
                p.requires_grad_(False)
                frozen.add(id(p))
    return [p for p in net.parameters() if id(p) not in frozen]


def forward_pair(model: Vp2pNet, item: dict, autocast: str = "off") -> dict:
    """The network on one pair; ``autocast = "bf16"``: under bfloat16 autocast, the outputs
    returned in float32 (the losses and the matcher always run in float32)."""
    if autocast == "off":
        return model(item["image"], item["point_features"], item["plan"])
    device = item["image"].device.type
    with torch.autocast(device, dtype=torch.bfloat16):
        out = model(item["image"], item["point_features"], item["plan"])
    return {k: v.float() for k, v in out.items()}


def bf16_hardware() -> bool:
    """Whether this CPU has bfloat16 arithmetic (AMX or AVX-512 BF16; Linux's flags)."""
    try:
        flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def train_step(model, opt, items: list[dict], cfg: Config, gen: torch.Generator, device, step: int | None = None,
               per_source: dict[str, dict[str, float]] | None = None) -> dict[str, float]:
    """One optimiser step over the pairs of a batch (gradients averaged): the losses. ``step``
    (the optimiser step about to be taken) sets the PnP losses' warm-up; None: full weight.
    ``per_source``: each pair's losses are added to the sums of its source (with a count ``n``)."""
    import contextlib

    model.train()
    for m in getattr(getattr(model, "module", model), "frozen_modules", []):
        m.eval()
    opt.zero_grad(set_to_none=True)
    sums: dict[str, float] = {}
    pnp_weight = 1.0 if step is None else pnp_scale(cfg.loss, step)
    for n, item in enumerate(items):
        item = to_device(item, device)
        # Under DDP the gradients are all-reduced once per step, on the last pair's backward.
        sync = n + 1 == len(items) or not hasattr(model, "no_sync")
        with contextlib.nullcontext() if sync else model.no_sync():
            losses = pair_loss(forward_pair(model, item, cfg.optim.autocast), item, cfg.loss, gen, pnp_weight)
            (losses["total"] / len(items)).backward()
        for k, v in losses.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach()) / len(items)
        if per_source is not None:
            src = per_source.setdefault(item.get("source", ""), {})
            src["n"] = src.get("n", 0.0) + 1.0
            for k, v in losses.items():
                src[k] = src.get(k, 0.0) + float(v.detach())
    if cfg.optim.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.grad_clip)
    opt.step()
    return sums


def match_and_register(out: dict, item: dict, cfg: Config) -> dict:
    """Inference on one pair as the ``vp2p`` pipeline does it after the network (vp2p-core's
    ``register_network_output`` through the bridge: the matcher, PnP-RANSAC, the refinement) at
    the inference settings the export records (``eval``, as ``vp2p.inference``), and the
    errors: a checkpoint is judged by the pipeline its export will run."""
    settings = inference_settings(cfg.eval)
    res = bridge.register_outputs(
        out["pixel_descriptors"].detach().cpu().numpy(), out["pixel_scores"].detach().cpu().numpy(),
        out["point_descriptors"].detach().cpu().numpy(), out["point_scores"].detach().cpu().numpy(),
        item["points"].cpu().numpy(), item["grid_K"].cpu().numpy(), (item["grid_width"], item["grid_height"]), settings,
    )
    found = bool(res["found"])
    if found:
        err = bridge.pose_error(res["cam_from_world"], item["cam_from_perturbed"])
    else:
        err = bridge.pose_error(np.eye(4), item["cam_from_perturbed"])
        err["success"] = False
    err["found"] = found
    err["inliers"] = res["num_inliers"]
    return err


def match_top1(out: dict, item: dict, radius: float, cells_allowed: torch.Tensor | None = None) -> float:
    """The share of a pair's points in the image (ground truth) whose most similar pixel
    descriptor, over every cell of the grid (or the cells of the boolean ``cells_allowed``),
    lies within ``radius`` cells (Chebyshev) of the point's projection: how well the
    descriptors match, before any selection or RANSAC. A steadier figure than Acc on a few
    dozen pairs (a pair counts by its many points, not as one success or failure). NaN for a
    pair with no point in the image."""
    cells = item["point_cell"]
    inside = torch.nonzero(cells >= 0).squeeze(1)
    if inside.numel() == 0:
        return float("nan")
    sim = out["point_descriptors"][inside] @ out["pixel_descriptors"].T
    if cells_allowed is not None:
        sim = sim.masked_fill(~cells_allowed, float("-inf"))
    best = sim.argmax(1)
    w = int(item["grid_width"])
    true = cells[inside]
    d = torch.maximum((best // w - true // w).abs(), (best % w - true % w).abs())
    return float((d <= radius).float().mean())


@torch.no_grad()
def validate(model, items, cfg: Config, device, step: int | None = None) -> dict[str, float]:
    """Validation rows' mean losses (the PnP losses weighted as at ``step``), pose figures and
    descriptor matching (``match_top1``)."""
    model.eval()
    pnp_weight = 1.0 if step is None else pnp_scale(cfg.loss, step)
    gen = torch.Generator().manual_seed(cfg.seed)
    rows = []
    for item in items:
        item = to_device(item, device)
        out = forward_pair(model, item)
        losses = pair_loss(out, item, cfg.loss, gen, pnp_weight)
        r = match_and_register(out, item, cfg)
        r.update({f"loss_{k}": float(v) for k, v in losses.items()})
        r["match_top1"] = match_top1(out, item, cfg.loss.positive_radius_cells)
        rows.append(r)
    if not rows:
        return {}
    agg = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k.startswith("loss_")}
    agg.update(_pose_stats(rows, ""))
    sources = sorted({item.get("source", "") for item in items})
    if len(sources) > 1:
        for src in sources:
            agg.update(_pose_stats([r for r, it in zip(rows, items) if it.get("source", "") == src], f"{src}_"))
    return agg


def _pose_stats(rows: list[dict], prefix: str) -> dict[str, float]:
    """Mean and median RTE / RRE, Acc and the share of pairs with a pose, of validation rows."""
    if not rows:
        return {}
    rte = [r["rte_m"] for r in rows]
    rre = [r["rre_deg"] for r in rows]
    return {f"{prefix}rte_m": float(np.mean(rte)), f"{prefix}rre_deg": float(np.mean(rre)),
            f"{prefix}rte_median_m": float(np.median(rte)), f"{prefix}rre_median_deg": float(np.median(rre)),
            f"{prefix}acc": float(np.mean([r["success"] for r in rows])), f"{prefix}found": float(np.mean([r["found"] for r in rows])),
            f"{prefix}match_top1": float(np.nanmean([r["match_top1"] for r in rows])) if any(r["match_top1"] == r["match_top1"] for r in rows) else float("nan")}


def plot(log_path: Path, png_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(log_path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    ep = [int(r["epoch"]) for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for k in ("train_total", "train_descriptor", "train_detection", "val_loss_total"):
        if k in rows[0] and rows[0][k] != "":
            ax[0].plot(ep, [float(r[k]) for r in rows], marker="o", label=k)
    ax[0].set_xlabel("epoch")
    ax[0].set_ylabel("loss")
    ax[0].legend()
    for k in ("val_rte_m", "val_rre_deg"):
        if k in rows[0] and rows[0][k] != "":
            ax[1].plot(ep, [float(r[k]) for r in rows], marker="o", label=k)
    ax[1].set_xlabel("epoch")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)


def fit(cfg: Config, data: str | None, run: Path, resume: bool = False, progress: bool = True, max_steps: int | None = None,
        max_minutes: float | None = None, init: Path | None = None, val_data: str | None = None) -> dict:
    """Trains ``cfg`` on ``data`` (dataset folders and/or "synthetic" joined by commas; None:
    synthetic scenes on the fly) into the run folder; returns the last epoch's log row. With
    ``max_minutes`` it stops after the epoch that passes that time (checkpoint written; go on
    with ``resume``). ``init``: a checkpoint (``checkpoint.pt`` or ``best.pt`` of another run,
    same architecture) or an exported ONNX model of the same config, whose weights the run
    starts from, with a new optimiser and schedule. ``val_data``: validation sources of their
    own (a held-out drive); every frame of ``data`` then trains."""
    t_start = time.time()
    if init is not None and resume:
        raise ValueError("--init starts a new run from other weights; --resume goes on with this run's own")
    check_data(data)
    FrameSource(cfg, data).check_weights()
    if val_data is not None:
        check_data(val_data)
    run.mkdir(parents=True, exist_ok=True)
    cfg_path = run / "config.json"
    ckpt_path = run / "checkpoint.pt"
    if resume:
        if not ckpt_path.is_file():
            raise FileNotFoundError(f"--resume: {ckpt_path} does not exist")
        # The stored config read as a config (keys added since then take their defaults).
        stored, now = to_dict(make_config(json.loads(cfg_path.read_text()))), to_dict(cfg)
        # A run may be extended (more epochs); anything else must be the run's own config.
        stored["optim"].pop("epochs", None)
        if stored != {**now, "optim": {k: v for k, v in now["optim"].items() if k != "epochs"}}:
            raise ValueError(f"--resume: the config differs from the run's {cfg_path} (only optim.epochs may change)")
    o = cfg.optim
    dist = Distributed(o.device)
    if dist.main:
        cfg_path.write_text(json.dumps(to_dict(cfg), indent=2))
        (run / "data.txt").write_text(str(data or "synthetic") + "\n")
        if val_data is not None:
            (run / "val_data.txt").write_text(val_data + "\n")
    if o.threads > 0:
        torch.set_num_threads(o.threads)
    device = dist.device
    if o.autocast == "bf16" and device.type == "cpu" and not bf16_hardware() and dist.main:
        print("note: optim.autocast is bf16 but this CPU has no bfloat16 arithmetic (AMX, AVX-512 BF16): "
              "it is emulated, several times slower than float32 (vp2p-train bench --autocast off bf16)", file=sys.stderr, flush=True)
    net = build_model(cfg)
    # The starting weights are read on the CPU (reading an ONNX model runs the network on CPU
    # tensors), then the network moves to its device.
    if init is not None:
        if not Path(init).is_file():
            raise FileNotFoundError(f"--init: {init} does not exist")
        from .onnx_weights import load_weights_file

        try:
            load_weights_file(net, Path(init), cfg)
        except ValueError as err:
            raise ValueError(f"--init: {err}") from None
        if dist.main:
            (run / "init.txt").write_text(f"{init}\n")
    net = net.to(device)
    opt = torch.optim.AdamW(trainable_parameters(net, o.freeze), lr=o.lr, weight_decay=o.weight_decay)
    # Under torchrun each rank steps through its share of the epoch's pairs.
    steps_per_epoch = math.ceil(math.ceil(o.pairs_per_epoch / dist.world) / o.batch_size)
    total_steps = steps_per_epoch * o.epochs
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, cfg, total_steps))
    start_epoch, step, best = 0, 0, float("inf")
    ema = None
    if resume:
        ck = torch.load(ckpt_path, map_location=device, weights_only=False)
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optim"])
        sched.load_state_dict(ck["sched"])
        start_epoch, step, best = ck["epoch"] + 1, ck["step"], ck.get("best", best)
    if o.ema > 0:
        # The average starts at the weights the run starts from (or goes on with its own).
        ema = AveragedModel(net, multi_avg_fn=get_ema_multi_avg_fn(o.ema), use_buffers=True)
        if resume:
            if "ema" not in ck:
                raise ValueError(f"--resume: {ckpt_path} has no weight average (optim.ema)")
            ema.load_state_dict(ck["ema"])
        else:
            ema.update_parameters(net)
    # What validation scores and best.pt keeps: the average when there is one.
    eval_net = net if ema is None else ema.module

    model = dist.wrap(net)
    source_names = [n for n, _ in parse_named_sources(data)]
    train_keys, _ = FrameSource(cfg, data).split(hold_out=val_data is None)
    val_items = validation_items(cfg, data, val_data) if dist.main else []
    log_path = run / "log.csv"
    gen = torch.Generator().manual_seed(cfg.seed + 17 * start_epoch)
    row: dict = {}
    for epoch in range(start_epoch, o.epochs):
        ds = PairDataset(cfg, data, train_keys, o.pairs_per_epoch, "train", epoch)
        kw = {"multiprocessing_context": "spawn", "persistent_workers": False} if cfg.data.workers > 0 else {}
        if dist.active:
            from torch.utils.data.distributed import DistributedSampler

            # Each rank its share of the pairs (the batch size is per rank).
            sampler = DistributedSampler(ds, num_replicas=dist.world, rank=dist.rank, shuffle=True, seed=cfg.seed)
            sampler.set_epoch(epoch)
            kw["sampler"] = sampler
        else:
            kw["shuffle"] = True
            kw["generator"] = torch.Generator().manual_seed(cfg.seed + epoch)
        loader = DataLoader(ds, batch_size=o.batch_size, collate_fn=identity_collate, num_workers=cfg.data.workers, **kw)
        t0 = time.time()
        sums: dict[str, float] = {}
        per_source: dict[str, dict[str, float]] = {}
        n = 0
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{o.epochs}", disable=not (progress and dist.main), leave=False)
        for items in bar:
            losses = train_step(model, opt, items, cfg, gen, device, step, per_source)
            sched.step()
            if ema is not None:
                ema.update_parameters(net)
            step += 1
            n += 1
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + v
            bar.set_postfix(loss=f"{losses['total']:.3f}")
            if max_steps is not None and n >= max_steps:
                break
        row = {"epoch": epoch + 1, "step": step, "lr": opt.param_groups[0]["lr"], "seconds": round(time.time() - t0, 2)}
        row.update({f"train_{k}": v for k, v in dist.mean({k: v / max(1, n) for k, v in sums.items()}).items()})
        if len(source_names) > 1:
            row.update(dist.per_source_means(per_source, source_names))
        out_of_time = max_minutes is not None and time.time() - t_start > 60 * max_minutes
        if not dist.main:
            dist.barrier()
            if dist.any(out_of_time):
                break
            continue
        if val_items:
            row.update({f"val_{k}": v for k, v in validate(eval_net, val_items, cfg, device, step).items()})
        score = selection_score(row, o.select_by)
        ck = {"model": net.state_dict(), "optim": opt.state_dict(), "sched": sched.state_dict(), "epoch": epoch,
              "step": step, "best": min(best, score), "config": to_dict(cfg)}
        if ema is not None:
            ck["ema"] = ema.state_dict()
        torch.save(ck, ckpt_path)
        if score < best:
            best = score
            torch.save({"model": eval_net.state_dict(), "epoch": epoch, "config": to_dict(cfg)}, run / "best.pt")
        if o.snapshot_every > 0 and (epoch + 1) % o.snapshot_every == 0:
            half = {k: (v.half() if v.is_floating_point() else v).cpu() for k, v in eval_net.state_dict().items()}
            torch.save({"model": half, "epoch": epoch, "config": to_dict(cfg)}, run / f"epoch_{epoch + 1:03d}.pt")
        _append_csv(log_path, row)
        plot(log_path, run / "loss.png")
        if progress:
            print(json_line(row), flush=True)
        dist.barrier()
        if dist.any(out_of_time):
            break
    dist.close()
    return row


def validation_items(cfg: Config, data: str | None, val_data: str | None) -> list[dict]:
    """The validation pairs of a run: ``optim.val_pairs`` of ``val_data``'s frames, spread
    over the whole drive, or the held-out frames of ``data``; seeded by the run seed alone."""
    o = cfg.optim
    _, val_keys = FrameSource(cfg, data).split(hold_out=True) if val_data is None else FrameSource(cfg, val_data).split(hold_out=False)
    if val_data is not None and 0 < o.val_pairs < len(val_keys):
        # A held-out drive: frames spread over the whole drive, not its first ones.
        val_keys = [val_keys[(i * len(val_keys)) // o.val_pairs] for i in range(o.val_pairs)]
    if o.val_pairs <= 0 or not val_keys:
        return []
    vds = PairDataset(cfg, val_data if val_data is not None else data, val_keys, min(o.val_pairs, max(o.val_pairs, len(val_keys))), "eval")
    return [vds[i] for i in range(min(o.val_pairs, len(vds)))]


def revalidate(run: Path, checkpoints: list[Path], val_data: str | None = None, val_pairs: int | None = None) -> list[dict]:
    """Each checkpoint of ``run`` (its ``checkpoint.pt``, ``best.pt``, a kept epoch's or a
    snapshot) on the run's own validation pairs (its config, ``data.txt`` and
    ``val_data.txt``), as the run validated: the rows of ``validate`` with the checkpoint's
    name and epoch. For choosing among checkpoints by a figure the run did not select by
    (``match_top1``). ``val_data`` / ``val_pairs`` replace the run's validation sources and pair
    count (a run made where the validation drive was not: a remote GPU host's)."""
    for name in ("config.json", "data.txt"):
        if not (run / name).is_file():
            raise FileNotFoundError(f"{run / name}: not found (not a run folder)")
    stored = json.loads((run / "config.json").read_text())
    if val_pairs is not None and val_pairs < 1:
        raise ValueError(f"--val-pairs {val_pairs}: at least 1")
    if val_pairs is not None:
        stored.setdefault("optim", {})["val_pairs"] = val_pairs
    cfg = make_config(stored)
    data = (run / "data.txt").read_text().strip()
    data = None if data == "synthetic" else data
    val_path = run / "val_data.txt"
    if val_data is None and val_path.is_file():
        val_data = val_path.read_text().strip()
    if val_data is not None:
        check_data(val_data)
    from .onnx_weights import load_weights_file

    items = validation_items(cfg, data, val_data)
    if not items:
        raise ValueError(f"{run}: the run has no validation pairs (optim.val_pairs = 0)")
    if cfg.optim.threads > 0:
        torch.set_num_threads(cfg.optim.threads)
    net = build_model(cfg)
    rows = []
    for path in checkpoints:
        if not path.is_file():
            raise FileNotFoundError(f"{path} does not exist")
        # An exported model too (the shipped one, as the reference on the same pairs).
        ck = load_weights_file(net, path, cfg)
        # An exported model carries no epoch: None (null), not a made-up 0.
        row = {"checkpoint": str(path), "epoch": int(ck["epoch"]) + 1 if "epoch" in ck else None}
        row.update({f"val_{k}": v for k, v in validate(net, items, cfg, torch.device("cpu")).items()})
        rows.append(row)
    return rows


def json_line(row: dict) -> str:
    """A log row as one JSON line, floats to 4 decimals."""
    return json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()})


def selection_score(row: dict, select_by: str) -> float:
    """The figure best.pt minimises: the validation loss, for ``acc`` minus the validation
    Acc with the loss as a tie-break (Acc moves in steps of 1 / pairs, the loss far less), for
    ``match`` minus the validation ``match_top1`` (likewise)."""
    loss = row.get("val_loss_total", row.get("train_total", float("inf")))
    if select_by == "acc" and "val_acc" in row:
        return -float(row["val_acc"]) + 1e-6 * float(loss)
    if select_by == "match" and "val_match_top1" in row and row["val_match_top1"] == row["val_match_top1"]:
        return -float(row["val_match_top1"]) + 1e-6 * float(loss)
    return float(loss)


def _append_csv(path: Path, row: dict) -> None:
    rows = []
    if path.is_file():
        with open(path) as f:
            rows = list(csv.DictReader(f))
    rows.append({k: str(v) for k, v in row.items()})
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def step_time(preset: str, steps: int = 3, seed: int = 0, overrides: dict | None = None, breakdown: bool = False) -> dict:
    """Seconds per training step (forward + backward + AdamW, batch 1) of a preset on one
    synthetic pair, wall and CPU (all threads), and the parameter count. ``overrides``: config
    sections over the preset's (``{"optim": {"autocast": "bf16"}}``); ``breakdown``: also the
    CPU seconds of each branch's forward and backward (each branch alone, under a random
    output gradient), of the losses and of AdamW, medians of ``steps`` runs."""
    cfg = make_config({"seed": seed, "preset": preset, **(overrides or {})})
    model = build_model(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    keys, _ = FrameSource(cfg, None).split()
    item = PairDataset(cfg, None, keys[:1], 1, "train")[0]
    gen = torch.Generator().manual_seed(seed)
    train_step(model, opt, [item], cfg, gen, torch.device("cpu"))  # warm-up
    t, c = time.time(), time.process_time()
    for _ in range(steps):
        train_step(model, opt, [item], cfg, gen, torch.device("cpu"))
    # CPU seconds too: on a shared (virtual) machine the wall time includes others' work.
    row = {"preset": preset, "autocast": cfg.optim.autocast, "seconds_per_step": (time.time() - t) / steps,
           "cpu_seconds_per_step": (time.process_time() - c) / steps, "parameters": count_parameters(model),
           "points": int(item["point_features"].shape[0]), "voxels_level0": int(item["plan"]["v0_segment_offsets"].shape[0] - 1)}
    if breakdown:
        row["breakdown_cpu_seconds"] = step_breakdown(model, opt, item, cfg, gen, steps)
    return row


def step_breakdown(model, opt, item: dict, cfg: Config, gen: torch.Generator, runs: int) -> dict[str, float]:
    """CPU seconds of the parts of a training step (see ``step_time``), medians of ``runs``."""
    import statistics

    model.train()
    autocast = cfg.optim.autocast

    def median_cpu(fn) -> float:
        fn()
        times = []
        for _ in range(max(runs, 1)):
            c = time.process_time()
            fn()
            times.append(time.process_time() - c)
        return statistics.median(times)

    def branch(module, *args):
        def run(backward: bool):
            with torch.set_grad_enabled(backward), torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast == "bf16"):
                out = module(*args)
            if backward:
                outs = out if isinstance(out, tuple) else (out,)
                sum((o.float() * torch.randn(o.shape, generator=gen)).sum() for o in outs).backward()
        forward = median_cpu(lambda: run(False))
        return forward, median_cpu(lambda: run(True)) - forward

    parts: dict[str, float] = {}
    inputs = {"pixel": (item["image"],), "point": (item["point_features"], item["plan"]), "voxel": (item["point_features"], item["plan"])}
    for name, args in inputs.items():
        module = getattr(model, name, None)
        if module is not None:
            parts[f"{name}_forward"], parts[f"{name}_backward"] = branch(module, *args)

    with torch.no_grad():
        network_out = forward_pair(model, item, autocast)

    def losses():
        out = {k: v.detach().requires_grad_(True) for k, v in network_out.items()}
        pair_loss(out, item, cfg.loss, gen, 1.0)["total"].backward()

    parts["losses_forward_backward"] = median_cpu(losses)
    parts["adamw"] = median_cpu(opt.step)
    return parts


__all__ = ["build_model", "fit", "load_config", "make_config", "revalidate", "step_time"]
