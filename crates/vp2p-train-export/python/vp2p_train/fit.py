"""The training loop: AdamW, linear warm-up then cosine decay, gradient accumulation over the
pairs of a batch, checkpoints and resume, validation each epoch (``validation``: the Rust
matcher settings, PnP and metrics through the bridge), a CSV log per epoch and a PNG plot
(``run_log``).

Run folder:
- ``config.json``: the resolved, frozen config;
- ``checkpoint.pt``: model, optimiser, schedule, epoch, step (the latest; ``--resume`` goes on
  from it), ``best.pt`` (lowest validation loss);
- ``log.csv``: one row per epoch; ``loss.png``: the curves.

Multi-GPU: ``torchrun --nproc_per_node G -m vp2p_train.cli fit ...`` (PyTorch DDP, one process
per GPU; ``optim.batch_size`` pairs per process and step; rank 0 validates and writes).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torch.utils.data import DataLoader
from tqdm import tqdm

from .config import Config, make_config, to_dict
from .data import (
    FrameSource,
    PairDataset,
    check_data,
    identity_collate,
    parse_named_sources,
    tensors_to,
)
from .losses import pair_loss, pnp_scale
from .model import Vp2pNet, build_model, forward_pair
from .run_log import append_csv, json_line, plot
from .validation import selection_score, validate, validation_items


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


def lr_factor(step: int, cfg: Config, total_steps: int) -> float:
    """Linear warm-up, then cosine from lr to min_lr."""
    o = cfg.optim
    if step < o.warmup_steps:
        return (step + 1) / max(1, o.warmup_steps)
    p = min(1.0, (step - o.warmup_steps) / max(1, total_steps - o.warmup_steps))
    lo = o.min_lr / o.lr
    return lo + (1 - lo) * 0.5 * (1 + math.cos(math.pi * p))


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
        item = tensors_to(item, device)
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
        append_csv(log_path, row)
        plot(log_path, run / "loss.png")
        if progress:
            print(json_line(row), flush=True)
        dist.barrier()
        if dist.any(out_of_time):
            break
    dist.close()
    return row
