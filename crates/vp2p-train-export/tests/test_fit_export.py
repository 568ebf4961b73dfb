"""A tiny fit on synthetic scenes (loss goes down, resume), then its ONNX export (names,
metadata, parity with ONNX Runtime on pairs not traced)."""

import csv
import json

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from vp2p_train import bridge
from vp2p_train.cli import main as cli_main
from vp2p_train.config import make_config
from vp2p_train.data import to_tensors
from vp2p_train.export import OUTPUTS, export_run
from vp2p_train.fit import fit
from vp2p_train.model import build_model
from vp2p_train.validation import revalidate

FIT = {"seed": 2, "preset": "tiny", "optim": {"epochs": 3, "pairs_per_epoch": 6, "batch_size": 1, "lr": 3e-3, "val_pairs": 1}}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    fit(make_config(FIT), None, run, progress=False)
    return run


def _rows(run):
    with open(run / "log.csv") as f:
        return list(csv.DictReader(f))


def test_tiny_fit_lowers_its_loss(tiny_run):
    run = tiny_run
    rows = _rows(run)
    assert len(rows) == 3
    first = float(rows[0]["train_descriptor"]) + float(rows[0]["train_detection"])
    last = float(rows[-1]["train_descriptor"]) + float(rows[-1]["train_detection"])
    assert last < first, (first, last)
    for r in rows:
        assert np.isfinite(float(r["train_total"])) and np.isfinite(float(r["val_loss_total"]))
        assert 0 <= float(r["val_acc"]) <= 1 and float(r["val_rte_m"]) >= 0
        assert 0 <= float(r["val_match_top1"]) <= 1
    assert (run / "loss.png").stat().st_size > 1000
    assert json.loads((run / "config.json").read_text())["seed"] == 2


def test_resume_extends_the_run(tiny_run, tmp_path):
    run = tiny_run
    cfg = make_config({**FIT, "optim": {**FIT["optim"], "epochs": 4}})
    fit(cfg, None, run, resume=True, progress=False)
    rows = _rows(run)
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4]
    assert int(rows[-1]["step"]) == 4 * 6
    other = make_config({**FIT, "optim": {**FIT["optim"], "lr": 1.0}})
    with pytest.raises(ValueError, match="differs"):
        fit(other, None, run, resume=True, progress=False)
    # A run written before a config key existed resumes, the key at its default.
    stored = json.loads((run / "config.json").read_text())
    del stored["optim"]["autocast"]
    (run / "config.json").write_text(json.dumps(stored))
    fit(make_config({**FIT, "optim": {**FIT["optim"], "epochs": 5}}), None, run, resume=True, progress=False)
    assert [int(r["epoch"]) for r in _rows(run)] == [1, 2, 3, 4, 5]


def test_frozen_parts_keep_their_weights(tiny_run, tmp_path):
    cfg = make_config({**FIT, "optim": {**FIT["optim"], "epochs": 1, "val_pairs": 0, "freeze": ["pixel", "heads"]}})
    fit(cfg, None, tmp_path / "frozen", progress=False, init=tiny_run / "checkpoint.pt")
    before = torch.load(tiny_run / "checkpoint.pt", weights_only=False)["model"]
    after = torch.load(tmp_path / "frozen" / "checkpoint.pt", weights_only=False)["model"]
    frozen = ("pixel.", "pixel_desc.", "point_desc.", "pixel_overlap.", "point_overlap.")
    for k, v in after.items():
        if k.startswith(frozen) and v.dtype.is_floating_point:
            assert torch.equal(v, before[k]), k
    assert any(not torch.equal(v, before[k]) for k, v in after.items() if k.startswith("voxel.") and v.dtype.is_floating_point)
    with pytest.raises(ValueError, match="freeze"):
        make_config({**FIT, "optim": {**FIT["optim"], "freeze": ["eyes"]}})


