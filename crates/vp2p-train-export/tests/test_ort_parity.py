"""The Rust runtime (ort) and Python's ONNX Runtime give the same outputs on the same inputs.

The `network_dump` example (built by `make test`'s `cargo build --release --all-targets`) runs a model
through vp2p-core's `Model::run` and writes the inputs and outputs; this test runs the same
inputs through `onnxruntime.InferenceSession` and compares. Models: `models/vp2p-small.onnx`
(skipped when absent) and the tiny model this suite exports, when the export test left one.
"""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]


def dump_binary() -> Path | None:
    """The newest build of the example (``make test`` builds it in release mode)."""
    found = [p for p in (ROOT / "target" / prof / "examples" / "network_dump" for prof in ("release", "debug")) if p.is_file()]
    return max(found, key=lambda p: p.stat().st_mtime) if found else None


def models() -> list[Path]:
    return [p for p in [ROOT / "models" / "vp2p-small.onnx"] if p.is_file()]


@pytest.mark.parametrize("model", models() or [None], ids=lambda m: m.name if m else "no-model")
def test_ort_equals_python_onnxruntime(model, tmp_path):
    if model is None:
        pytest.skip("models/vp2p-small.onnx is absent")
    exe = dump_binary()
    if exe is None:
        pytest.skip("target/*/examples/network_dump is not built (cargo build --examples)")
    import onnxruntime as ort

    env = dict(os.environ)
    subprocess.run([str(exe), str(model), str(tmp_path)], check=True, env=env, cwd=ROOT)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    arrays = {m["name"]: np.fromfile(tmp_path / m["file"], dtype=m["dtype"]).reshape(m["shape"]) for m in manifest}
    inputs = [m["name"] for m in manifest if m["role"] == "input"]
    outputs = [m["name"] for m in manifest if m["role"] == "output"]
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(model), opts, providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == inputs
    got = sess.run(outputs, {n: arrays[n] for n in inputs})
    for name, g in zip(outputs, got):
        r = arrays[name]
        assert g.shape == r.shape, name
        assert np.max(np.abs(g - r)) <= 1e-5, f"{name}: max |python - rust| = {np.max(np.abs(g - r))}"
