"""The bridge: pairs, plans, synthetic frames, datasets, metrics and PnP from Rust."""

import numpy as np
import pytest
from PIL import Image

from vp2p_train import bridge


def test_pair_arrays(tiny_pair, tiny_cfg):
    p = tiny_pair
    n = tiny_cfg.data.pair["num_points"]
    assert p["image"].shape == (160, 512, 3) and p["image"].dtype == np.uint8
    assert p["points"].shape == (n, 3) and p["points"].dtype == np.float32
    assert p["features"].shape == (n, 7) and p["features"].dtype == np.float32
    np.testing.assert_array_equal(p["features"][:, :3], p["points"])
    assert p["point_cell"].shape == (n,) and p["point_cell"].dtype == np.int64
    assert p["cell_in_overlap"].shape == (40 * 128,) and p["cell_in_overlap"].dtype == np.bool_
    assert p["cam_from_perturbed"].shape == (4, 4) and p["cam_from_perturbed"].dtype == np.float64
    assert p["K"].shape == (3, 3) and p["grid_K"].shape == (3, 3)
    np.testing.assert_allclose(p["grid_K"][:2], p["K"][:2] / 4)
    # Every in-point's cell is an in-cell, and some of each exist.
    cells = p["point_cell"][p["point_cell"] >= 0]
    assert cells.size > 50 and p["cell_in_overlap"][cells].all()
    assert (p["point_cell"] < 0).sum() > 50


def test_plan_names_and_shapes(tiny_pair, tiny_cfg):
    plan = tiny_pair["plan"]
    assert list(plan) == bridge.plan_array_names(tiny_cfg.data.plan)
    n = tiny_cfg.data.pair["num_points"]
    for lv in range(3):
        v = plan[f"v{lv}_segment_offsets"].shape[0] - 1
        assert plan[f"v{lv}_neighbors"].shape == (v, 27)
        assert plan[f"v{lv}_kmap_offsets"].shape == (28,) and plan[f"v{lv}_kmap_offsets"][-1] == plan[f"v{lv}_kmap_in"].shape[0]
        assert plan[f"v{lv}_point_index"].shape == (n,) and plan[f"v{lv}_point_index"].max() < v
        assert plan[f"v{lv}_trilinear_weight"].dtype == np.float32
        np.testing.assert_allclose(plan[f"v{lv}_trilinear_weight"].sum(1), 1.0, atol=1e-5)
    assert plan["sa1_groups"].shape == (256, 16) and plan["fp1_weight"].shape == (n, 3)


def test_build_plan_equals_the_pairs_plan(tiny_pair, tiny_cfg):
    plan = bridge.build_plan(tiny_pair["points"], tiny_cfg.data.plan)
    for k, v in tiny_pair["plan"].items():
        np.testing.assert_array_equal(plan[k], v, err_msg=k)


def test_pairs_are_seeded(synth_frame, tiny_cfg):
    a = bridge.make_pair(synth_frame, 4, "train", tiny_cfg.data.pair)
    b = bridge.make_pair(synth_frame, 4, "train", tiny_cfg.data.pair)
    c = bridge.make_pair(synth_frame, 5, "train", tiny_cfg.data.pair)
    np.testing.assert_array_equal(a["points"], b["points"])
    np.testing.assert_array_equal(a["image"], b["image"])
    assert not np.allclose(a["cam_from_perturbed"], c["cam_from_perturbed"])
    assert "plan" not in a


def test_training_tilt_reaches_the_pairs(synth_frame, tiny_cfg):
    tilted = {**tiny_cfg.data.pair, "train_tilt_rad": 0.03, "train_height_m": 0.3}
    plain_t = bridge.make_pair(synth_frame, 4, "train", tiny_cfg.data.pair)
    tilted_t = bridge.make_pair(synth_frame, 4, "train", tilted)
    assert not np.allclose(plain_t["cam_from_perturbed"], tilted_t["cam_from_perturbed"])
    # Points and truth move together: the camera-frame points are the same.
    def cam(p):
        T = p["cam_from_perturbed"]
        return p["points"].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(cam(plain_t), cam(tilted_t), atol=1e-4)
    # Evaluation pairs ignore it.
    np.testing.assert_array_equal(bridge.make_pair(synth_frame, 4, "eval", tilted)["points"],
                                  bridge.make_pair(synth_frame, 4, "eval", tiny_cfg.data.pair)["points"])
    from vp2p_train.config import make_config
    with pytest.raises(ValueError, match="4-DoF"):
        make_config({"seed": 1, "preset": "tiny", "data": {"pair": {"num_points": 4096, "train_tilt_rad": 0.02}}})
    make_config({"seed": 1, "preset": "tiny", "data": {"pair": {"num_points": 4096, "train_tilt_rad": 0.02}}, "loss": {"pnp_dof": 6}})