def test_freezing_the_weights_trains_the_normalisation_layers_alone(tiny_run, tmp_path):
    cfg = make_config({**FIT, "optim": {**FIT["optim"], "epochs": 1, "val_pairs": 0, "freeze": ["weights"]}})
    fit(cfg, None, tmp_path / "norms", progress=False, init=tiny_run / "checkpoint.pt")
    before = torch.load(tiny_run / "checkpoint.pt", weights_only=False)["model"]
    after = torch.load(tmp_path / "norms" / "checkpoint.pt", weights_only=False)["model"]
    net = build_model(cfg)
    norms = {f"{name}.{p}" for name, m in net.named_modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)
             for p in ("weight", "bias")}
    assert norms and all(k in after for k in norms)
    for k, v in after.items():
        if k not in norms and v.dtype.is_floating_point and not k.endswith(("running_mean", "running_var")):
            assert torch.equal(v, before[k]), k
    assert sum(not torch.equal(after[k], before[k]) for k in norms) > len(norms) // 2


def test_weight_average_is_what_validation_and_best_keep(tiny_run, tmp_path):
    cfg = make_config({**FIT, "optim": {**FIT["optim"], "epochs": 1, "ema": 0.9}})
    run = tmp_path / "ema"
    fit(cfg, None, run, progress=False, init=tiny_run / "checkpoint.pt")
    start = torch.load(tiny_run / "checkpoint.pt", weights_only=False)["model"]
    ck = torch.load(run / "checkpoint.pt", weights_only=False)
    raw, best = ck["model"], torch.load(run / "best.pt", weights_only=False)["model"]
    assert "ema" in ck and set(best) == set(raw)
    floats = [k for k, v in raw.items() if v.dtype.is_floating_point and not k.endswith(("running_mean", "running_var"))]
    # Six steps at decay 0.9 keep 0.9^6 = 53 % of the starting weights in the average.
    moved_raw = sum(float((raw[k] - start[k]).norm()) for k in floats)
    moved_avg = sum(float((best[k] - start[k]).norm()) for k in floats)
    assert 0 < moved_avg < 0.8 * moved_raw, (moved_avg, moved_raw)
    # Validation scored the average: the run's own figure is the average's (best.pt) rescored.
    again = revalidate(run, [run / "best.pt"])[0]
    assert again["val_loss_total"] == pytest.approx(float(_rows(run)[0]["val_loss_total"]), rel=1e-4)
    # Resume goes on with the stored average (one update at the start, one per step).
    assert int(ck["ema"]["n_averaged"]) == 1 + 6
    fit(make_config({**FIT, "optim": {**FIT["optim"], "epochs": 2, "ema": 0.9}}), None, run, resume=True, progress=False)
    assert [int(r["epoch"]) for r in _rows(run)] == [1, 2]
    assert int(torch.load(run / "checkpoint.pt", weights_only=False)["ema"]["n_averaged"]) == 1 + 12
    for bad in (1.0, -0.1):
        with pytest.raises(ValueError, match="ema"):
            make_config({**FIT, "optim": {**FIT["optim"], "ema": bad}})


def test_validate_rescores_a_checkpoint_as_the_run_did(tiny_run, capsys):
    last = _rows(tiny_run)[-1]
    assert cli_main(["validate", str(tiny_run), str(tiny_run / "checkpoint.pt")]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["epoch"] == int(last["epoch"])
    for k in ("val_loss_total", "val_match_top1", "val_acc"):
        assert row[k] == pytest.approx(float(last[k]), abs=2e-4), k
    assert cli_main(["validate", str(tiny_run), str(tiny_run / "missing.pt")]) == 2


def test_init_starts_from_another_runs_weights(tiny_run, tmp_path):
    from vp2p_train.model import build_model

    src = torch.load(tiny_run / "checkpoint.pt", weights_only=False)["model"]
    # lr 1e-12: the new run's weights stay those it started from.
    optim = {**FIT["optim"], "epochs": 1, "pairs_per_epoch": 1, "lr": 1e-12, "min_lr": 1e-12, "weight_decay": 0.0}
    cfg = make_config({**FIT, "optim": optim})
    fit(cfg, None, tmp_path / "b", progress=False, init=tiny_run / "checkpoint.pt")
    got = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=False)["model"]
    # The learned weights (batch-norm statistics move with every forward pass in training mode).
    learned = [k for k in src if not k.endswith(("running_mean", "running_var", "num_batches_tracked"))]
    assert len(learned) > 10
    for k in learned:
        torch.testing.assert_close(got[k], src[k], msg=k)
    other = make_config({**FIT, "model": {"head": {"descriptor_dim": 16}}})
    torch.save({"model": build_model(other).state_dict()}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="does not fit"):
        fit(cfg, None, tmp_path / "c", progress=False, init=tmp_path / "other.pt")
    with pytest.raises(ValueError, match="--init"):
        fit(cfg, None, tmp_path / "b", resume=True, progress=False, init=tiny_run / "checkpoint.pt")


