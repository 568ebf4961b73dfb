"""Training weights read back from an exported ONNX model, so that a later run can go on from
the shipped ``models/*.onnx`` with nothing but the repository (``fit --init MODEL.onnx``).

The export keeps most parameters under their own names (``net.<state key>``), but constant
folding rewrites two kinds: a 2D convolution followed by BatchNorm becomes one ``Conv`` with
the BatchNorm folded into its weight and bias, and a ``Linear`` (or sparse-conv weight) used
by ``MatMul`` is stored transposed or reshaped under an ``onnx::`` name. Neither is undone by
name. Instead the same exporter traces a network of the same config with known weights (each
BatchNorm2d given its own scale, 1 / (2 + i)); both graphs have the same nodes, so each
initialiser of the model sits at the same (node, input) place as one of the probe, whose value
says which parameter it is and how it was transformed.

A folded convolution gives its weight to the convolution and its bias to the BatchNorm, whose
statistics are then set from the model's own activations on a few pairs (mean ``m``, standard
deviation ``s`` of the convolution's output per channel): ``running_mean = m``, ``running_var =
s^2``, ``weight = s``, ``bias = m + folded bias``. In eval mode that is the exported function
exactly; in training mode, where BatchNorm normalises by the batch's own statistics, it is
the same function as long as a batch looks like those pairs. The result is checked against
ONNX Runtime on a pair (``parity``); a mismatch is an error, not a silent start from other
weights.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import bridge
from .config import Config, make_config, to_dict
from .model import Vp2pNet, load_checkpoint, load_weights

_PREFIX = "net."


def _nodes(model) -> list[tuple[str, list[str]]]:
    """The graph's nodes as (op type, inputs), ``Identity`` nodes dropped and their outputs
    read as their inputs (a fresh trace has them; the shipped file's optimiser removed them)."""
    alias = {n.output[0]: n.input[0] for n in model.graph.node if n.op_type == "Identity"}

    def resolve(name: str) -> str:
        while name in alias:
            name = alias[name]
        return name

    return [(n.op_type, [resolve(i) for i in n.input]) for n in model.graph.node if n.op_type != "Identity"]


def _init_places(model, nodes) -> dict[tuple[int, int], str]:
    """(node index, input slot) -> initialiser name, for every initialiser a node reads."""
    inits = {i.name for i in model.graph.initializer}
    return {(n, j): name for n, (_, inputs) in enumerate(nodes) for j, name in enumerate(inputs) if name in inits}


def _stored_config(model, path: Path) -> dict:
    """The ``vp2p.config`` metadata of a loaded ONNX model, as JSON data."""
    meta = {p.key: p.value for p in model.metadata_props}
    if "vp2p.config" not in meta:
        raise ValueError(f"{path}: not a vp2p model (no 'vp2p.config' metadata)")
    return json.loads(meta["vp2p.config"])


def model_config(path: Path) -> Config:
    """The config an exported model was trained with (its ``vp2p.config`` metadata)."""
    import onnx

    if path.suffix != ".onnx":
        raise ValueError(f"{path}: a checkpoint needs --config (only an .onnx model carries its config)")
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    return make_config(_stored_config(onnx.load(str(path), load_external_data=False), path))


def _check_config(model, path: Path, cfg: Config) -> Config:
    """The config the model was exported with; an error unless its network is ``cfg``'s (the
    normalisation's statistics, ``model.sample_norm``, may differ: the weights are the same)."""
    # Through make_config, so that keys added since the export read as their defaults.
    stored = to_dict(make_config(_stored_config(model, path)))
    now = to_dict(cfg)

    def arch(d: dict) -> dict:
        return {k: v for k, v in d.get("model", {}).items() if k != "sample_norm"}

    if arch(stored) != arch(now):
        raise ValueError(f"{path}: the model's 'model' config differs from this run's (another architecture)")
    for key in ("pair", "plan"):
        a, b = stored.get("data", {}).get(key, {}), now.get("data", {}).get(key, {})
        if key == "plan" and a != b or key == "pair" and a.get("num_points") != b.get("num_points"):
            raise ValueError(f"{path}: the model's data.{key} config differs from this run's (another input)")
    return make_config(stored)


def _probe_network(cfg: Config) -> tuple[Vp2pNet, dict[str, int]]:
    """A network of ``cfg`` whose BatchNorm2d number i scales by exactly 1 / (2 + i)."""
    torch.manual_seed(cfg.seed + 1)
    net = Vp2pNet(cfg.model, bridge.resolve_plan_options(cfg.data.plan)).eval()
    bn_index = {}
    with torch.no_grad():
        # Every other parameter and statistic distinct, so that the exporter merges none of
        # them and each value names one parameter.
        for m in net.modules():
            if isinstance(m, nn.BatchNorm1d) and m.running_var is not None:
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.5, 0.5)
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 1.5)
        for p in net.parameters():
            if p.ndim == 1 and bool((p == p.flatten()[0]).all()):
                p.uniform_(-0.1, 0.1)
        bn2d = ((n, m) for n, m in net.named_modules() if isinstance(m, nn.BatchNorm2d) and m.running_var is not None)
        for i, (name, m) in enumerate(bn2d):
            m.weight.fill_(1.0)
            m.bias.zero_()
            m.running_mean.zero_()
            m.running_var.fill_((2.0 + i) ** 2 - m.eps)
            bn_index[name] = i
    return net, bn_index