def test_ground_plane_of_a_frame_seen_from_the_camera(synth_frame):
    """The synthetic street's ground, seen from the camera: below it, nearly level."""
    n0, n1, n2, d = synth_frame.ground_plane()
    assert abs(n0 * n0 + n1 * n1 + n2 * n2 - 1.0) < 1e-9
    assert n1 > 0.99 and 1.3 < d < 2.0


def test_bad_inputs_raise(synth_frame):
    with pytest.raises(bridge.Vp2pError, match="mode"):
        bridge.make_pair(synth_frame, 1, "test")
    with pytest.raises(bridge.Vp2pError, match="unknown pair option"):
        bridge.make_pair(synth_frame, 1, "eval", {"points": 3})
    with pytest.raises(bridge.Vp2pError, match="unknown plan option"):
        bridge.build_plan(np.zeros((4, 3), np.float32), {"voxel": 1})
    with pytest.raises(bridge.Vp2pError):
        bridge.build_plan(np.full((4, 3), np.nan, np.float32))


def _write_kitti_odometry(root, frame):
    """One KITTI odometry frame written from an in-memory frame (P2 = [K | 0], Tr = cam_from_lidar)."""
    seq = root / "sequences" / "00"
    (seq / "image_2").mkdir(parents=True)
    (seq / "velodyne").mkdir()
    Image.fromarray(frame.image).save(seq / "image_2" / "000000.png")
    frame.cloud.astype("<f4").tofile(seq / "velodyne" / "000000.bin")
    K = frame.K
    P = np.hstack([K, np.zeros((3, 1))]).reshape(-1)
    Tr = frame.cam_from_lidar[:3].reshape(-1)
    fmt = lambda v: " ".join(f"{x:.12e}" for x in v)  # noqa: E731
    (seq / "calib.txt").write_text("".join(f"P{i}: {fmt(P)}\n" for i in range(4)) + f"Tr: {fmt(Tr)}\n")


def test_dataset_reads_back_a_synthetic_frame(tmp_path, synth_frame, tiny_cfg):
    _write_kitti_odometry(tmp_path, synth_frame)
    ds = bridge.Dataset(str(tmp_path))
    assert ds.kind == "KITTI odometry" and len(ds) == 1
    assert ds.frames()[0]["sequence"] == "00" and ds.sequences() == [("00", 1)]
    f = ds.load(0, "2")
    np.testing.assert_array_equal(f.image, synth_frame.image)
    np.testing.assert_array_equal(f.cloud, synth_frame.cloud)
    np.testing.assert_allclose(f.K, synth_frame.K, rtol=1e-12)
    np.testing.assert_allclose(f.cam_from_lidar, synth_frame.cam_from_lidar, atol=1e-9)
    p = bridge.make_pair(f, 3, "eval", tiny_cfg.data.pair)
    assert p["points"].shape == (tiny_cfg.data.pair["num_points"], 3)


def test_dataset_errors(tmp_path):
    with pytest.raises(bridge.Vp2pError, match="not a dataset folder"):
        bridge.Dataset(str(tmp_path))
    with pytest.raises(bridge.Vp2pError):
        bridge.Dataset(str(tmp_path / "missing"))


def test_pose_error_and_pnp(tiny_pair):
    T = tiny_pair["cam_from_perturbed"]
    e = bridge.pose_error(T, T)
    assert e["rte_m"] < 1e-9 and e["rre_deg"] < 1e-6 and e["success"]
    # Exact correspondences of in-points on the grid: the Rust PnP recovers the pose.
    K = tiny_pair["grid_K"]
    pts = tiny_pair["points"][tiny_pair["point_cell"] >= 0][:200].astype(np.float64)
    cam = pts @ T[:3, :3].T + T[:3, 3]
    uv = (cam[:, :2] / cam[:, 2:]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    r = bridge.estimate_pose(uv, pts, K, (128, 40), 1.0, "published_epnp", 0)
    assert r["found"] and r["num_inliers"] >= 190
    e = bridge.pose_error(r["cam_from_world"], T)
    assert e["rte_m"] < 1e-3 and e["rre_geodesic_deg"] < 1e-3


def test_synthetic_frames_are_deterministic():
    a = bridge.SynthSequence(9, "x1", 3).frame(2)
    b = bridge.SynthSequence(9, "x1", 3).frame(2)
    assert a.name == "000002" and a.sequence == "x1" and a.camera == "2"
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.cloud, b.cloud)
    with pytest.raises(bridge.Vp2pError, match="out of range"):
        bridge.SynthSequence(9, "x1", 3).frame(3)