@pytest.fixture(scope="module")
def exported(tiny_run, tmp_path_factory):
    run = tiny_run
    out = tmp_path_factory.mktemp("onnx") / "model.onnx"
    rep = export_run(run, out)
    state = torch.load(run / "checkpoint.pt", weights_only=False)["model"]
    return out, rep, state


def test_export_names_metadata_and_parity(exported):
    out, rep, _ = exported
    cfg = make_config(FIT)
    names = bridge.plan_array_names(cfg.data.plan)
    m = onnx.load(str(out))
    onnx.checker.check_model(m)
    assert [i.name for i in m.graph.input] == ["image", "point_features", *names]
    assert [o.name for o in m.graph.output] == OUTPUTS
    assert m.opset_import[0].version == 17
    meta = {p.key: p.value for p in m.metadata_props}
    assert meta["vp2p.plan_version"] == str(bridge.PLAN_VERSION)
    assert json.loads(meta["vp2p.plan_options"]) == bridge.resolve_plan_options(cfg.data.plan)
    pair = json.loads(meta["vp2p.pair_options"])
    assert (pair["crop_height"], pair["crop_width"]) == (160, 512)
    assert json.loads(meta["vp2p.config"])["preset"] == "tiny" and meta["vp2p.git_revision"]
    # Nothing restates the options or the inference settings.
    from vp2p_train.export import RESTATED_KEYS

    assert not set(meta) & set(RESTATED_KEYS)
    # The inference settings validation used, in the form vp2p-core reads.
    from vp2p_train.config import inference_settings

    assert json.loads(meta["vp2p.inference"]) == inference_settings(cfg.eval)
    assert json.loads(meta["vp2p.inference"])["matcher"]["score_threshold"] == 0.95
    assert json.loads(meta["vp2p.inference"])["pnp"] == {"solver": "upright", "max_iterations": 10000, "threshold_px": 1.0,
                                                         "local_optimization": False, "refine": False}
    assert max(rep["parity"]["max_abs_diff"].values()) < 1e-4
    # Where the training camera sees the ground: about 1.65 m below it (the synthetic rig),
    # the normal within a few degrees of the camera's y axis.
    nx, ny, nz, d = (float(v) for v in meta["vp2p.ground_plane"].split(","))
    assert abs(nx * nx + ny * ny + nz * nz - 1.0) < 1e-5 and ny > 0.99 and 1.3 < d < 2.0, meta["vp2p.ground_plane"]
    assert rep["ground_plane"] is not None


def test_export_has_dynamic_point_and_voxel_counts(exported, synth_frame):
    """Another frame, another point count: ONNX Runtime still agrees with PyTorch."""
    out, _, state = exported
    cfg = make_config(FIT)
    names = bridge.plan_array_names(cfg.data.plan)
    pair = bridge.make_pair(synth_frame, 99, "eval", {"num_points": 3000}, cfg.data.plan)
    t = to_tensors(pair)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    feed = {"image": t["image"].numpy(), "point_features": t["point_features"].numpy(), **{n: t["plan"][n].numpy() for n in names}}
    got = dict(zip(OUTPUTS, sess.run(OUTPUTS, feed)))
    assert got["point_descriptors"].shape == (3000, cfg.model.head.descriptor_dim)
    assert got["pixel_scores"].shape == (40 * 128,)
    from vp2p_train.export import ExportGraph
    from vp2p_train.model import Vp2pNet

    net = Vp2pNet(cfg.model, bridge.resolve_plan_options(cfg.data.plan))
    net.load_state_dict(state)
    with torch.no_grad():
        ref = ExportGraph(net.eval(), names)(t["image"], t["point_features"], *[t["plan"][n] for n in names])
    for name, r in zip(OUTPUTS, ref):
        assert np.max(np.abs(got[name] - r.numpy())) < 1e-4, name
    np.testing.assert_allclose(np.linalg.norm(got["point_descriptors"], axis=1), 1.0, atol=1e-5)


