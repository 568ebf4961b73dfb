//! The data layer and the pair protocol on the real frames of `../shared/data`
//! (skipped with a message when the folder is absent).

mod common;

use nalgebra::{Point3, Vector3};
use vp2p_core::geometry::yaw_about_y;
use vp2p_core::io::{Calibration, Dataset, DatasetKind, Frame};
use vp2p_core::pairs::{make_pair, PairKey, PairMode, PairOptions};
use vp2p_core::Rigid3;

/// Depth-edge / image-edge alignment (after Levinson & Thrun): the image gradient at the
/// projections of points that sit on a depth discontinuity of their scan ring neighbours,
/// averaged. It peaks at the true extrinsic.
fn edge_alignment(frame: &Frame, cam_from_lidar: &Rigid3) -> f64 {
    let img = image::imageops::grayscale(&frame.image);
    let (w, h) = img.dimensions();
    let grad = |x: u32, y: u32| -> f64 {
        if x == 0 || y == 0 || x + 1 >= w || y + 1 >= h {
            return 0.0;
        }
        let p = |dx: i32, dy: i32| {
            img.get_pixel((x as i32 + dx) as u32, (y as i32 + dy) as u32)[0] as f64
        };
        let gx = p(1, 0) - p(-1, 0);
        let gy = p(0, 1) - p(0, -1);
        (gx * gx + gy * gy).sqrt()
    };
    let range = |p: &[f32; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    let xyz = &frame.cloud.xyz;
    let (mut sum, mut n) = (0.0, 0usize);
    for i in 1..xyz.len().saturating_sub(1) {
        // Consecutive points of a Velodyne scan are azimuth neighbours on one ring.
        let (r0, r, r1) = (range(&xyz[i - 1]), range(&xyz[i]), range(&xyz[i + 1]));
        let jump = (r0 - r).max(r1 - r);
        if jump < 0.5 {
            continue;
        }
        let p = cam_from_lidar * Point3::new(xyz[i][0] as f64, xyz[i][1] as f64, xyz[i][2] as f64);
        if let Some((u, v)) =
            frame.intrinsics.project(&p).and_then(|uv| frame.intrinsics.pixel_of(&uv))
        {
            sum += grad(u, v) * (jump as f64).min(5.0).sqrt();
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

fn in_image_share(frame: &Frame, cam_from_lidar: &Rigid3) -> f64 {
    let n = frame
        .cloud
        .xyz
        .iter()
        .filter(|p| {
            let q = cam_from_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            frame.intrinsics.project(&q).is_some_and(|uv| frame.intrinsics.contains(&uv))
        })
        .count();
    n as f64 / frame.cloud.len() as f64
}

/// Ground points (well below the LiDAR) that project into the image: the lower their row, the
/// nearer they are. Returns the median depths of 25-row bands, top to bottom.
fn ground_depth_by_row(frame: &Frame, cam_from_lidar: &Rigid3) -> Vec<f64> {
    let mut bands: Vec<Vec<f64>> = vec![Vec::new(); (frame.intrinsics.height() / 25 + 1) as usize];
    for p in frame.cloud.xyz.iter().filter(|p| p[2] < -1.5 && p[0] > 0.0) {
        let q = cam_from_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        if let Some((_, v)) =
            frame.intrinsics.project(&q).and_then(|uv| frame.intrinsics.pixel_of(&uv))
        {
            bands[(v / 25) as usize].push(q.z);
        }
    }
    bands.iter().filter(|b| b.len() >= 20).map(|b| vp2p_core::metrics::median(b)).collect()
}

fn perturbed(t: &Rigid3) -> Vec<Rigid3> {
    vec![
        yaw_about_y(2f64.to_radians(), Vector3::zeros()) * t,
        yaw_about_y(0.0, Vector3::new(0.3, 0.0, 0.0)) * t,
        Rigid3::rotation(Vector3::x() * 2f64.to_radians()) * t,
    ]
}

#[test]
fn kitti_raw_all_frames_load_and_align_with_their_calibration() {
    let Some(data) = common::shared_data("kitti_raw_all_frames_load") else { return };
    let ds = Dataset::open(&data.join("kitti-raw/2011_09_26")).unwrap();
    assert_eq!(ds.kind, DatasetKind::KittiRaw);
    assert_eq!(ds.frames().len(), 78);
    assert_eq!(ds.sequences(), vec![("2011_09_26_drive_unknown_sync".to_string(), 78)]);
    let (mut wins, mut tries) = (0, 0);
    for (i, f) in ds.frames().iter().enumerate() {
        let frame = ds.load(f, "2").unwrap();
        assert_eq!(frame.image.dimensions(), (1242, 375));
        assert!(frame.cloud.len() > 60_000, "{}: {} points", f.name, frame.cloud.len());
        let gt = frame.cam_from_lidar.unwrap();
        if i % 13 == 0 {
            let share = in_image_share(&frame, &gt);
            assert!((0.08..0.4).contains(&share), "{}: {share} of points in the image", f.name);
            let depths = ground_depth_by_row(&frame, &gt);
            assert!(depths.len() >= 3, "{}: ground seen in {} bands", f.name, depths.len());
            assert!(
                depths.windows(2).all(|w| w[1] < w[0]),
                "{}: ground depths by row {depths:?}",
                f.name
            );
            let score = edge_alignment(&frame, &gt);
            for p in perturbed(&gt) {
                tries += 1;
                wins += (score > edge_alignment(&frame, &p)) as usize;
            }
        }
    }
    // The true calibration aligns depth edges with image edges better than nearby wrong ones.
    assert!(wins as f64 >= 0.8 * tries as f64, "{wins} of {tries}");
}

#[test]
fn kitti_object_and_nuscenes_load() {
    let Some(data) = common::shared_data("kitti_object_and_nuscenes_load") else { return };
    let obj = Dataset::open(&data.join("kitti-object")).unwrap();
    assert_eq!(obj.kind, DatasetKind::KittiObject);
    assert_eq!(obj.frames().len(), 2);
    let sizes: Vec<(u32, u32)> =
        obj.frames().iter().map(|f| obj.load(f, "2").unwrap().image.dimensions()).collect();
    assert_eq!(sizes, vec![(1224, 370), (1242, 375)]);
    for f in obj.frames() {
        let frame = obj.load(f, "2").unwrap();
        let gt = frame.cam_from_lidar.unwrap();
        assert!((0.08..0.4).contains(&in_image_share(&frame, &gt)));
    }
    let nu = Dataset::open(&data.join("nuscenes-sample")).unwrap();
    assert_eq!(nu.kind, DatasetKind::NuScenesSample);
    let frame = nu.load(&nu.frames()[0], "CAM_FRONT").unwrap();
    assert_eq!(frame.cloud.len(), 34_688);
    assert_eq!(frame.image.dimensions(), (1600, 900));
    let gt = frame.cam_from_lidar.unwrap();
    let share = in_image_share(&frame, &gt);
    assert!((0.05..0.5).contains(&share), "{share}");
    // The sample ships the front camera's image only: another camera is a clear error.
    assert!(matches!(nu.load(&nu.frames()[0], "CAM_BACK"), Err(vp2p_core::Error::Io { .. })));
}

#[test]
fn layouts_agree_on_conventions() {
    let Some(data) = common::shared_data("layouts_agree_on_conventions") else { return };
    // KITTI raw and object, camera 2: LiDAR forward (x) is the optical axis; cameras 2 and 3
    // sit about 0.06 m and 0.48 m right of camera 0; intrinsics are the rectified ones.
    for root in ["kitti-raw/2011_09_26", "kitti-object"] {
        let ds = Dataset::open(&data.join(root)).unwrap();
        let f = &ds.frames()[ds.frames().len() - 1];
        // The shared frames carry camera 2's images only: camera 3 comes from the calibration.
        let c2 = ds.load(f, "2").unwrap();
        let calib = Calibration::read(&f.calib_path).unwrap();
        let c3 = calib.camera("3").unwrap();
        let axis = c2.cam_from_lidar.unwrap().rotation.inverse() * Vector3::z();
        assert!(axis.x > 0.99, "{root}: optical axis in the LiDAR frame {axis:?}");
        let centre = |t: &Rigid3| t.inverse().translation.vector;
        let baseline = centre(&c3.cam_from_lidar.unwrap()) - centre(&c2.cam_from_lidar.unwrap());
        assert!((baseline.norm() - 0.54).abs() < 0.02, "{root}: baseline {baseline:?}");
        assert!(
            baseline.y < -0.5,
            "{root}: camera 3 (right) sits to the right of camera 2 (LiDAR -y)"
        );
        assert!((c2.intrinsics.fx() - c2.intrinsics.fy()).abs() < 1e-9);
        assert!((c2.intrinsics.fx() - c3.fx).abs() < 1e-9);
        assert!(
            ds.load(f, "3").is_err(),
            "{root}: no image_3 shipped, so loading camera 3 must fail"
        );
    }
    // nuScenes LiDAR: x right, y forward, z up; CAM_FRONT looks along +y.
    let nu = Dataset::open(&data.join("nuscenes-sample")).unwrap();
    let f = nu.load(&nu.frames()[0], "CAM_FRONT").unwrap();
    let axis = f.cam_from_lidar.unwrap().rotation.inverse() * Vector3::z();
    assert!(axis.y > 0.99, "{axis:?}");
}

#[test]
fn pair_protocol_on_a_real_frame() {
    let Some(data) = common::shared_data("pair_protocol_on_a_real_frame") else { return };
    let ds = Dataset::open(&data.join("kitti-raw/2011_09_26")).unwrap();
    let fr = &ds.frames()[70];
    let frame = ds.load(fr, "2").unwrap();
    let key = PairKey { seed: 0, sequence: &fr.sequence, frame: &fr.name, camera: "2" };
    let opts = PairOptions::default();
    let a = make_pair(&frame, &key, &opts, PairMode::Eval).unwrap();
    let b = make_pair(&frame, &key, &opts, PairMode::Eval).unwrap();
    assert_eq!(a.points, b.points);
    assert_eq!(a.normals, b.normals);
    assert_eq!(a.cam_from_perturbed, b.cam_from_perturbed);
    let other =
        make_pair(&frame, &PairKey { seed: 1, ..key.clone() }, &opts, PairMode::Eval).unwrap();
    assert_ne!(a.cam_from_perturbed, other.cam_from_perturbed);
    assert_ne!(a.points, other.points);

    assert_eq!(a.points.len(), 40_960);
    assert_eq!(a.image.dimensions(), (512, 160));
    assert_eq!((a.grid_intrinsics.width(), a.grid_intrinsics.height()), (128, 40));
    assert_eq!(a.crop_offset, ((621 - 512) / 2, (188 - 160) / 2));
    let t = a.cam_from_perturbed.translation.vector;
    assert!(t.y.abs() < 1e-9 && t.norm() < 10.0 * 2f64.sqrt() + 1e-9);
    // Undoing the perturbation puts every in-overlap point back on its cell.
    let g = a.grid_intrinsics;
    let mut inside = 0;
    for (i, p) in a.points.iter().enumerate() {
        if !a.point_in_overlap(i) {
            continue;
        }
        inside += 1;
        let q = a.cam_from_perturbed * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let (c, r) = g.pixel_of(&g.project(&q).unwrap()).unwrap();
        assert_eq!((r * g.width() + c) as i32, a.point_cell[i]);
    }
    let share = inside as f64 / a.points.len() as f64;
    assert!((0.05..0.35).contains(&share), "{share} of points in the overlap");
    let cells = a.cell_in_overlap.iter().filter(|&&c| c).count();
    assert!(cells > 1000, "{cells} cells in the overlap");
    // Normals are unit vectors.
    for n in &a.normals {
        assert!(((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-4);
    }
    // Training mode: random crop and jitter change the image, not the points.
    let tr = make_pair(&frame, &key, &opts, PairMode::Train).unwrap();
    assert_eq!(tr.points, a.points);
    assert_ne!(tr.image, a.image);
}
