"""vp2p-train pack / unpack (frames for a remote GPU host) and the float16 snapshots that such
a run copies back, on a KITTI odometry folder written from synthetic frames (two cameras)."""

import json

import numpy as np
import pytest
import torch
from PIL import Image
from vp2p_train import bridge
from vp2p_train.cli import main as cli_main
from vp2p_train.config import make_config
from vp2p_train.fit import fit
from vp2p_train.pack import pack, read_manifest, unpack, voxel_centroids

BASELINE = np.array([-0.54, 0.0, 0.0])


def _write_two_camera_sequence(root, frames, name="00", shift=0.0):
    """KITTI odometry ``sequences/NAME``: the frames' images as cameras 2 and 3 (camera 3 shifted
    by ``BASELINE``), ``Tr`` the frames' ``cam_from_lidar`` (its x translation plus ``shift``)."""
    seq = root / "sequences" / name
    for d in ("image_2", "image_3", "velodyne"):
        (seq / d).mkdir(parents=True)
    for i, f in enumerate(frames):
        Image.fromarray(f.image).save(seq / "image_2" / f"{i:06d}.png")
        Image.fromarray(f.image[:, ::-1].copy()).save(seq / "image_3" / f"{i:06d}.png")
        f.cloud.astype("<f4").tofile(seq / "velodyne" / f"{i:06d}.bin")
    K = frames[0].K
    P2 = np.hstack([K, np.zeros((3, 1))])
    P3 = np.hstack([K, (K @ BASELINE)[:, None]])

    def fmt(m) -> str:
        return " ".join(f"{x:.12e}" for x in np.asarray(m).reshape(-1))

    tr = frames[0].cam_from_lidar[:3].copy()
    tr[0, 3] += shift
    text = f"P0: {fmt(P2)}\nP1: {fmt(P2)}\nP2: {fmt(P2)}\nP3: {fmt(P3)}\nTr: {fmt(tr)}\n"
    (seq / "calib.txt").write_text(text)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    root = tmp_path_factory.mktemp("drive")
    seq = bridge.SynthSequence(7, "s0", 2)
    _write_two_camera_sequence(root, [seq.frame(0), seq.frame(1)])
    return root


@pytest.fixture(scope="module")
def packed(drive, tmp_path_factory):
    cfg = make_config({"seed": 1, "preset": "tiny", "data": {"cameras": ["2", "3"]}})
    out = tmp_path_factory.mktemp("p") / "pack"
    manifest = pack(cfg, f"street={drive}", out)
    return cfg, out, manifest


def test_voxel_centroids_are_the_means_of_each_voxel():
    pts = np.array([[0.01, 0.01, 0.01, 0.2], [0.05, 0.03, 0.09, 0.4], [0.15, 0.0, 0.0, 1.0]], np.float32)
    v = voxel_centroids(pts, 0.1)
    np.testing.assert_allclose(v, [[0.03, 0.02, 0.05, 0.3], [0.15, 0.0, 0.0, 1.0]], atol=1e-7)


def test_pack_unpack_gives_the_frames_back(drive, packed, tmp_path):
    cfg, out, manifest = packed
    assert manifest == read_manifest(out)
    assert manifest["sources"] == [{"name": "street", "frames": 2, "cameras": ["2", "3"], "points_beyond_range": 0}]
    data = unpack(out, tmp_path / "frames")
    assert data == f"street={tmp_path / 'frames' / 'street'}"
    orig, back = bridge.Dataset(str(drive)), bridge.Dataset(data.split("=", 1)[1])
    assert len(back) == len(orig) == 2
    for i in range(2):
        for cam in ("2", "3"):
            a, b = orig.load(i, cam), back.load(i, cam)
            np.testing.assert_allclose(b.K, a.K, rtol=1e-12)
            np.testing.assert_allclose(b.cam_from_lidar, a.cam_from_lidar, atol=1e-9)
            # JPEG at quality 80: close to the original image, not equal.
            err = np.abs(b.image.astype(float) - a.image.astype(float))
            assert b.image.shape == a.image.shape and 0 < err.mean() < 6, err.mean()
        # The scan: the 0.1 m voxels' centroids to 1 cm.
        v = voxel_centroids(a.cloud, 0.1)
        assert len(b.cloud) == len(v) < len(a.cloud)

        def key(c):
            return np.lexsort((c[:, 1], c[:, 0], c[:, 2]))

        got, want = b.cloud[key(np.round(b.cloud * 100))], v[key(np.round(v * 100))]
        np.testing.assert_allclose(got[:, :3], want[:, :3], atol=0.0051)
        np.testing.assert_allclose(got[:, 3], want[:, 3], atol=0.5 / 255 + 1e-6)
        # What the pair protocol makes of it: as many points, the same pose to recover.
        pa = bridge.make_pair(orig.load(i, "2"), 3, "eval", cfg.data.pair)
        pb = bridge.make_pair(back.load(i, "2"), 3, "eval", cfg.data.pair)
        assert pa["points"].shape == pb["points"].shape
        np.testing.assert_allclose(pb["cam_from_perturbed"], pa["cam_from_perturbed"], atol=1e-9)
        overlap_a, overlap_b = (pa["point_cell"] >= 0).mean(), (pb["point_cell"] >= 0).mean()
        assert abs(overlap_a - overlap_b) < 0.05, (overlap_a, overlap_b)