def test_retune_changes_only_the_inference_settings(exported, tmp_path, capsys):
    out, _, _ = exported
    new = tmp_path / "retuned.onnx"
    assert cli_main(["retune", str(out), "--out", str(new), "--score-threshold", "0.8", "--max-points", "9000"]) == 0
    assert json.loads(capsys.readouterr().out)["changed"] == {"score_threshold": [0.95, 0.8], "max_points": [8500, 9000]}
    a, b = onnx.load(str(out)), onnx.load(str(new))
    assert a.graph == b.graph
    ma, mb = ({p.key: p.value for p in m.metadata_props} for m in (a, b))
    assert json.loads(mb["vp2p.config"])["eval"]["score_threshold"] == 0.8
    assert {k for k in ma if ma[k] != mb[k]} == {"vp2p.inference", "vp2p.config"} and set(ma) == set(mb)
    matcher = json.loads(mb["vp2p.inference"])["matcher"]
    assert (matcher["score_threshold"], matcher["max_points"]) == (0.8, 9000)
    # A model of an older export (no vp2p.inference, the options restated under keys of their
    # own) gains the settings and loses the restated keys.
    from vp2p_train.export import RESTATED_KEYS

    legacy = onnx.load(str(out))
    keep = [p for p in legacy.metadata_props if p.key != "vp2p.inference"]
    del legacy.metadata_props[:]
    legacy.metadata_props.extend(keep)
    for key in RESTATED_KEYS:
        e = legacy.metadata_props.add()
        e.key, e.value = key, "1"
    onnx.save(legacy, str(tmp_path / "legacy.onnx"))
    args = ["retune", str(tmp_path / "legacy.onnx"), "--out", str(tmp_path / "p3p.onnx"), "--solver", "p3p", "--refine", "true"]
    assert cli_main(args) == 0
    assert json.loads(capsys.readouterr().out)["changed"] == {"solver": ["upright", "p3p"], "refine": [False, True]}
    mp = {p.key: p.value for p in onnx.load(str(tmp_path / "p3p.onnx")).metadata_props}
    assert (json.loads(mp["vp2p.inference"])["pnp"]["solver"], json.loads(mp["vp2p.inference"])["pnp"]["refine"]) == ("p3p", True)
    assert not set(mp) & set(RESTATED_KEYS)
    # The ground plane fitted anew on the recorded config's training frames, as the export does.
    from vp2p_train.export import training_ground_plane

    assert cli_main(["retune", str(new), "--out", str(new), "--refit-ground", "synthetic"]) == 0
    want = ",".join(f"{v:.6f}" for v in training_ground_plane(make_config(FIT), None))
    assert json.loads(capsys.readouterr().out)["changed"] == {"ground_plane": [mb["vp2p.ground_plane"], want]}
    assert {p.key: p.value for p in onnx.load(str(new)).metadata_props}["vp2p.ground_plane"] == want
    # The training camera's focal length, into the pair options and the recorded config.
    assert cli_main(["retune", str(out), "--out", str(tmp_path / "focal.onnx"), "--focal-px", "180.5"]) == 0
    assert json.loads(capsys.readouterr().out)["changed"] == {"focal_px": [0.0, 180.5]}
    mf = {p.key: p.value for p in onnx.load(str(tmp_path / "focal.onnx")).metadata_props}
    assert json.loads(mf["vp2p.pair_options"])["focal_px"] == 180.5
    assert json.loads(mf["vp2p.config"])["data"]["pair"]["focal_px"] == 180.5
    assert cli_main(["retune", str(out), "--out", str(new), "--focal-px", "-1"]) == 2
    assert "focal_px" in capsys.readouterr().err
    # Out of range, unknown, or not a vp2p model: exit code 2 and the reason.
    assert cli_main(["retune", str(out), "--out", str(new), "--score-threshold", "1.5"]) == 2
    assert "out of range" in capsys.readouterr().err
    assert cli_main(["retune", str(tmp_path / "none.onnx"), "--out", str(new)]) == 2
    assert "none.onnx" in capsys.readouterr().err
    bare = onnx.load(str(out))
    del bare.metadata_props[:]
    onnx.save(bare, str(tmp_path / "bare.onnx"))
    assert cli_main(["retune", str(tmp_path / "bare.onnx"), "--out", str(new), "--max-pixels", "10"]) == 2
    assert "not a vp2p model" in capsys.readouterr().err


