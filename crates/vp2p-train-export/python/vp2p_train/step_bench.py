"""``vp2p-train bench``: the seconds of a training step of a preset on one synthetic pair,
wall and CPU, and where they go (each branch's forward and backward, the losses, AdamW).
"""

from __future__ import annotations

import time

import torch

from .config import Config, make_config
from .data import FrameSource, PairDataset
from .fit import train_step
from .losses import pair_loss
from .model import build_model, count_parameters, forward_pair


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
