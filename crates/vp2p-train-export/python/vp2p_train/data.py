"""Training and validation pairs: frames from dataset folders (any layout vp2p-core reads) and/or
synthetic scenes generated on the fly (vp2p-synth, in memory), through the pair protocol and
the GeometryPlan in Rust (one call, the GIL released). Several sources (``--data
synthetic,DIR,NAME=DIR``) are drawn in proportion to ``data.source_weights`` (equally often
by default); a source's name (its folder's last component unless given as ``NAME=DIR``) labels
its losses and validation figures in the log. ``--val-data`` names validation sources of their
own (a held-out drive): then every frame of the training sources trains and every frame of the
validation sources validates.

A pair is keyed by (frame, camera, seed): training draws a new seed per epoch (new crop,
jitter and perturbation of the same frames), validation uses one fixed seed (eval mode), so
its pairs are the same in every run.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils.data import Dataset as TorchDataset

from . import bridge
from .config import Config
from .pnp4 import pose_from_matrix


@dataclass(frozen=True)
class FrameKey:
    source: str  # "synthetic" or a dataset folder
    sequence: str
    index: int  # synthetic frame index, or position in Dataset.frames()
    camera: str
    name: str = ""  # the source's name (see ``parse_named_sources``); "" = derived from the path

    @property
    def label(self) -> str:
        """Short name of the source: ``synthetic``, the name given, or the folder's last component."""
        if self.name:
            return self.name
        return SYNTHETIC if self.source == SYNTHETIC else Path(self.source).name


SYNTHETIC = "synthetic"


def parse_named_sources(data: str | None) -> list[tuple[str, str]]:
    """``--data``: ``synthetic`` (default), a dataset folder, ``NAME=FOLDER``, or several joined
    by commas, as (name, source) pairs; two sources of one name are an error."""
    if data is None:
        return [(SYNTHETIC, SYNTHETIC)]
    out: list[tuple[str, str]] = []
    for part in (p.strip() for p in str(data).split(",")):
        if not part:
            continue
        name, sep, src = part.partition("=")
        if not sep:
            src, name = part, (SYNTHETIC if part == SYNTHETIC else Path(part.rstrip("/")).name)
        name, src = name.strip(), src.strip()
        if not name or not src:
            raise ValueError(f"--data {part!r}: a source is a folder, 'synthetic' or NAME=FOLDER")
        if any(n == name for n, _ in out):
            raise ValueError(f"--data: two sources named {name!r}; name them apart with NAME=FOLDER")
        out.append((name, src))
    return out or [(SYNTHETIC, SYNTHETIC)]


def parse_sources(data: str | None) -> list[str]:
    """The sources of ``--data`` (folders or ``synthetic``), without their names."""
    return [s for _, s in parse_named_sources(data)]


def balance(groups: list[list[FrameKey]], weights: list[float] | None = None) -> list[FrameKey]:
    """The keys of every group, interleaved, each group repeated (cyclically) so that group g
    makes a share ``weights[g] / sum(weights)`` of the draws (equal shares by default) and no
    group's keys are left out."""
    if weights is None:
        weights = [1.0] * len(groups)
    kept = [(g, w) for g, w in zip(groups, weights) if g and w > 0]
    if len(kept) <= 1:
        return list(kept[0][0]) if kept else []
    total = sum(w for _, w in kept)
    # The smallest draw count at which every group is covered once at its share.
    n = max(len(g) / (w / total) for g, w in kept)
    slots = []
    for gi, (g, w) in enumerate(kept):
        count = max(len(g), int(round(n * w / total)))
        slots += [((i + 0.5) / count, gi, g[i % len(g)]) for i in range(count)]
    slots.sort(key=lambda s: (s[0], s[1]))
    return [k for _, _, k in slots]


