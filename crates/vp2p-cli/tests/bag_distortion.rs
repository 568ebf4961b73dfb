//! A synthetic camera with lens distortion (vp2p-synth renders each pixel's ray through the
//! undistorted place of its centre; plumb_bob coefficients of the size of KITTI's raw cameras)
//! against its undistorted twin (the same street, scans and rig, a pinhole lens), both written
//! as recordings whose CameraInfo states the lens: `vp2p calibrate --bag` (from a /tf_static
//! guess 1.5 deg and 6 cm off) and `vp2p register --bag` recover the rig as well from the
//! distorted camera as from its twin. A third recording, the distorted images with the
//! distortion left out of CameraInfo, shows what undistorting is worth. Figures on stderr.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{UnitQuaternion, Vector3};
use vp2p_core::io::bag::messages::{CameraInfoMsg, Header, ImageMsg, PointCloud2Msg, TransformMsg};
use vp2p_core::io::bag::write::{xyzi_bytes, xyzi_fields, BagWriter, ChunkCompression};
use vp2p_core::io::distortion::Distortion;
use vp2p_core::metrics::pose_error;
use vp2p_core::Rigid3;

#[path = "../../../tests/common/runtime.rs"]
#[allow(dead_code)]
mod runtime_check;

fn vp2p(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vp2p")).args(args).output().expect("run vp2p");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-bagdist-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const LENS: Distortion =
    Distortion::PlumbBob { k1: -0.3, k2: 0.1, p1: 0.001, p2: -0.0005, k3: 0.0 };
const FRAMES: usize = 6;
const S: u64 = 1_000_000_000;

fn header(t: u64, frame: &str) -> Header {
    Header { sec: (t / S) as i32, nanosec: (t % S) as u32, frame_id: frame.into() }
}

/// The rig's extrinsic turned by 1.5 deg about a tilted axis and moved by 6 cm.
fn guess(truth: &Rigid3) -> Rigid3 {
    let turn = UnitQuaternion::from_scaled_axis(
        Vector3::new(1.0, 1.0, 1.0).normalize() * 1.5f64.to_radians(),
    );
    let mut g = *truth;
    g.rotation = turn * g.rotation;
    g.translation.vector += Vector3::new(0.05, -0.02, 0.03);
    g
}

/// Writes the recordings `twin.mcap` (pinhole images), `distorted.mcap` (the lens's images,
/// CameraInfo with its coefficients) and `ignored.mcap` (the lens's images, CameraInfo with
/// none); returns the rig's true extrinsic.
fn write_recordings(d: &Path) -> Rigid3 {
    let twin_params = vp2p_synth::SynthOptions::default();
    let mut lens_params = twin_params.clone();
    lens_params.camera.distortion = LENS;
    let street = vp2p_synth::Street::new(&twin_params.scene, 7, "lens", FRAMES);
    let k = twin_params.rig.intrinsics(2);
    let truth = twin_params.rig.cam_from_velo(2);
    let g = guess(&truth);
    let d_of = |lens: &Distortion| match *lens {
        Distortion::PlumbBob { k1, k2, p1, p2, k3 } => vec![k1, k2, p1, p2, k3],
        _ => vec![0.0; 5],
    };
    let mut writers: Vec<(BagWriter<std::fs::File>, Distortion, bool)> = [
        ("twin", Distortion::None, false),
        ("distorted", LENS, true),
        ("ignored", Distortion::None, true),
    ]
    .into_iter()
    .map(|(n, stated, lens_images)| {
        let f = std::fs::File::create(d.join(format!("{n}.mcap"))).unwrap();
        (BagWriter::new(f, ChunkCompression::Zstd).unwrap(), stated, lens_images)
    })
    .collect();
    let t0 = 1_600_000_000 * S;
    for (w, stated, _) in &mut writers {
        let info = CameraInfoMsg {
            header: header(t0, "cam"),
            height: k.height(),
            width: k.width(),
            distortion_model: "plumb_bob".into(),
            d: d_of(stated),
            k: [k.fx(), 0.0, k.cx(), 0.0, k.fy(), k.cy(), 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [k.fx(), 0.0, k.cx(), 0.0, 0.0, k.fy(), k.cy(), 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
        };
        w.camera_info("/cam/camera_info", t0, &info).unwrap();
        let q = g.rotation;
        let t = g.translation.vector;
        let tf = TransformMsg {
            header: header(t0, "cam"),
            child_frame_id: "velo".into(),
            translation: [t.x, t.y, t.z],
            rotation_xyzw: [q.i, q.j, q.k, q.w],
        };
        w.tf_message("/tf_static", t0, &[tf]).unwrap();
    }
    for f in 0..FRAMES {
        let twin = vp2p_synth::generate_frame(&street, &twin_params, f);
        let lens = vp2p_synth::generate_frame(&street, &lens_params, f);
        assert_eq!(twin.cloud, lens.cloud, "the twins share their scans");
        let t = t0 + f as u64 * S / 10;
        let bytes = xyzi_bytes(&twin.cloud.xyz, &twin.cloud.intensity);
        let scan = PointCloud2Msg {
            header: header(t + 4_000_000, "velo"),
            height: 1,
            width: twin.cloud.len() as u32,
            fields: xyzi_fields(),
            is_bigendian: false,
            point_step: 16,
            row_step: 16 * twin.cloud.len() as u32,
            data: &bytes,
            is_dense: true,
        };
        for (w, _, lens_images) in &mut writers {
            let img = if *lens_images { &lens.images[0].1.image } else { &twin.images[0].1.image };
            let m = ImageMsg {
                header: header(t, "cam"),
                height: img.height(),
                width: img.width(),
                encoding: "rgb8".into(),
                is_bigendian: false,
                step: img.width() * 3,
                data: img.as_raw(),
            };
            w.image("/cam/image_raw", t, &m).unwrap();
            w.point_cloud2("/velo", t + 4_000_000, &scan).unwrap();
        }
    }
    for (w, _, _) in writers {
        w.finish().unwrap();
    }
    truth
}

fn rigid_of(rows: &serde_json::Value) -> Rigid3 {
    let m: Vec<f64> = (0..3)
        .flat_map(|i| (0..4).map(move |j| (i, j)))
        .map(|(i, j)| rows[i][j].as_f64().unwrap())
        .collect();
    let r = nalgebra::Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    vp2p_core::geometry::rigid_from_parts(&r, &Vector3::new(m[3], m[7], m[11]))
}

#[test]
fn a_distorted_camera_calibrates_and_registers_as_well_as_its_undistorted_twin() {
    let d = tmp_dir("lens");
    let truth = write_recordings(&d);
    let mut calib = Vec::new();
    for name in ["twin", "distorted", "ignored"] {
        let bag = d.join(format!("{name}.mcap"));
        let out = d.join(format!("calibrate-{name}"));
        let (code, text, err) = vp2p(&[
            "calibrate",
            "--bag",
            bag.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--prior-deg",
            "4",
            "--prior-m",
            "0.3",
            "--bootstrap",
            "0",
            "--no-plots",
        ]);
        assert_eq!(code, 0, "{name}: {err}");
        assert!(text.contains("start: the recording's /tf_static"), "{text}");
        if name == "distorted" {
            assert!(err.contains("distortion plumb_bob: images undistorted"), "{err}");
        }
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("calibration.json")).unwrap())
                .unwrap();
        let e = pose_error(&rigid_of(&v["cam_from_lidar"]), &truth);
        let e0 = pose_error(&rigid_of(&v["initial"]), &truth);
        eprintln!(
            "calibrate --bag {name:9}: {:.3} deg, {:.3} m from the truth (start {:.3} deg, {:.3} m; score {:.4})",
            e.rre_geodesic_deg, e.rte_m, e0.rre_geodesic_deg, e0.rte_m, v["score"]["result"].as_f64().unwrap()
        );
        calib.push((e.rre_geodesic_deg, e.rte_m));
    }
    let [(twin_r, twin_t), (dist_r, dist_t), (ign_r, ign_t)] = calib[..] else { unreachable!() };
    assert!(twin_r < 0.6 && twin_t < 0.1, "the twin itself: {twin_r} deg, {twin_t} m");
    assert!(
        dist_r <= twin_r + 0.15 && dist_t <= twin_t + 0.03,
        "distorted {dist_r} deg {dist_t} m, twin {twin_r} deg {twin_t} m"
    );
    eprintln!("(distortion left out: {ign_r:.3} deg, {ign_t:.3} m)");

    if !runtime_check::have_runtime() {
        return;
    }
    let mut reg = Vec::new();
    for name in ["twin", "distorted", "ignored"] {
        let bag = d.join(format!("{name}.mcap"));
        let mut errs = Vec::new();
        for index in 0..FRAMES {
            let (code, out, err) = vp2p(&[
                "register",
                "--bag",
                bag.to_str().unwrap(),
                "--index",
                &index.to_string(),
                "--json",
                "-",
            ]);
            if code == 3 {
                errs.push(None);
                continue;
            }
            assert_eq!(code, 0, "{name} {index}: {err}");
            let v: serde_json::Value = serde_json::from_str(&out).unwrap();
            let e = pose_error(&rigid_of(&v["cam_from_lidar"]), &truth);
            errs.push(Some((e.rre_geodesic_deg, e.rte_m)));
        }
        let ok: Vec<(f64, f64)> = errs.iter().flatten().copied().collect();
        let success = ok.iter().filter(|(r, t)| *r < 5.0 && *t < 2.0).count();
        let mean =
            |f: fn(&(f64, f64)) -> f64| ok.iter().map(f).sum::<f64>() / ok.len().max(1) as f64;
        eprintln!(
            "register --bag {name:9}: {success} of {FRAMES} frames within 5 deg and 2 m; mean error {:.3} deg, {:.3} m over the {} with a pose",
            mean(|e| e.0), mean(|e| e.1), ok.len()
        );
        reg.push(success);
    }
    assert!(
        reg[1] + 1 >= reg[0],
        "registered: distorted {} against twin {} of {FRAMES}",
        reg[1],
        reg[0]
    );
    let _ = std::fs::remove_dir_all(&d);
}