def _which_parameter(value: np.ndarray, params: dict[str, np.ndarray], taken: set[str]) -> tuple[str, tuple[int, ...]] | None:
    """The probe parameter that ``value`` is, up to a permutation of its axes and a reshape
    (a transposed Linear, a sparse convolution's [K x Cin x Cout] weight laid out as
    [Cin x K*Cout]), among those not taken: (name, permutation)."""
    import itertools

    for name, p in params.items():
        if name in taken or p.size != value.size:
            continue
        for perm in itertools.permutations(range(p.ndim)):
            if np.array_equal(np.transpose(p, perm).reshape(value.shape), value):
                return name, perm
    return None


def _undo(shipped: np.ndarray, shape: tuple[int, ...], perm: tuple[int, ...]) -> np.ndarray:
    """The parameter of ``shape`` whose axes permuted by ``perm`` and reshaped gave ``shipped``."""
    permuted = shipped.reshape(tuple(shape[i] for i in perm))
    return np.transpose(permuted, np.argsort(perm))


def load_onnx_weights(target: Vp2pNet, path: Path, cfg: Config, calibration_pairs: int = 4, tol: float = 1e-3) -> dict:
    """Loads the weights of the exported model ``path`` into ``target`` (built from ``cfg``,
    the model's own architecture); returns a report (counts, parity). Raises ValueError when
    the model does not fit ``cfg`` or the weights read back do not reproduce it. The weights
    are read into a network of the model's own config (its normalisation included), checked,
    then copied into ``target``."""
    import onnx
    from onnx import numpy_helper

    from .data import FrameSource, PairDataset
    from .export import parity, sample_inputs, trace_graph

    model = onnx.load(str(path))
    cfg = _check_config(model, path, cfg)
    net = Vp2pNet(cfg.model, bridge.resolve_plan_options(cfg.data.plan))
    shipped = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}

    probe, bn_index = _probe_network(cfg)
    names = bridge.plan_array_names(cfg.data.plan)
    with tempfile.TemporaryDirectory() as tmp:
        probe_path = Path(tmp) / "probe.onnx"
        trace_graph(probe, names, sample_inputs(cfg, None, 0), probe_path)
        probe_model = onnx.load(str(probe_path))
    probe_inits = {i.name: numpy_helper.to_array(i) for i in probe_model.graph.initializer}
    probe_nodes, model_nodes = _nodes(probe_model), _nodes(model)
    if [op for op, _ in probe_nodes] != [op for op, _ in model_nodes]:
        raise ValueError(f"{path}: its graph is not the one this trainer exports for the config (exported by another version?)")
    places_probe, places_model = _init_places(probe_model, probe_nodes), _init_places(model, model_nodes)

    state = net.state_dict()
    params = {k: v.detach().cpu().numpy() for k, v in probe.state_dict().items() if v.dtype.is_floating_point}
    bn_of_index = {i: n for n, i in bn_index.items()}
    loaded: dict[str, np.ndarray] = {}
    folded: dict[str, tuple[str, np.ndarray]] = {}  # BatchNorm2d module -> (its conv's weight key, folded bias)
    taken: set[str] = set()
    for mname, v in shipped.items():
        key = mname[len(_PREFIX):]
        if mname.startswith(_PREFIX) and key in state:
            if tuple(v.shape) != tuple(state[key].shape):
                raise ValueError(f"{path}: {key} has shape {v.shape}, this config's {tuple(state[key].shape)}")
            loaded[key] = v
            taken.add(key)
    for place, pname in places_probe.items():
        mname = places_model.get(place)
        if mname is None:
            raise ValueError(f"{path}: the graphs differ at node {place[0]}")
        value, shipped_value = probe_inits[pname], shipped[mname]
        if value.shape != shipped_value.shape:
            raise ValueError(f"{path}: initialiser {mname} has shape {shipped_value.shape}, this config's {value.shape}")
        if pname.startswith(_PREFIX) and pname[len(_PREFIX):] in state:
            key = pname[len(_PREFIX):]
            if key not in loaded:
                # The model's exporter merged equal parameters (say untrained BatchNorm biases)
                # into one initialiser: the value at the same place is this parameter's.
                loaded[key] = shipped_value
                taken.add(key)
            continue
        op = probe_nodes[place[0]][0]
        if op == "Conv" and place[1] == 1:
            key, bn = _folded_conv(value, params, taken, bn_of_index)
            loaded[key] = shipped_value
            taken.add(key)
            if bn is not None:
                bias_name = places_model.get((place[0], 2))
                bias = shipped[bias_name] if bias_name else np.zeros(value.shape[0], np.float32)
                folded[bn] = (key, bias)
            continue
        if op == "Conv" and place[1] == 2:
            continue  # the folded bias, taken with its weight
        hit = _which_parameter(value, params, taken)
        if hit is None:
            if value.size <= 1 or not np.issubdtype(value.dtype, np.floating):
                continue  # a constant of the graph, not a parameter
            raise ValueError(f"{path}: initialiser {mname} {value.shape} matches no parameter of this config")
        key, perm = hit
        loaded[key] = _undo(shipped_value, tuple(state[key].shape), perm)
        taken.add(key)

    with torch.no_grad():
        for key, v in loaded.items():
            state[key].copy_(torch.from_numpy(np.array(v)).to(state[key].dtype).reshape(state[key].shape))
        modules = dict(net.named_modules())
        for bn, (_, bias) in folded.items():
            m = modules[bn]
            m.weight.fill_(1.0)
            m.running_mean.zero_()
            m.running_var.fill_(1.0 - m.eps)
            m.bias.copy_(torch.from_numpy(np.array(bias)))
    missing = [k for k, v in state.items() if v.dtype.is_floating_point and k not in loaded
               and not any(k.startswith(bn + ".") for bn in folded)]
    if missing:
        raise ValueError(f"{path}: no weights for {missing[:5]}{' ...' if len(missing) > 5 else ''}")

    # Statistics of each folded convolution's output, from the model's own eval-mode activations.
    keys, _ = FrameSource(cfg, None).split()
    pairs = PairDataset(cfg, None, keys, max(1, calibration_pairs), "eval")
    _calibrate(net, folded, [pairs[i] for i in range(len(pairs))])
    report = {"loaded": len(loaded), "folded_batchnorms": len(folded)}
    report["parity"] = parity(net, path, cfg, None, names, tol)
    load_weights(target, net.state_dict())
    return report