class FrameSource:
    """Loads (and caches) frames by key, from one or several sources."""

    def __init__(self, cfg: Config, data: str | None):
        self.cfg = cfg
        self.named = parse_named_sources(data)
        self.sources = [s for _, s in self.named]
        self._datasets: dict[str, bridge.Dataset] = {}
        self._synth: dict[str, bridge.SynthSequence] = {}
        self._cache: OrderedDict[FrameKey, bridge.Frame] = OrderedDict()

    def dataset(self, source: str) -> bridge.Dataset:
        if source not in self._datasets:
            self._datasets[source] = bridge.Dataset(source)
        return self._datasets[source]

    def weights(self) -> list[float]:
        """Each source's share of the training draws (``data.source_weights`` by name; 1 for a
        source it does not name)."""
        given = dict(self.cfg.data.source_weights)
        return [float(given.get(n, 1.0)) for n, _ in self.named]

    def check_weights(self) -> None:
        """Training: a weight for no source of ``--data`` is an error (a misspelt name would
        silently train another mix)."""
        names = [n for n, _ in self.named]
        unknown = sorted(set(self.cfg.data.source_weights) - set(names))
        if unknown:
            raise ValueError(f"data.source_weights names {unknown}, not among the sources of --data {names}")

    def split(self, hold_out: bool = True) -> tuple[list[FrameKey], list[FrameKey]]:
        """(training frames, validation frames) over all sources; with several sources and
        ``data.balance_sources`` the training keys are drawn in the sources' weights. With
        ``hold_out`` False every frame is a training frame (validation comes from elsewhere)."""
        train, val = [], []
        for name, s in self.named:
            t, v = self._split_source(s, name, hold_out)
            train.append(t)
            val.append(v)
        train_keys = balance(train, self.weights()) if self.cfg.data.balance_sources else [k for g in train for k in g]
        # Validation: round-robin over the sources, so a few pairs cover all of them.
        val_keys = [g[i] for i in range(max((len(g) for g in val), default=0)) for g in val if i < len(g)]
        return train_keys, val_keys

    def _split_source(self, source: str, name: str = "", hold_out: bool = True) -> tuple[list[FrameKey], list[FrameKey]]:
        d = self.cfg.data
        if source == SYNTHETIC:
            train = [FrameKey(SYNTHETIC, f"t{s:02d}", i, "2", name)
                     for s in range(d.synth_train_sequences) for i in range(d.synth_frames_per_sequence)]
            val = [FrameKey(SYNTHETIC, f"v{s:02d}", i, "2", name) for s in range(d.synth_val_sequences) for i in range(d.synth_val_frames)]
            if not hold_out:
                return train + val, val
            return train, val
        ds = self.dataset(source)
        frames = ds.frames()
        cams = self._cameras(ds, source)
        keys = [(i, f["sequence"]) for i, f in enumerate(frames)]
        mk = lambda ks: [FrameKey(source, s, i, c, name) for i, s in ks for c in cams]  # noqa: E731
        if not hold_out:
            return mk(keys), mk(keys)
        held = [k for k in keys if k[1] in d.val_sequences]
        if held:
            train_i = [k for k in keys if k[1] not in d.val_sequences]
        else:
            # The last contiguous block of frames, with `val_gap` frames before it dropped
            # (consecutive frames at 10 Hz nearly repeat each other).
            n_val = max(1, int(round(len(keys) * d.val_fraction))) if len(keys) > 1 else 0
            train_i, held = keys[: max(0, len(keys) - n_val - d.val_gap)], keys[len(keys) - n_val :]
            if not train_i:
                train_i = held
        return mk(train_i), mk(held)

    def _cameras(self, ds: bridge.Dataset, source: str) -> tuple[str, ...]:
        """The cameras of ``data.cameras`` whose image the dataset's first frame has (drive A
        of KITTI raw carries camera 2 only); none of them is an error."""
        if ds.kind == "nuScenes sample":
            return (ds.default_camera,)
        if len(ds) == 0:
            return tuple(self.cfg.data.cameras)
        cams = []
        for c in self.cfg.data.cameras:
            try:
                ds.load(0, c)
                cams.append(c)
            except bridge.Vp2pError:
                pass
        if not cams:
            raise ValueError(f"{source}: none of the cameras {list(self.cfg.data.cameras)} has images")
        return tuple(cams)

    def frame(self, key: FrameKey) -> bridge.Frame:
        f = self._cache.get(key)
        if f is not None:
            self._cache.move_to_end(key)
            return f
        if key.source == SYNTHETIC:
            seq = self._synth.get(key.sequence)
            if seq is None:
                d = self.cfg.data
                train = key.sequence.startswith("t")
                n = d.synth_frames_per_sequence if train else d.synth_val_frames
                seq = self._synth[key.sequence] = bridge.SynthSequence(d.synth_seed, key.sequence, n, randomise=train and d.synth_randomise)
            f = seq.frame(key.index)
        else:
            f = self.dataset(key.source).load(key.index, key.camera)
        self._cache[key] = f
        while len(self._cache) > max(1, self.cfg.data.frame_cache):
            self._cache.popitem(last=False)
        return f


