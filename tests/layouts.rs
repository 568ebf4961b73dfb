//! Every dataset layout, written from generated data in a temporary folder and read back:
//! frames found, intrinsics and extrinsics as written, the same conventions in every layout.

use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use vp2p_core::geometry::{rigid_to_3x4, yaw_about_y};
use vp2p_core::io::{Dataset, DatasetKind};
use vp2p_core::Rigid3;

const FX: f64 = 721.5377;
const CX: f64 = 609.5593;
const CY: f64 = 172.854;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-layouts-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn p_row(tx: f64) -> String {
    format!("{FX} 0 {CX} {} 0 {FX} {CY} 0 0 0 1 0", FX * tx)
}

fn row12(t: &Rigid3) -> String {
    let m = rigid_to_3x4(t);
    (0..3)
        .flat_map(|r| (0..4).map(move |c| m[(r, c)]))
        .map(|v| format!("{v:.12e}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The usual velo -> cam0 rotation (x forward -> z, y left -> -x, z up -> -y) and an offset.
fn velo_to_cam() -> Rigid3 {
    let r = nalgebra::Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);
    vp2p_core::geometry::rigid_from_parts(&r, &Vector3::new(0.0, -0.08, -0.27))
}

fn write_frame(cloud: &Path, image: &Path) {
    std::fs::create_dir_all(cloud.parent().unwrap()).unwrap();
    std::fs::create_dir_all(image.parent().unwrap()).unwrap();
    let pts: Vec<u8> = [10.0f32, 0.5, -1.0, 0.3, 20.0, -2.0, 0.5, 0.7]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(cloud, pts).unwrap();
    image::RgbImage::new(1242, 375).save(image).unwrap();
}

/// The point (10, 0.5, -1) of the LiDAR frame, seen from camera 2 of a KITTI rig.
fn expected_cam2(p: Point3<f64>, rect: &Rigid3) -> Point3<f64> {
    Rigid3::translation(0.06, 0.0, 0.0) * rect * velo_to_cam() * p
}

#[test]
fn kitti_odometry_layout() {
    let root = tmp("odometry");
    for seq in ["00", "01"] {
        let s = root.join("sequences").join(seq);
        for i in 0..3 {
            write_frame(
                &s.join(format!("velodyne/{i:06}.bin")),
                &s.join(format!("image_2/{i:06}.png")),
            );
        }
        let calib = format!(
            "P0: {}\nP1: {}\nP2: {}\nP3: {}\nTr: {}\n",
            p_row(0.0),
            p_row(-0.54),
            p_row(0.06),
            p_row(-0.48),
            row12(&velo_to_cam())
        );
        std::fs::write(s.join("calib.txt"), calib).unwrap();
    }
    let ds = Dataset::open(&root).unwrap();
    assert_eq!(ds.kind, DatasetKind::KittiOdometry);
    assert_eq!(ds.sequences(), vec![("00".into(), 3), ("01".into(), 3)]);
    let f = ds.load(&ds.frames()[4], "2").unwrap();
    assert_eq!((f.sequence.as_str(), f.name.as_str()), ("01", "000001"));
    assert_eq!(f.cloud.len(), 2);
    assert!((f.intrinsics.fx() - FX).abs() < 1e-9 && (f.intrinsics.cx() - CX).abs() < 1e-9);
    let p = Point3::new(10.0, 0.5, -1.0);
    assert!((f.cam_from_lidar.unwrap() * p - expected_cam2(p, &Rigid3::identity())).norm() < 1e-9);
    // One sequence folder alone is a dataset too.
    assert_eq!(Dataset::open(&root.join("sequences/01")).unwrap().frames().len(), 3);
    // A missing image is an error naming it.
    std::fs::remove_file(root.join("sequences/00/image_2/000002.png")).unwrap();
    let err = ds.load(&ds.frames()[2], "2").unwrap_err().to_string();
    assert!(err.contains("000002.png"), "{err}");
}

#[test]
fn kitti_raw_and_object_layouts_agree() {
    let rect = yaw_about_y(0.01, Vector3::zeros());
    let rr = rigid_to_3x4(&rect);
    let r9: String = (0..3)
        .flat_map(|r| (0..3).map(move |c| rr[(r, c)]))
        .map(|v| format!("{v:.15e}"))
        .collect::<Vec<_>>()
        .join(" ");
    let vc = rigid_to_3x4(&velo_to_cam());
    let rot9: String = (0..3)
        .flat_map(|r| (0..3).map(move |c| vc[(r, c)]))
        .map(|v| format!("{v:.15e}"))
        .collect::<Vec<_>>()
        .join(" ");

    let raw = tmp("raw");
    let drive = raw.join("2011_09_26_drive_0001_sync");
    for i in 0..2 {
        write_frame(
            &drive.join(format!("velodyne_points/data/{i:010}.bin")),
            &drive.join(format!("image_02/data/{i:010}.png")),
        );
    }
    let mut c2c =
        format!("calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.95e-02\nR_rect_00: {r9}\n");
    for (i, tx) in [0.0, -0.54, 0.06, -0.48].iter().enumerate() {
        c2c += &format!("S_rect_0{i}: 1.242e+03 3.75e+02\nP_rect_0{i}: {}\n", p_row(*tx));
    }
    std::fs::write(raw.join("calib_cam_to_cam.txt"), c2c).unwrap();
    std::fs::write(
        raw.join("calib_velo_to_cam.txt"),
        format!("calib_time: x\nR: {rot9}\nT: 0 -0.08 -0.27\n"),
    )
    .unwrap();

    let obj = tmp("object");
    let split = obj.join("training");
    write_frame(&split.join("velodyne/000007.bin"), &split.join("image_2/000007.png"));
    std::fs::create_dir_all(split.join("calib")).unwrap();
    let calib = format!(
        "P0: {}\nP1: {}\nP2: {}\nP3: {}\nR0_rect: {r9}\nTr_velo_to_cam: {}\n",
        p_row(0.0),
        p_row(-0.54),
        p_row(0.06),
        p_row(-0.48),
        row12(&velo_to_cam())
    );
    std::fs::write(split.join("calib/000007.txt"), calib).unwrap();

    let dr = Dataset::open(&raw).unwrap();
    assert_eq!(dr.kind, DatasetKind::KittiRaw);
    assert_eq!(dr.frames().len(), 2);
    assert_eq!(Dataset::open(&drive).unwrap().frames().len(), 2);
    let fr = dr.load(&dr.frames()[1], "2").unwrap();
    let dobj = Dataset::open(&obj).unwrap();
    assert_eq!(dobj.kind, DatasetKind::KittiObject);
    let fo = dobj.load(&dobj.frames()[0], "2").unwrap();
    assert_eq!(fo.name, "000007");
    let p = Point3::new(10.0, 0.5, -1.0);
    let want = expected_cam2(p, &rect);
    assert!((fr.cam_from_lidar.unwrap() * p - want).norm() < 1e-9);
    assert!((fo.cam_from_lidar.unwrap() * p - want).norm() < 1e-9);
    assert_eq!(fr.intrinsics, fo.intrinsics);
}

#[test]
fn nuscenes_like_sample_folder() {
    let d = tmp("nuscenes");
    let pts: Vec<u8> =
        [1.0f32, 10.0, 0.0, 12.0, 3.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(d.join("s__LIDAR_TOP__1.pcd.bin"), pts).unwrap();
    image::RgbImage::new(1600, 900).save(d.join("s__CAM_FRONT__1.jpg")).unwrap();
    let json = r#"{"lidar_path": "s__LIDAR_TOP__1.pcd.bin", "cameras": {"CAM_FRONT": {
        "img_path": "s__CAM_FRONT__1.jpg",
        "cam2img": [[1266.4, 0, 816.3], [0, 1266.4, 491.5], [0, 0, 1]],
        "lidar2cam": [[1, 0, 0, 0], [0, 0, -1, -0.3], [0, 1, 0, -0.4], [0, 0, 0, 1]]}}}"#;
    std::fs::write(d.join("calib.json"), json).unwrap();
    let ds = Dataset::open(&d).unwrap();
    assert_eq!(ds.kind, DatasetKind::NuScenesSample);
    let f = ds.load(&ds.frames()[0], "CAM_FRONT").unwrap();
    assert_eq!(f.intrinsics.width(), 1600);
    assert_eq!(f.cloud.intensity, vec![12.0]);
    let q = f.cam_from_lidar.unwrap() * Point3::new(1.0, 10.0, 0.0);
    assert!((q - Point3::new(1.0, -0.3, 9.6)).norm() < 1e-9);
}
