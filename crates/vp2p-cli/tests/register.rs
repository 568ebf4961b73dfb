//! `vp2p register`, `vp2p model info` and `vp2p demo` end to end. Bad inputs (missing files,
//! malformed clouds, models that are no ONNX file or break the contract) exit with code 2 and
//! one line naming the file. Cases that load a model need ONNX Runtime (`make ort`; they say so
//! and pass without it unless `VP2P_REQUIRE_ORT=1`), those that register need the default
//! model `models/vp2p-small.onnx` built in (they skip when it is absent), and the KITTI raw case
//! needs `../shared/data`.

use std::path::{Path, PathBuf};
use std::process::Command;

use vp2p_core::network::contract::DType;
use vp2p_core::network::onnx_writer::identity_model;
use vp2p_core::network::Dim;

fn vp2p(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vp2p")).args(args).output().expect("run vp2p");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-register-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[path = "../../../tests/common/runtime.rs"]
#[allow(dead_code)] // its test_model: this suite tests the model built into the binary
mod runtime_check;
use runtime_check::have_runtime;

/// Whether the binary was built with the default model (the file exists now, so it did).
fn have_default_model() -> bool {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/vp2p-small.onnx");
    if !p.is_file() {
        eprintln!("skipped: no default model at {}", p.display());
    }
    p.is_file()
}

fn kitti_raw() -> Option<PathBuf> {
    let root =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti-raw/2011_09_26");
    if !root.is_dir() {
        eprintln!("skipped: ../shared/data is absent");
    }
    root.is_dir().then_some(root)
}

/// Exit code 2 and one stderr line that names `file` and contains `what`.
fn assert_bad(args: &[&str], file: &str, what: &str) {
    let (code, _, err) = vp2p(args);
    assert_eq!(code, 2, "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line expected, got: {err}");
    assert!(err.contains(file), "the message names {file}: {err}");
    assert!(err.contains(what), "expected '{what}' in: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A small frame: an image, a plain calibration and a valid cloud.
fn small_frame(d: &Path) -> (String, String, String) {
    let img = d.join("image.png");
    image::RgbImage::from_pixel(1242, 375, image::Rgb([90, 90, 90])).save(&img).unwrap();
    let calib = d.join("calib.txt");
    std::fs::write(
        &calib,
        "fx: 721.5\nfy: 721.5\ncx: 609.6\ncy: 172.9\nwidth: 1242\nheight: 375\n",
    )
    .unwrap();
    let cloud = d.join("cloud.bin");
    let pts: Vec<u8> = (0..2000)
        .flat_map(|i| [10.0 + (i % 40) as f32, (i / 40) as f32 * 0.2 - 5.0, -1.7, 0.5])
        .flat_map(f32::to_le_bytes)
        .collect();
    std::fs::write(&cloud, pts).unwrap();
    let s = |p: PathBuf| p.to_str().unwrap().to_string();
    (s(img), s(cloud), s(calib))
}

#[test]
fn bad_inputs_exit_2_with_one_line_naming_the_file() {
    let d = tmp_dir("bad");
    let (img, cloud, calib) = small_frame(&d);
    let reg = |i: &str, c: &str, k: &str, extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = ["register", "--image", i, "--cloud", c, "--calib", k]
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let run = |v: Vec<String>, file: &str, what: &str| {
        assert_bad(&v.iter().map(String::as_str).collect::<Vec<_>>(), file, what)
    };
    let missing = d.join("missing.png").to_str().unwrap().to_string();
    run(reg(&missing, &cloud, &calib, &[]), &missing, "no such image file");
    let truncated = d.join("truncated.bin");
    std::fs::write(&truncated, [0u8; 30]).unwrap();
    let t = truncated.to_str().unwrap();
    run(reg(&img, t, &calib, &[]), t, "not a multiple of the 16-byte record");
    let nan = d.join("nan.bin");
    std::fs::write(&nan, [1.0f32, f32::NAN, 3.0, 0.5].map(f32::to_le_bytes).concat()).unwrap();
    run(reg(&img, nan.to_str().unwrap(), &calib, &[]), nan.to_str().unwrap(), "non-finite value");
    let bad_calib = d.join("bad_calib.txt");
    std::fs::write(&bad_calib, "fx: 1\n").unwrap();
    run(
        reg(&img, &cloud, bad_calib.to_str().unwrap(), &[]),
        bad_calib.to_str().unwrap(),
        "calibration",
    );
    run(
        reg(&img, &cloud, &calib, &["--ground-band-m", "0"]),
        "--ground-band-m",
        "outside (0, 1] metres",
    );
    run(
        reg(&img, &cloud, &calib, &["--ground-plane", "0,0,1,1.6"]),
        "--ground-plane",
        "must point down",
    );
    run(reg(&img, &cloud, &calib, &["--ground-plane", "0,1,0"]), "--ground-plane", "four numbers");
    let no_model = d.join("none.onnx");
    run(
        reg(&img, &cloud, &calib, &["--model", no_model.to_str().unwrap()]),
        no_model.to_str().unwrap(),
        "no such model file",
    );
    run(
        vec!["model".into(), "info".into(), "--model".into(), no_model.to_str().unwrap().into()],
        no_model.to_str().unwrap(),
        "no such model file",
    );
    if !have_default_model() {
        run(reg(&img, &cloud, &calib, &[]), "--model", "no default model was built in");
    }
    if !have_runtime() {
        return;
    }
    // Not an ONNX file.
    let garbage = d.join("garbage.onnx");
    std::fs::write(&garbage, b"this is not a model").unwrap();
    let g = garbage.to_str().unwrap();
    run(reg(&img, &cloud, &calib, &["--model", g]), g, "ONNX Runtime cannot load it");
    // A valid ONNX file with other inputs and no vp2p metadata, then with metadata.
    let wrong = d.join("wrong.onnx");
    std::fs::write(
        &wrong,
        identity_model(&[("x", DType::F32, vec![Dim::Fixed(1)])], &[("y", 0)], &[]),
    )
    .unwrap();
    let w = wrong.to_str().unwrap();
    run(reg(&img, &cloud, &calib, &["--model", w]), w, "not a vp2p model");
    run(vec!["model".into(), "info".into(), "--model".into(), w.into()], w, "not a vp2p model");
    let pair = vp2p_core::options::pair_options_to_json(&Default::default()).to_string();
    let plan = serde_json::to_string(&vp2p_core::plan::PlanOptions::default()).unwrap();
    let inference = vp2p_core::settings::InferenceSettings::default().to_json().to_string();
    let md = [
        ("vp2p.plan_version", "1"),
        ("vp2p.pair_options", pair.as_str()),
        ("vp2p.plan_options", plan.as_str()),
        ("vp2p.descriptor_dim", "64"),
        ("vp2p.inference", inference.as_str()),
    ];
    std::fs::write(
        &wrong,
        identity_model(&[("x", DType::F32, vec![Dim::Fixed(1)])], &[("y", 0)], &md),
    )
    .unwrap();
    run(reg(&img, &cloud, &calib, &["--model", w]), w, "missing inputs image, point_features");
    std::fs::remove_dir_all(&d).ok();
}

/// The stage times line on stdout, with the network's time positive (it ran).
fn assert_times_printed(out: &str) {
    let line = out
        .lines()
        .find(|l| l.starts_with("time: preprocess "))
        .unwrap_or_else(|| panic!("no stage times in: {out}"));
    let network: f64 = line
        .split("network ")
        .nth(1)
        .and_then(|r| r.split(" ms").next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(network > 0.0 && line.contains(", total "), "{line}");
}

/// Inputs that are fine but hold no pose to find: every point of the cloud at one spot, so
/// every match shares one 3D point and no pose has the 6 inliers RANSAC asks for. Exit code 3,
/// one stderr line naming the files and the reason, and the times of the stages that ran on
/// stdout.
#[test]
fn no_pose_exits_3_with_its_stage_times() {
    if !have_runtime() || !have_default_model() {
        return;
    }
    let d = tmp_dir("no-pose");
    let (img, _, calib) = small_frame(&d);
    let spot = d.join("spot.bin");
    std::fs::write(&spot, [10.0f32, 0.5, -1.0, 0.5].map(f32::to_le_bytes).concat().repeat(2000))
        .unwrap();
    let spot = spot.to_str().unwrap();
    for extra in [&[][..], &["--refine", "--solver", "p3p"][..]] {
        let mut args = vec![
            "register",
            "--image",
            img.as_str(),
            "--cloud",
            spot,
            "--calib",
            calib.as_str(),
            "--threads",
            "2",
        ];
        args.extend(extra);
        let (code, out, err) = vp2p(&args);
        assert_eq!(code, 3, "{extra:?}: {out}{err}");
        assert!(err.starts_with("no pose: ") && err.trim_end().lines().count() == 1, "{err}");
        assert!(err.contains(spot) && err.contains("RANSAC found no pose"), "{err}");
        assert!(!out.contains("cam_from_lidar"), "{out}");
        assert_times_printed(&out);
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn model_info_register_and_demo_with_the_default_model() {
    if !have_runtime() || !have_default_model() {
        return;
    }
    let (code, out, err) = vp2p(&["model", "info"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("<embedded default model>: vp2p model (plan version 1)"), "{out}");
    assert!(
        out.contains("point_features")
            && out.contains("pixel_descriptors")
            && out.contains("vp2p.pair_options"),
        "{out}"
    );

    let d = tmp_dir("demo");
    let (code, out, err) = vp2p(&["demo", "--out", d.to_str().unwrap(), "--threads", "2"]);
    // A weak model may find no pose: exit 3 with one line and the stage times, not a crash.
    if code == 3 {
        assert!(err.starts_with("no pose: ") && err.trim_end().lines().count() == 1, "{err}");
        assert_times_printed(&out);
    } else {
        assert_eq!(code, 0, "{err}");
        assert!(out.contains("error against the calibration: RTE"), "{out}");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("registration.json")).unwrap())
                .unwrap();
        assert!(v["error"]["rte_m"].is_number() && v["time_ms"]["total"].is_number());
        // The settings it ran with: the model's own (the shipped model's upright solver).
        assert_eq!(v["inference"]["pnp"]["solver"], "upright", "{v}");
        let overlay = image::open(d.join("overlay.png")).unwrap();
        assert!(overlay.height() > 2 * 375, "estimate above ground truth");
    }

    let Some(root) = kitti_raw() else { return };
    let drive = root.join("2011_09_26_drive_unknown_sync");
    let (json, png) = (d.join("kitti.json"), d.join("kitti.png"));
    let (image, cloud) = (
        drive.join("image_02/data/0000000000.png"),
        drive.join("velodyne_points/data/0000000000.bin"),
    );
    let args = [
        "register",
        "--image",
        image.to_str().unwrap(),
        "--cloud",
        cloud.to_str().unwrap(),
        "--calib",
        root.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--overlay",
        png.to_str().unwrap(),
        "--refine",
    ];
    let (code, out, err) = vp2p(&args);
    // An untrained or weak model may find no pose: that is exit 3 with one line and the stage
    // times, not a crash.
    if code == 3 {
        assert!(err.starts_with("no pose: ") && err.trim_end().lines().count() == 1, "{err}");
        assert_times_printed(&out);
        return;
    }
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("cam_from_lidar (camera 2)") && out.contains("RTE"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["cam_from_lidar"].as_array().unwrap().len(), 4);
    assert_eq!(v["cam_from_lidar"][3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    assert!(v["inliers"].as_u64().unwrap() >= 6);
    assert_eq!(v["inference"]["matcher"]["kind"], "dual_softmax", "{}", v["inference"]);
    assert_eq!(
        v["correspondences"].as_array().unwrap().len() as u64,
        v["num_correspondences"].as_u64().unwrap()
    );
    // The support is the inliers' share; a low one is flagged in the JSON and warned on stderr.
    let share = v["inliers"].as_f64().unwrap() / v["num_correspondences"].as_f64().unwrap();
    assert!((v["support"].as_f64().unwrap() - share).abs() < 1e-12, "{}", v["support"]);
    let low = share < vp2p_core::support::LOW_SUPPORT_SHARE;
    assert_eq!(v["low_support"].as_bool(), Some(low));
    assert_eq!(err.contains("warning: low support"), low, "{err}");
    assert!(out.contains("support: "), "{out}");
    for k in ["preprocess", "plan", "network", "match", "pnp", "refine", "total"] {
        assert!(v["time_ms"][k].is_number(), "{k}");
    }
    assert!(v["error"]["rte_m"].is_number() && v["error"]["rre_deg"].is_number());
    assert!(image::open(&png).unwrap().height() > 2 * 375);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn outputs_never_overwrite_inputs_and_threads_are_bounded() {
    let d = tmp_dir("outputs");
    let (img, cloud, calib) = small_frame(&d);
    let before: Vec<Vec<u8>> =
        [&img, &cloud, &calib].iter().map(|p| std::fs::read(p).unwrap()).collect();
    let reg = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> =
            ["register", "--image", &img, "--cloud", &cloud, "--calib", &calib]
                .iter()
                .map(|s| s.to_string())
                .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let run = |v: Vec<String>, file: &str, what: &str| {
        assert_bad(&v.iter().map(String::as_str).collect::<Vec<_>>(), file, what)
    };
    let dotted = d.join(".").join("cloud.bin");
    let dotted = dotted.to_str().unwrap();
    run(reg(&["--json", &img]), &img, "--json names the image");
    run(reg(&["--overlay", dotted]), dotted, "--overlay names the cloud");
    run(reg(&["--json", &calib]), &calib, "--json names the calibration");
    let out = d.join("out.json");
    let o = out.to_str().unwrap();
    run(reg(&["--json", o, "--overlay", o]), o, "--overlay and --json name the same file");
    #[cfg(unix)]
    {
        let link = d.join("link.png");
        std::os::unix::fs::symlink(&img, &link).unwrap();
        run(
            reg(&["--overlay", link.to_str().unwrap()]),
            link.to_str().unwrap(),
            "--overlay names the image",
        );
    }
    let model = d.join("m.onnx");
    std::fs::write(&model, b"not a model").unwrap();
    let m = model.to_str().unwrap();
    run(reg(&["--model", m, "--json", m]), m, "--json names the model");
    let after: Vec<Vec<u8>> =
        [&img, &cloud, &calib].iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert!(before == after, "no input was touched");
    assert!(!out.exists());

    // --threads: 0 is refused, thousands are capped (with a warning) before anything starts.
    run(reg(&["--threads", "0"]), "--threads 0", "at least 1 thread");
    let none = d.join("none.onnx");
    let (code, _, err) = vp2p(
        &reg(&["--threads", "5000", "--model", none.to_str().unwrap()])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.starts_with("warning: --threads 5000 is more than this machine can use: capped to"),
        "{err}"
    );
    assert!(err.contains("none.onnx: no such model file"), "{err}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_cloud_out_of_every_range_exits_2_not_101() {
    if !have_runtime() || !have_default_model() {
        return;
    }
    let d = tmp_dir("far");
    let (img, _, calib) = small_frame(&d);
    // Coordinates all huge but finite: no point survives the voxel grid (this panicked).
    let far = d.join("far.bin");
    let pts: Vec<u8> = (0..2000)
        .flat_map(|i| [3e38f32, -1e30 * i as f32, 1e37, 0.5])
        .flat_map(f32::to_le_bytes)
        .collect();
    std::fs::write(&far, pts).unwrap();
    let f = far.to_str().unwrap();
    assert_bad(&["register", "--image", &img, "--cloud", f, "--calib", &calib], f, "no point left");
    std::fs::remove_dir_all(&d).ok();
}