def to_tensors(pair: dict) -> dict:
    """The network's inputs and the loss's targets of one pair, as tensors."""
    image = torch.from_numpy(pair["image"]).permute(2, 0, 1).unsqueeze(0).float() / 255.0  # [1 x 3 x H x W]
    gh, gw = pair["grid_size"]
    return {
        "image": image,
        "point_features": torch.from_numpy(pair["features"]),  # [N x 7]
        "plan": {k: torch.from_numpy(v) for k, v in pair["plan"].items()},
        "points": torch.from_numpy(pair["points"]),  # [N x 3]
        "point_cell": torch.from_numpy(pair["point_cell"]),  # [N]
        "cell_in_overlap": torch.from_numpy(pair["cell_in_overlap"]),  # [T]
        "grid_K": torch.from_numpy(pair["grid_K"]),
        "grid_width": gw,
        "grid_height": gh,
        "cam_from_perturbed": pair["cam_from_perturbed"],
        "y_gt": pose_from_matrix(pair["cam_from_perturbed"]),
    }


def tensors_to(item: dict, where: torch.device) -> dict:
    """A pair's tensors (and its plan's arrays) moved to ``where`` (the CPU or a GPU); the rest as
    it is."""
    out = {}
    for k, v in item.items():
        if isinstance(v, torch.Tensor):
            out[k] = v.to(where)
        elif k == "plan":
            out[k] = {n: a.to(where) for n, a in v.items()}
        else:
            out[k] = v
    return out


class PairDataset(TorchDataset):
    """Training: item ``i`` of epoch ``e`` is draw ``g = e * length + i`` of the run, so that
    successive epochs walk on through the frames: pass ``g // len(keys)`` visits every key once,
    in an order shuffled by the run seed and the pass, and each draw gets its own seeded
    mis-registration and crop. Validation: item ``i`` is the pair of ``keys[i % len]``, seeded by
    the run seed alone, the same every epoch."""

    def __init__(self, cfg: Config, data: str | None, keys: list[FrameKey], length: int, mode: str, epoch: int = 0):
        self.cfg, self.data, self.keys, self.length, self.mode, self.epoch = cfg, data, keys, length, mode, epoch
        self.source = FrameSource(cfg, data)
        self._order: tuple[int, list[int]] | None = None

    def __len__(self) -> int:
        return self.length

    def key_of(self, i: int) -> tuple[FrameKey, int]:
        """(frame key, pair seed) of item ``i``."""
        n = len(self.keys)
        if self.mode != "train":
            return self.keys[i % n], (self.cfg.seed + i // n) % 2**64
        g = self.epoch * self.length + i
        pass_, j = divmod(g, n)
        if self._order is None or self._order[0] != pass_:
            perm = torch.randperm(n, generator=torch.Generator().manual_seed(self.cfg.seed * 7_919 + pass_))
            self._order = (pass_, perm.tolist())
        return self.keys[self._order[1][j]], (self.cfg.seed * 1_000_003 + g) % 2**64

    def __getitem__(self, i: int) -> dict:
        key, seed = self.key_of(i)
        frame = self.source.frame(key)
        pair = bridge.make_pair(frame, seed, self.mode, self.cfg.data.pair, self.cfg.data.plan)
        t = to_tensors(pair)
        t["key"] = f"{key.label}/{key.sequence}/{key.index}/{key.camera}"
        t["source"] = key.label
        return t


def identity_collate(items: list[dict]) -> list[dict]:
    """Pairs are not stacked: each has its own plan."""
    return items


def check_data(data: str | None) -> None:
    for s in parse_sources(data):  # parses the names too: two sources of one name fail here
        if s != SYNTHETIC and not Path(s).is_dir():
            raise FileNotFoundError(f"--data {s}: not a folder (or use 'synthetic'; several sources are joined by commas)")