def load_weights_file(net: Vp2pNet, path: Path, cfg: Config) -> dict:
    """The weights of an exported ``.onnx`` model of ``cfg`` or of a checkpoint file into
    ``net`` (on the CPU); returns the checkpoint (``{}`` for a model)."""
    if Path(path).suffix == ".onnx":
        load_onnx_weights(net, Path(path), cfg)
        return {}
    return load_checkpoint(net, path)


def _folded_conv(value: np.ndarray, params: dict[str, np.ndarray], taken: set[str], bn_of_index: dict[int, str]) -> tuple[str, str | None]:
    """The probe convolution weight that ``value`` (a folded Conv weight) came from, and the
    BatchNorm2d folded into it (None: a convolution without one)."""
    for name, p in params.items():
        if name in taken or p.shape != value.shape or not name.endswith("weight"):
            continue
        mask = np.abs(p) > 1e-4
        if not mask.any():
            continue
        ratio = value[mask] / p[mask]
        r = float(np.median(ratio))
        if r <= 0 or np.max(np.abs(ratio - r)) > 1e-4 * r:
            continue
        if abs(r - 1.0) < 1e-5:
            return name, None
        i = round(1.0 / r - 2.0)
        if i in bn_of_index and abs(1.0 / (2.0 + i) - r) < 1e-5 * r:
            return name, bn_of_index[i]
    raise ValueError(f"a folded convolution weight {value.shape} matches no convolution of this config")


@torch.no_grad()
def _calibrate(net: Vp2pNet, folded: dict[str, tuple[str, np.ndarray]], items: list[dict]) -> None:
    """Sets each folded BatchNorm2d's statistics from its input on ``items`` (see the module
    docs); the eval-mode function does not change."""
    modules = dict(net.named_modules())
    sums: dict[str, list] = {bn: [0.0, 0.0, 0] for bn in folded}
    hooks = []
    for bn in folded:
        def hook(_m, inp, _out, bn=bn):
            x = inp[0].double()
            s = sums[bn]
            s[0] = s[0] + x.sum(dim=(0, 2, 3))
            s[1] = s[1] + (x * x).sum(dim=(0, 2, 3))
            s[2] += x.shape[0] * x.shape[2] * x.shape[3]
        hooks.append(modules[bn].register_forward_hook(hook))
    net.eval()
    try:
        for it in items:
            net(it["image"], it["point_features"], it["plan"])
    finally:
        for h in hooks:
            h.remove()
    for bn, (_, bias) in folded.items():
        m = modules[bn]
        total, sq, n = sums[bn]
        mean = total / n
        std = torch.sqrt(torch.clamp(sq / n - mean * mean, min=1e-6))
        m.running_mean.copy_(mean.float())
        m.running_var.copy_((std * std - m.eps).clamp(min=1e-8).float())
        m.weight.copy_(std.float())
        m.bias.copy_((mean + torch.from_numpy(bias).double()).float())