def test_cli_config_and_errors(tmp_path, capsys):
    assert cli_main(["config", "--preset", "tiny", "--seed", "4"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["seed"] == 4 and cfg["preset"] == "tiny"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"preset": "tiny"}))
    assert cli_main(["fit", "--config", str(bad), "--out", str(tmp_path / "r")]) == 2
    bad.write_text(json.dumps({"seed": 1, "preset": "tiny", "optim": {"epoch": 3}}))
    assert cli_main(["fit", "--config", str(bad), "--out", str(tmp_path / "r")]) == 2


def test_bench_breaks_a_step_down_and_runs_under_bf16_autocast(capsys):
    from vp2p_train.step_bench import step_time

    row = step_time("tiny", steps=1, breakdown=True)
    parts = row["breakdown_cpu_seconds"]
    branches = {f"{b}_{p}" for b in ("pixel", "point", "voxel") for p in ("forward", "backward")}
    assert set(parts) == branches | {"losses_forward_backward", "adamw"}
    assert all(v >= 0 for v in parts.values()) and row["autocast"] == "off"
    # The parts are those of one step: their sum is of the order of the step's CPU time.
    assert 0.3 * row["cpu_seconds_per_step"] < sum(parts.values()) < 3.0 * row["cpu_seconds_per_step"]
    bf16 = step_time("tiny", steps=1, overrides={"optim": {"autocast": "bf16"}})
    assert bf16["autocast"] == "bf16" and bf16["cpu_seconds_per_step"] > 0
    with pytest.raises(ValueError, match="autocast"):
        make_config({"seed": 1, "preset": "tiny", "optim": {"autocast": "fp8"}})