def test_pack_and_unpack_refuse_what_they_cannot_do(drive, packed, tmp_path):
    cfg, out, _ = packed
    with pytest.raises(FileExistsError):
        pack(cfg, f"street={drive}", out)
    with pytest.raises(ValueError, match="no dataset folder"):
        pack(cfg, "synthetic", tmp_path / "p2")
    with pytest.raises(FileNotFoundError, match="manifest"):
        unpack(tmp_path, tmp_path / "f")
    # A cut frame file is named, not a traceback from the decompressor.
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "manifest.json").write_text((out / "manifest.json").read_text())
    (bad / "street").mkdir()
    raw = (out / "street" / "000000.npz.xz").read_bytes()
    (bad / "street" / "000000.npz.xz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="000000.npz.xz: not a packed frame"):
        unpack(bad, tmp_path / "f2")
    (bad / "manifest.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="format"):
        unpack(bad, tmp_path / "f3")
    manifest = json.loads((out / "manifest.json").read_text())
    no_sources = {k: v for k, v in manifest.items() if k != "sources"}
    for broken in (no_sources, {**manifest, "sources": [{"name": "../x", "frames": 1, "cameras": ["2"]}]}):
        (bad / "manifest.json").write_text(json.dumps(broken))
        with pytest.raises(ValueError, match="'sources'"):
            unpack(bad, tmp_path / "f4")
    # Two calibrations in one source cannot come back as one sequence: refused while packing,
    # and no partial pack is left.
    two = tmp_path / "two"
    seq = bridge.SynthSequence(7, "s0", 2)
    _write_two_camera_sequence(two, [seq.frame(0)], "00")
    _write_two_camera_sequence(two, [seq.frame(1)], "01", shift=0.3)
    with pytest.raises(ValueError, match="frame 1 has another calibration"):
        pack(cfg, f"two={two}", tmp_path / "p3")
    assert not (tmp_path / "p3").exists() and (tmp_path / "p3.partial").exists()
    with pytest.raises(FileExistsError, match="partial"):
        pack(cfg, f"two={two}", tmp_path / "p3")


def test_a_run_on_unpacked_frames_sends_back_half_precision_snapshots(packed, tmp_path, capsys):
    _, out, _ = packed
    data = unpack(out, tmp_path / "frames")
    cfg = make_config({"seed": 2, "preset": "tiny", "data": {"cameras": ["2", "3"]},
                       "optim": {"epochs": 2, "pairs_per_epoch": 2, "batch_size": 1, "val_pairs": 1, "snapshot_every": 1, "ema": 0.5}})
    run = tmp_path / "run"
    fit(cfg, data, run, progress=False, val_data="synthetic")
    snaps = sorted(p.name for p in run.glob("epoch_*.pt"))
    assert snaps == ["epoch_001.pt", "epoch_002.pt"]
    snap = torch.load(run / "epoch_002.pt", weights_only=False)["model"]
    best = torch.load(run / "best.pt", weights_only=False)["model"] if (run / "best.pt").is_file() else None
    assert all(v.dtype == torch.float16 for v in snap.values() if v.is_floating_point())
    ck = torch.load(run / "checkpoint.pt", weights_only=False)
    ema = {k.removeprefix("module."): v for k, v in ck["ema"].items() if k.startswith("module.")}
    for k, v in snap.items():
        if v.is_floating_point():
            torch.testing.assert_close(v.float(), ema[k].float().half().float())
    assert best is None or set(best) == set(snap)
    # Scored later, on the validation of the run folder, as any checkpoint.
    assert cli_main(["validate", str(run), str(run / "epoch_002.pt")]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["epoch"] == 2 and 0 <= row["val_match_top1"] <= 1
    # ... or on other validation sources and pair counts (the drive the run's machine lacked).
    assert cli_main(["validate", str(run), str(run / "epoch_002.pt"), "--val-data", data, "--val-pairs", "2"]) == 0
    other = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert other["epoch"] == 2 and other["val_loss_total"] != row["val_loss_total"]
    assert cli_main(["validate", str(run), str(run / "epoch_002.pt"), "--val-pairs", "2"]) == 0
    two = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert two["val_loss_total"] not in (row["val_loss_total"], other["val_loss_total"])
    assert cli_main(["validate", str(run), str(run / "epoch_002.pt"), "--val-data", str(tmp_path / "nowhere")]) == 2
    assert cli_main(["validate", str(run), str(run / "epoch_002.pt"), "--val-pairs", "0"]) == 2
    # An exported model of the run's config is scored like a checkpoint (the reference).
    from vp2p_train.export import export_run

    export_run(run, tmp_path / "m.onnx", "epoch_002.pt")
    assert cli_main(["validate", str(run), str(tmp_path / "m.onnx"), str(run / "epoch_002.pt")]) == 0
    onnx_row, snap_row = (json.loads(line) for line in capsys.readouterr().out.strip().splitlines()[-2:])
    assert onnx_row["val_match_top1"] == pytest.approx(snap_row["val_match_top1"], abs=0.02)
    assert onnx_row["epoch"] is None and snap_row["epoch"] == 2
    with pytest.raises(ValueError, match="snapshot_every"):
        make_config({"seed": 2, "preset": "tiny", "optim": {"snapshot_every": -1}})
