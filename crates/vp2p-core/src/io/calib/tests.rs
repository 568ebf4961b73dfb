use super::*;
use nalgebra::{Matrix3, Point3};

use crate::io::file::Limits;

fn tmp(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vp2p-calib-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const P: &str = "7.2e+02 0 6.1e+02 {T} 0 7.2e+02 1.7e+02 0 0 0 1 0";
const TR: &str = "0 -1 0 0.1 0 0 -1 -0.2 1 0 0 -0.3";

#[test]
fn odometry_baseline_and_extrinsic() {
    let text = format!(
        "P0: {}\nP1: {}\nP2: {}\nP3: {}\nTr: {TR}\n",
        P.replace("{T}", "0"),
        P.replace("{T}", "-3.6e+02"),
        P.replace("{T}", "4.32e+01"),
        P.replace("{T}", "-3.6e+02")
    );
    let c = Calibration::read(&tmp("calib.txt", &text)).unwrap();
    assert_eq!(c.kind, CalibKind::KittiOdometry);
    let c0 = c.camera("0").unwrap().cam_from_lidar.unwrap();
    let c2 = c.camera("2").unwrap().cam_from_lidar.unwrap();
    // LiDAR forward (x) maps to camera forward (z); the cameras differ by the baseline.
    let p = Point3::new(10.0, 0.0, 0.0);
    assert!((c0 * p - Point3::new(0.1, -0.2, 9.7)).norm() < 1e-9);
    assert!(((c2 * p - c0 * p).x - 43.2 / 720.0).abs() < 1e-9);
    assert!(c.camera("7").is_err());
}

#[test]
fn bad_calibrations_get_errors() {
    let p = tmp("short.txt", &format!("P0: 1 2 3\nTr: {TR}\n"));
    assert!(matches!(Calibration::read(&p), Err(Error::Malformed { line: 1, .. })));
    let p = tmp("nan.txt", &format!("P0: {}\nP1: x\nTr: {TR}\n", P.replace("{T}", "0")));
    assert!(matches!(Calibration::read(&p), Err(Error::Malformed { line: 2, .. })));
    let p = tmp("none.txt", "hello: world\n");
    assert!(matches!(Calibration::read(&p), Err(Error::Calibration { .. })));
    let p = tmp("neg.txt", "fx: -1\nfy: 1\ncx: 0\ncy: 0\nwidth: 10\nheight: 10\n");
    assert!(matches!(Calibration::read(&p), Err(Error::Calibration { .. })));
    let p = tmp("bad.json", "{\"cameras\": {\"CAM_FRONT\": {\"cam2img\": [[1, 0]]}}}");
    assert!(matches!(Calibration::read(&p), Err(Error::Calibration { .. })));
    let p = tmp("broken.json", "{");
    assert!(matches!(Calibration::read(&p), Err(Error::Calibration { .. })));
}

#[test]
fn calibrations_without_meaning_are_refused() {
    let odo = |tr: &str, p2: &str| {
        format!(
            "P0: {}\nP1: {}\nP2: {p2}\nP3: {}\nTr: {tr}\n",
            P.replace("{T}", "0"),
            P.replace("{T}", "0"),
            P.replace("{T}", "0")
        )
    };
    let good_p = P.replace("{T}", "0");
    // A rotation printed with a few digits passes (and is made exact)...
    let rounded =
        "0.0004 -0.99997 -0.0072 0.1 0.0105 0.0072 -0.99992 -0.2 0.99994 0.0003 0.0105 -0.3";
    let c = Calibration::read(&tmp("rounded.txt", &odo(rounded, &good_p))).unwrap();
    let r = c.camera("0").unwrap().cam_from_lidar.unwrap().rotation.to_rotation_matrix();
    assert!((r.matrix().transpose() * r.matrix() - Matrix3::identity()).abs().max() < 1e-12);
    // ...a scaled or sheared one, or a reflection, is refused, naming the key.
    for (name, tr, what) in [
        (
            "scaled.txt",
            "0 -2 0 0.1 0 0 -1 -0.2 1 0 0 -0.3",
            "'Tr' is not a rotation: R^T R differs from the identity by 3.000e0",
        ),
        ("shear.txt", "0 -1 0.1 0.1 0 0 -1 -0.2 1 0 0 -0.3", "'Tr' is not a rotation"),
        (
            "mirror.txt",
            "0 1 0 0.1 0 0 -1 -0.2 1 0 0 -0.3",
            "'Tr' is not a rotation: its determinant is -1.000000, not +1",
        ),
        ("zero.txt", "0 0 0 0.1 0 0 0 -0.2 0 0 0 -0.3", "'Tr' is not a rotation"),
    ] {
        let e = Calibration::read(&tmp(name, &odo(tr, &good_p))).unwrap_err();
        assert!(matches!(e, Error::Calibration { .. }), "{e}");
        assert!(e.to_string().contains(name) && e.to_string().contains(what), "{e}");
    }
    // Focal lengths outside [1, 1e6] pixels, a principal point beyond 1e6 pixels.
    for (name, p2) in [
        ("tiny-f.txt", "1e-300 0 600 0 0 1e-300 170 0 0 0 1 0"),
        ("huge-f.txt", "1e7 0 600 0 0 1e7 170 0 0 0 1 0"),
        ("far-c.txt", "700 0 1e9 0 0 700 170 0 0 0 1 0"),
    ] {
        let e = Calibration::read(&tmp(name, &odo(TR, p2))).unwrap_err();
        assert!(e.to_string().contains(name) && e.to_string().contains("'P2'"), "{e}");
    }
    let p =
        tmp("plain-f.txt", "fx: 1e-300\nfy: 1e-300\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n");
    assert!(
        Calibration::read(&p)
            .unwrap_err()
            .to_string()
            .contains("focal length fx = 1e-300 pixels is outside [1, 1e6]"),
        "plain files too"
    );
    let p = tmp("plain-r.txt", "fx: 500\nfy: 500\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\ncam_from_lidar: 1 0 0 0 0 1 0 0 0 0 2 0\n");
    assert!(Calibration::read(&p)
        .unwrap_err()
        .to_string()
        .contains("'cam_from_lidar' is not a rotation"));
    // A key given twice.
    let twice = format!("{}Tr: {TR}\n", odo(TR, &good_p));
    let e = Calibration::read(&tmp("twice.txt", &twice)).unwrap_err();
    assert!(matches!(e, Error::Malformed { line: 6, .. }), "{e}");
    assert!(e.to_string().contains("'Tr' is given twice (lines 5 and 6)"), "{e}");
    let raw = tmp_raw("raw-twice", "R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\nR: 1 0 0 0 1 0 0 0 1\n");
    assert!(Calibration::read(&raw).unwrap_err().to_string().contains("'R' is given twice"));
    let raw = tmp_raw("raw-bad-r", "R: 1 0 0 0 1 0 0 0 -1\nT: 0 0 0\n");
    assert!(Calibration::read(&raw).unwrap_err().to_string().contains("'R' is not a rotation"));
    assert!(Calibration::read(&tmp_raw("raw-good", "R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n")).is_ok());
    // nuScenes: duplicate JSON keys, a lidar2cam that is no rigid transform, an odd cam2img.
    let cam = |k: &str, m: &str| format!("{{\"cam2img\": {k}, \"lidar2cam\": {m}}}");
    let k = "[[1266, 0, 816], [0, 1266, 491], [0, 0, 1]]";
    let m = "[[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]]";
    let json = |cams: &str| format!("{{\"cameras\": {{{cams}}}}}");
    assert!(
        Calibration::read(&tmp("nu.json", &json(&format!("\"CAM_FRONT\": {}", cam(k, m))))).is_ok()
    );
    let dup = json(&format!("\"CAM_FRONT\": {}, \"CAM_FRONT\": {}", cam(k, m), cam(k, m)));
    let e = Calibration::read(&tmp("nu-dup.json", &dup)).unwrap_err().to_string();
    assert!(e.contains("invalid JSON: the key 'CAM_FRONT' is given twice"), "{e}");
    let scaled = "[[0, -3, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]]";
    let e =
        Calibration::read(&tmp("nu-r.json", &json(&format!("\"CAM_FRONT\": {}", cam(k, scaled)))))
            .unwrap_err()
            .to_string();
    assert!(e.contains("CAM_FRONT.lidar2cam is not a rotation"), "{e}");
    let row = "[[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 1, 1]]";
    let e =
        Calibration::read(&tmp("nu-row.json", &json(&format!("\"CAM_FRONT\": {}", cam(k, row)))))
            .unwrap_err()
            .to_string();
    assert!(e.contains("last row is not [0, 0, 0, 1]"), "{e}");
    let k2 = "[[1266, 0, 816], [0, 1266, 491], [0, 0, 2]]";
    let e = Calibration::read(&tmp("nu-k.json", &json(&format!("\"CAM_FRONT\": {}", cam(k2, m)))))
        .unwrap_err()
        .to_string();
    assert!(e.contains("CAM_FRONT.cam2img is not of the form"), "{e}");
}

/// A KITTI raw date folder with the given calib_velo_to_cam.txt.
fn tmp_raw(name: &str, velo: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vp2p-calib-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = P.replace("{T}", "0");
    std::fs::write(
        dir.join("calib_cam_to_cam.txt"),
        format!("calib_time: 09-Jan-2012 13:57:47\nR_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_00: {p}\nP_rect_01: {p}\nP_rect_02: {p}\nP_rect_03: {p}\n"),
    )
    .unwrap();
    std::fs::write(dir.join("calib_velo_to_cam.txt"), velo).unwrap();
    dir
}

#[test]
fn calibrations_are_read_within_bounds_and_from_regular_files_only() {
    let p = tmp("huge.txt", "");
    let f = std::fs::File::create(&p).unwrap();
    f.set_len(Limits::DEFAULT.max_text_bytes + 1).unwrap(); // sparse: no disk used
    let e = Calibration::read(&p).unwrap_err();
    assert!(matches!(e, Error::TooLarge { .. }), "{e}");
    assert!(
        e.to_string().contains("huge.txt: too large") && e.to_string().contains("a calibration"),
        "{e}"
    );
    let e = Calibration::read(Path::new("/dev/zero")).unwrap_err();
    assert!(matches!(e, Error::NotRegularFile { .. }), "{e}");
    std::fs::remove_file(&p).ok();
}

#[test]
fn a_utf8_bom_is_accepted_in_calibration_files() {
    let text = "fx: 500\nfy: 510\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n";
    let c = Calibration::read(&tmp("bom.txt", &format!("\u{FEFF}{text}"))).unwrap();
    assert_eq!(c.kind, CalibKind::Plain);
    let dir = tmp_raw("bom-raw", "\u{FEFF}R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n");
    assert_eq!(Calibration::read(&dir).unwrap().kind, CalibKind::KittiRaw);
}

#[test]
fn intrinsics_checked_against_the_image_and_s_rect_not_saturated() {
    let cam = CameraCalib {
        name: "2".into(),
        fx: 721.5,
        fy: 721.5,
        cx: 1e5,
        cy: 172.9,
        image_size: None,
        cam_from_lidar: None,
    };
    let e = cam.intrinsics_for_image(1242, 375).unwrap_err().to_string();
    assert!(e.contains("principal point") && e.contains("1242x375"), "{e}");
    let tiny = CameraCalib { cx: 600.0, fx: 2.0, ..cam.clone() };
    assert!(tiny
        .intrinsics_for_image(1242, 375)
        .unwrap_err()
        .to_string()
        .contains("focal length fx"));
    let good = CameraCalib { cx: 609.6, ..cam };
    assert!(good.intrinsics_for_image(1242, 375).is_ok());
    // A plain file stating its size is checked on reading.
    let e = Calibration::read(&tmp(
        "far-cx-sized.txt",
        "fx: 721.5\nfy: 721.5\ncx: 100000\ncy: 172.9\nwidth: 1242\nheight: 375\n",
    ))
    .unwrap_err();
    assert!(e.to_string().contains("principal point"), "{e}");
    // S_rect of 1e12: refused, not cast to 4294967295 pixels.
    let dir = tmp_raw("s-rect", "R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n");
    let c2c = dir.join("calib_cam_to_cam.txt");
    let text = std::fs::read_to_string(&c2c).unwrap();
    std::fs::write(&c2c, format!("{text}S_rect_02: 1e12 3.75e+02\n")).unwrap();
    let e = Calibration::read(&dir).unwrap_err().to_string();
    assert!(e.contains("S_rect_02") && e.contains("calib_cam_to_cam.txt"), "{e}");
}

#[test]
fn nuscenes_paths_outside_the_dataset_are_refused() {
    for (bad, ok) in [
        ("../../../etc/passwd", false),
        ("/etc/passwd", false),
        ("samples/../../x.bin", false),
        ("", false),
        ("samples/LIDAR_TOP/x.bin", true),
    ] {
        let p = tmp(
            "nu-paths.json",
            &format!(
                r#"{{"lidar_path": {bad:?}, "cameras": {{"CAM_FRONT": {{"img_path": {bad:?}}}}}}}"#
            ),
        );
        for r in [nuscenes_lidar_name(&p), nuscenes_image_name(&p, "CAM_FRONT")] {
            match r {
                Ok(name) => assert!(ok, "{bad:?} accepted as {name}"),
                Err(e) => assert!(
                    !ok && e.to_string().contains("leaves the dataset's folder"),
                    "{bad:?}: {e}"
                ),
            }
        }
    }
}

#[test]
fn plain_intrinsics_file() {
    let p = tmp(
        "cam.txt",
        "# my camera\nfx: 500\nfy: 510\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\ncam_from_lidar: 0 -1 0 0 0 0 -1 0 1 0 0 0\n",
    );
    let c = Calibration::read(&p).unwrap();
    assert_eq!(c.kind, CalibKind::Plain);
    let cam = c.camera(c.default_camera()).unwrap();
    assert_eq!(cam.image_size, Some((640, 480)));
    assert!(cam.cam_from_lidar.is_some());
}
