"""Training data from several named, weighted sources; validation on sources of their own (a
held-out drive); augmentation options through the bridge; a run started from an ONNX model."""

import csv
from collections import Counter

import numpy as np
import pytest

from test_bridge import _write_kitti_odometry
from vp2p_train import bridge
from vp2p_train.config import make_config
from vp2p_train.data import FrameKey, FrameSource, balance, parse_named_sources
from vp2p_train.fit import fit


def _keys(name, n):
    return [FrameKey("synthetic", name, i, "2") for i in range(n)]


def test_balance_draws_each_source_in_its_weight_and_covers_every_key():
    a, b, c = _keys("a", 10), _keys("b", 3), _keys("c", 40)
    drawn = balance([a, b, c], [1.0, 2.0, 1.0])
    counts = Counter(k.sequence for k in drawn)
    assert set(drawn) == set(a + b + c), "no key is left out"
    # c's 40 keys at a quarter of the draws: 160 draws, a 40, b 80.
    assert counts == {"a": 40, "b": 80, "c": 40}
    # Interleaved: every stretch of 8 draws holds all three sources.
    for i in range(0, len(drawn) - 8, 8):
        assert {k.sequence for k in drawn[i : i + 8]} == {"a", "b", "c"}
    assert Counter(k.sequence for k in balance([a, b])) == {"a": 10, "b": 10}
    assert balance([a, b], [1.0, 0.0]) == a


def test_named_sources_and_their_errors(tmp_path):
    assert parse_named_sources(None) == [("synthetic", "synthetic")]
    assert parse_named_sources(f"synthetic, a={tmp_path}, {tmp_path}/x/") == [
        ("synthetic", "synthetic"), ("a", str(tmp_path)), ("x", f"{tmp_path}/x/")]
    with pytest.raises(ValueError, match="two sources named"):
        parse_named_sources(f"{tmp_path}/2011,other/2011")
    with pytest.raises(ValueError, match="NAME=FOLDER"):
        parse_named_sources("=x")
    cfg = make_config({"seed": 1, "preset": "tiny", "data": {"source_weights": {"synthtic": 2}}})
    with pytest.raises(ValueError, match="synthtic"):
        FrameSource(cfg, None).check_weights()
    with pytest.raises(ValueError, match="non-negative"):
        make_config({"seed": 1, "preset": "tiny", "data": {"source_weights": {"synthetic": -1}}})
    with pytest.raises(ValueError, match="select_by"):
        make_config({"seed": 1, "preset": "tiny", "optim": {"select_by": "rte"}})


def test_validation_on_a_drive_of_its_own(tmp_path, synth_frame):
    """--val-data: every frame of --data trains, the named drive alone validates, and the log
    carries its figures; best.pt follows the validation Acc."""
    _write_kitti_odometry(tmp_path / "held", synth_frame)
    cfg = make_config({"seed": 4, "preset": "tiny", "optim": {"epochs": 1, "pairs_per_epoch": 2, "batch_size": 1,
                                                             "val_pairs": 2, "select_by": "acc"}})
    train, val = FrameSource(cfg, None).split(hold_out=False)
    assert set(val) <= set(train), "nothing of --data is held out"
    run = tmp_path / "run"
    fit(cfg, None, run, progress=False, val_data=f"held={tmp_path / 'held'}")
    assert (run / "val_data.txt").read_text().strip() == f"held={tmp_path / 'held'}"
    row = list(csv.DictReader(open(run / "log.csv")))[-1]
    assert 0.0 <= float(row["val_acc"]) <= 1.0 and np.isfinite(float(row["val_loss_total"]))
    assert (run / "best.pt").is_file()
    with pytest.raises(FileNotFoundError, match="not a folder"):
        fit(cfg, None, tmp_path / "run2", progress=False, val_data=str(tmp_path / "absent"))


def test_augmentation_changes_training_pairs_only(synth_frame, tiny_cfg):
    aug = {**tiny_cfg.data.pair, "aug_gamma": 0.5, "aug_noise_std": 6.0, "aug_point_dropout": 0.5, "aug_intensity_noise": 0.1}
    plain_t = bridge.make_pair(synth_frame, 9, "train", tiny_cfg.data.pair, tiny_cfg.data.plan)
    aug_t = bridge.make_pair(synth_frame, 9, "train", aug, tiny_cfg.data.plan)
    assert not np.array_equal(plain_t["image"], aug_t["image"])
    assert not np.array_equal(plain_t["features"], aug_t["features"])
    np.testing.assert_array_equal(plain_t["cam_from_perturbed"], aug_t["cam_from_perturbed"])
    plain_e = bridge.make_pair(synth_frame, 9, "eval", tiny_cfg.data.pair, tiny_cfg.data.plan)
    aug_e = bridge.make_pair(synth_frame, 9, "eval", aug, tiny_cfg.data.plan)
    np.testing.assert_array_equal(plain_e["image"], aug_e["image"])
    np.testing.assert_array_equal(plain_e["features"], aug_e["features"])
    with pytest.raises(bridge.Vp2pError, match="aug_blur_prob"):
        bridge.make_pair(synth_frame, 9, "train", {**tiny_cfg.data.pair, "aug_blur_prob": 2.0})
    with pytest.raises(bridge.Vp2pError, match="augmentations"):
        bridge.make_pair(synth_frame, 9, "train", {**tiny_cfg.data.pair, "aug_gama": 0.1})