def test_bf16_autocast_trains_finite_losses():
    from vp2p_train.data import FrameSource, PairDataset
    from vp2p_train.fit import train_step
    from vp2p_train.model import build_model

    cfg = make_config({"seed": 3, "preset": "tiny", "optim": {"autocast": "bf16"}})
    model = build_model(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    keys, _ = FrameSource(cfg, None).split()
    item = PairDataset(cfg, None, keys[:1], 1, "train")[0]
    losses = train_step(model, opt, [item], cfg, torch.Generator().manual_seed(0), torch.device("cpu"))
    assert all(np.isfinite(v) for v in losses.values()) and losses["total"] > 0
    # The weights stay float32 and moved.
    assert all(p.dtype == torch.float32 for p in model.parameters())


def test_dataloader_workers_give_the_same_pairs():
    """Worker processes (spawned: no Rust thread pool is forked) build the very same pairs."""
    from torch.utils.data import DataLoader
    from vp2p_train.data import FrameSource, PairDataset, identity_collate

    cfg = make_config({"seed": 8, "preset": "tiny", "data": {"workers": 1}})
    keys, _ = FrameSource(cfg, None).split()
    ds = PairDataset(cfg, None, keys[:1], 2, "train")
    loader = DataLoader(ds, batch_size=1, collate_fn=identity_collate, num_workers=1, multiprocessing_context="spawn")
    got = [b[0] for b in loader]
    for i, item in enumerate(got):
        ref = ds[i]
        torch.testing.assert_close(item["point_features"], ref["point_features"])
        torch.testing.assert_close(item["plan"]["v0_kmap_in"], ref["plan"]["v0_kmap_in"])


def test_training_epochs_walk_through_every_frame():
    """Epochs shorter than the frame list go on where the last one stopped: every pass over the
    frames visits each key once (in a seeded shuffled order), and no draw repeats a pair seed."""
    from vp2p_train.data import FrameKey, PairDataset

    cfg = make_config({"seed": 3, "preset": "tiny"})
    keys = [FrameKey("synthetic", f"t{s:02d}", i, "2") for s in range(5) for i in range(2)]  # 10 keys
    draws = [PairDataset(cfg, None, keys, 4, "train", epoch).key_of(i) for epoch in range(5) for i in range(4)]
    seen = [k for k, _ in draws]
    assert set(seen[:10]) == set(keys) and set(seen[10:20]) == set(keys)
    assert seen[:10] != seen[10:20], "each pass gets its own order"
    assert len({s for _, s in draws}) == len(draws)
    again = [PairDataset(cfg, None, keys, 4, "train", epoch).key_of(i) for epoch in range(5) for i in range(4)]
    assert again == draws
    val = PairDataset(cfg, None, keys, 12, "eval")
    assert [val.key_of(i)[0] for i in range(12)] == keys + keys[:2]


def test_torchrun_data_parallel_fit(tmp_path):
    """Two CPU processes under torchrun (DDP, gloo): each takes its share of the epoch's pairs,
    the run trains, and rank 0 validates and writes the folder."""
    import subprocess
    import sys

    cfg = tmp_path / "ddp.json"
    optim = {"epochs": 1, "pairs_per_epoch": 4, "batch_size": 1, "val_pairs": 1, "threads": 1}
    cfg.write_text(json.dumps({"seed": 4, "preset": "tiny", "optim": optim}))
    run = tmp_path / "run"
    env = {**__import__("os").environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                        "-m", "vp2p_train.cli", "fit", "--config", str(cfg), "--data", "synthetic", "--out", str(run), "--no-progress"],
                       check=False, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = _rows(run)
    assert len(rows) == 1 and int(rows[0]["step"]) == 2  # 4 pairs, 2 ranks, batch 1: 2 steps each
    assert np.isfinite(float(rows[0]["train_total"])) and "val_loss_total" in rows[0]
    assert (run / "checkpoint.pt").is_file()


def test_init_from_an_exported_model_reproduces_it(exported, tmp_path):
    """--init MODEL.onnx: the weights read back from the ONNX file (folded convolutions and
    batch norms undone) give the exported function, and a run starts from them."""
    from vp2p_train.data import FrameSource, PairDataset
    from vp2p_train.model import build_model
    from vp2p_train.onnx_weights import load_onnx_weights

    out, _, state = exported
    cfg = make_config(FIT)
    net = build_model(cfg)
    rep = load_onnx_weights(net, out, cfg)
    assert rep["folded_batchnorms"] > 0 and max(rep["parity"]["max_abs_diff"].values()) < 1e-3
    got = net.state_dict()
    by_name = [k for k in state if ".bn" not in k and "conv" not in k and "stem" not in k and "short" not in k
               and state[k].dtype.is_floating_point]
    assert len(by_name) > 10
    for k in by_name:
        torch.testing.assert_close(got[k], state[k], msg=k)
    ref = build_model(cfg)
    ref.load_state_dict(state)
    keys, _ = FrameSource(cfg, None).split()
    item = PairDataset(cfg, None, keys, 1, "eval")[0]
    net.eval(), ref.eval()
    with torch.no_grad():
        a = net(item["image"], item["point_features"], item["plan"])
        b = ref(item["image"], item["point_features"], item["plan"])
    for k in ("pixel_descriptors", "pixel_scores", "point_descriptors", "point_scores"):
        torch.testing.assert_close(a[k], b[k], atol=1e-4, rtol=1e-4, msg=k)
    cfg1 = make_config({**FIT, "optim": {**FIT["optim"], "epochs": 1, "pairs_per_epoch": 1}})
    fit(cfg1, None, tmp_path / "from-onnx", progress=False, init=out)
    assert (tmp_path / "from-onnx" / "checkpoint.pt").is_file()
    other = make_config({**FIT, "model": {"head": {"descriptor_dim": 16}}})
    with pytest.raises(ValueError, match="another architecture"):
        load_onnx_weights(build_model(other), out, other)
    # A model exported before a model key existed: the missing key reads as its default, the
    # same architecture.
    old = onnx.load(str(out))
    for p in old.metadata_props:
        if p.key == "vp2p.config":
            c = json.loads(p.value)
            del c["model"]["use_voxel_branch"]
            p.value = json.dumps(c)
    onnx.save(old, str(tmp_path / "older.onnx"))
    load_onnx_weights(build_model(cfg), tmp_path / "older.onnx", cfg)


def test_sample_norm_uses_each_pairs_own_statistics(exported, tmp_path):
    """model.sample_norm: BatchNorm normalises by the pair's own statistics in eval mode as in
    training (no running statistics), the export computes the same, and a batch-norm model's
    weights (checkpoint or ONNX) load into it."""
    from vp2p_train.data import FrameSource, PairDataset
    from vp2p_train.export import export_model
    from vp2p_train.model import build_model, load_weights
    from vp2p_train.onnx_weights import load_onnx_weights

    out, _, state = exported
    cfg = make_config({**FIT, "model": {"sample_norm": True}})
    net = build_model(cfg)
    assert not any("running" in k for k in net.state_dict())
    load_weights(net, state)
    keys, _ = FrameSource(cfg, None).split()
    item = PairDataset(cfg, None, keys, 1, "eval")[0]
    with torch.no_grad():
        a = net.train()(item["image"], item["point_features"], item["plan"])
        b = net.eval()(item["image"], item["point_features"], item["plan"])
    torch.testing.assert_close(a["point_descriptors"], b["point_descriptors"])
    torch.testing.assert_close(a["pixel_scores"], b["pixel_scores"])
    rep = export_model(net, cfg, tmp_path / "sample.onnx")
    assert max(rep["parity"]["max_abs_diff"].values()) < 1e-4
    ops = {n.op_type for n in onnx.load(str(tmp_path / "sample.onnx")).graph.node}
    assert "InstanceNormalization" in ops and "BatchNormalization" not in ops
    fresh = build_model(cfg)
    assert load_onnx_weights(fresh, out, cfg)["folded_batchnorms"] > 0
    assert load_onnx_weights(fresh, tmp_path / "sample.onnx", cfg)["folded_batchnorms"] == 0
    with pytest.raises(RuntimeError):
        load_weights(fresh, {**state, "pixel.stem.0.weight": torch.zeros(1)})


def test_validation_registers_as_vp2p_register_does(exported, tmp_path):
    """The trainer's validation (PyTorch's outputs into vp2p-core's stages 4-6 at the config's
    inference settings) finds, on the same pairs, the pose that the registrar of
    ``vp2p register`` finds with the exported model (ONNX Runtime, the plan built anew, the
    settings read from the model's ``vp2p.inference``): with the default settings, and with
    another pipeline recorded by ``retune`` (arg-max matcher, P3P with local optimisation,
    the refinement) and validated with the same ``eval`` section."""
    from vp2p_train.data import FrameSource, PairDataset
    from vp2p_train.export import retune
    from vp2p_train.model import build_model
    from vp2p_train.validation import match_and_register

    out, _, state = exported
    other = {"matcher": "arg_max", "solver": "p3p", "local_optimization": True, "refine": True, "min_kept": 64}
    retune(out, tmp_path / "other.onnx", **other)
    found = 0
    for model, eval_section in ((out, {}), (tmp_path / "other.onnx", other)):
        cfg = make_config({**FIT, "eval": eval_section})
        net = build_model(cfg)
        net.load_state_dict(state)
        net.eval()
        keys, _ = FrameSource(cfg, None).split()
        for i, item in enumerate(PairDataset(cfg, None, keys, 3, "eval")[j] for j in range(3)):
            with torch.no_grad():
                t = net(item["image"], item["point_features"], item["plan"])
            via_trainer = match_and_register(t, item, cfg)
            via_register = bridge.register_prepared(model, item["image"].numpy(), item["point_features"].numpy(), item["grid_K"].numpy(),
                                                    (item["grid_width"], item["grid_height"]))
            assert via_register["found"] == via_trainer["found"], (model.name, i, via_register["reason"])
            if via_register["found"]:
                found += 1
                err = bridge.pose_error(via_register["cam_from_world"], item["cam_from_perturbed"])
                assert abs(err["rte_m"] - via_trainer["rte_m"]) < 1e-3, (model.name, i)
                assert abs(err["rre_deg"] - via_trainer["rre_deg"]) < 1e-2, (model.name, i)
                assert via_register["num_inliers"] == via_trainer["inliers"], (model.name, i)
            else:
                assert via_register["reason"]
    print(f"poses found: {found} of 6")
    assert found > 0
    o = {k: t[k].numpy() for k in ("pixel_descriptors", "pixel_scores", "point_descriptors", "point_scores")}
    with pytest.raises(bridge.Vp2pError, match="settings"):
        bridge.register_outputs(o["pixel_descriptors"], o["pixel_scores"], o["point_descriptors"], o["point_scores"],
                                item["points"].numpy(), item["grid_K"].numpy(), (item["grid_width"], item["grid_height"]), {})


def test_diagnose_reports_overlap_and_matching_per_source(exported, tiny_run, capsys):
    from vp2p_train.diagnose import roc_auc

    label = torch.tensor([False, True, False, True])
    assert roc_auc(torch.tensor([0.1, 0.9, 0.2, 0.8]), label) == 1.0
    assert roc_auc(torch.tensor([0.9, 0.1, 0.8, 0.2]), label) == 0.0
    assert roc_auc(torch.tensor([0.1, 0.2, 0.3, 0.4]), label) == 0.75
    assert np.isnan(roc_auc(torch.tensor([0.1, 0.2]), torch.tensor([True, True])))
    out, _, _ = exported
    assert cli_main(["diagnose", "--model", str(out), "--data", "synthetic", "--pairs", "2"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["source"] == "synthetic" and row["pairs"] == 2
    for k in ("point_auc", "pixel_auc", "match_top1", "match_top1_true_cells", "point_precision", "pixel_precision", "points_in_image",
              "match_inliers"):
        assert 0.0 <= row[k] <= 1.0, k
    assert row["match_pairs"] >= 1
    # NaN where no matched point of the (barely trained) model lies in the image.
    for k in ("match_row_ok", "match_col_ok"):
        assert np.isnan(row[k]) or 0.0 <= row[k] <= 1.0, k
    # A checkpoint needs its config; a missing model is one line and exit 2.
    assert cli_main(["diagnose", "--model", str(tiny_run / "checkpoint.pt"), "--data", "synthetic", "--pairs", "1"]) == 2
    assert cli_main(["diagnose", "--model", str(tiny_run / "checkpoint.pt"), "--config", str(tiny_run / "config.json"),
                     "--data", "synthetic", "--pairs", "1"]) == 0
    assert cli_main(["diagnose", "--model", str(out) + ".missing", "--data", "synthetic"]) == 2


def test_match_inliers_scores_the_pipeline_matches_against_the_projections():
    from vp2p_train.config import EvalConfig
    from vp2p_train.diagnose import match_inliers

    g = torch.Generator().manual_seed(0)
    w, h, c = 8, 4, 16
    pix = torch.nn.functional.normalize(torch.randn(w * h, c, generator=g), dim=1)
    # One point in every cell (its descriptor its cell's), and 8 outside the image.
    cells = torch.cat([torch.arange(w * h), torch.full((8,), -1)])
    pts = torch.cat([pix, torch.nn.functional.normalize(torch.randn(8, c, generator=g), dim=1)])
    item = {"grid_width": w, "point_cell": cells, "points": torch.randn(len(cells), 3, generator=g)}
    e = EvalConfig(min_kept=0)

    def out(pixel_desc):
        return {"pixel_descriptors": pixel_desc, "pixel_scores": torch.ones(w * h), "point_descriptors": pts,
                "point_scores": torch.ones(len(cells))}

    keys = ("match_inliers", "match_pairs", "match_row_ok", "match_col_ok", "match_row_offset")
    f = match_inliers(out(pix), item, 1.0, e)
    assert tuple(f[k] for k in keys) == (1.0, w * h, 1.0, 1.0, 0.0)
    # Each pixel's descriptor moved three columns along: every match lands 3 cells off, in its row.
    shifted = pix.view(h, w, c).roll(3, dims=1).reshape(w * h, c)
    f = match_inliers(out(shifted), item, 1.0, e)
    assert tuple(f[k] for k in keys) == (0.0, w * h, 1.0, 0.0, 0.0)
    # Within a radius of 3 cells: the 5 columns of 8 where the roll did not wrap round (5 cells off).
    assert match_inliers(out(shifted), item, 3.0, e)["match_inliers"] == 5 / 8
    # Moved one row down: each pixel matches the point of the row above (row offset +1), but the
    # top row's pixels, which match the bottom row's points (-3): the median is +1.
    down = pix.view(h, w, c).roll(1, dims=0).reshape(w * h, c)
    f = match_inliers(out(down), item, 0.0, e)
    assert (f["match_row_ok"], f["match_col_ok"], f["match_row_offset"]) == (0.0, 1.0, 1.0)
