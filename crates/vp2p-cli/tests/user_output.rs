//! What a user reads: no Rust `Debug` formatting in the JSON the tool writes (`run.json`,
//! `summary.json`, `register --json`), a bench of a `vp2p synth` drive that says which camera
//! it left out, the failed pairs counted by cause, `register --calib` taking a KITTI raw drive
//! folder, the LiDAR axes taken from the calibration (nuScenes') or said to be assumed, and an
//! overlay with its titles. The registering cases need ONNX Runtime and the default model, the
//! KITTI raw and nuScenes cases `../shared/data`; they skip with a message without them.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

#[path = "../../../tests/common/runtime.rs"]
#[allow(dead_code)] // its test_model: this suite tests the model built into the binary
mod runtime_check;
use runtime_check::have_runtime;

fn vp2p(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vp2p")).args(args).output().expect("run vp2p");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-user-output-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn shared(rel: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data").join(rel);
    if !p.exists() {
        eprintln!("skipped: ../shared/data is absent");
    }
    p.exists().then_some(p)
}

fn have_default_model() -> bool {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/vp2p-small.onnx");
    if !p.is_file() {
        eprintln!("skipped: no default model at {}", p.display());
    }
    p.is_file()
}

/// Whether `text` reads like Rust's `Debug` output of a struct, an enum or an option
/// (`PairOptions { voxel_size_m: 0.1, .. }`, `Epnp { sample_size: 5 }`, `UprightP2p`,
/// `Some(3)`) rather than names and units.
fn looks_like_debug(text: &str) -> bool {
    let camel = text.as_bytes().windows(3).any(|w| {
        w[0].is_ascii_uppercase() && w[1].is_ascii_lowercase() && w[2].is_ascii_uppercase()
    }) || text.split(|c: char| !c.is_ascii_alphanumeric()).any(|word| {
        // A capitalised word glued to digits and capitals, like `UprightP2p`.
        let b = word.as_bytes();
        b.len() > 3
            && b[0].is_ascii_uppercase()
            && b[1].is_ascii_lowercase()
            && b[1..].iter().any(|c| c.is_ascii_uppercase() || c.is_ascii_digit())
            && b[1..].iter().any(|c| c.is_ascii_lowercase())
    });
    text.contains("{ ") || text.contains(" }") || text.contains("Some(") || camel
}

/// Every string (and key) in `v` that looks like `Debug` output, with where it is; paths are
/// left out (a user's folder may be called anything).
fn debug_strings(v: &Value, at: &str, found: &mut Vec<String>) {
    match v {
        Value::String(t) if looks_like_debug(t) => found.push(format!("{at}: {t}")),
        Value::Array(a) => {
            a.iter().enumerate().for_each(|(i, x)| debug_strings(x, &format!("{at}[{i}]"), found))
        }
        Value::Object(o) => {
            for (k, x) in o {
                if looks_like_debug(k) {
                    found.push(format!("{at}: key {k}"));
                }
                if !matches!(k.as_str(), "image" | "cloud" | "source" | "path" | "root" | "example")
                {
                    debug_strings(x, &format!("{at}.{k}"), found);
                }
            }
        }
        _ => {}
    }
}

fn assert_no_debug(v: &Value, what: &str) {
    let mut found = Vec::new();
    debug_strings(v, "", &mut found);
    assert!(found.is_empty(), "{what} holds Debug formatting: {found:#?}");
}

#[test]
fn the_debug_check_catches_what_it_should() {
    for bad in [
        "PairOptions { voxel_size_m: 0.1 }",
        "Epnp { sample_size: 5 }",
        "UprightP2p",
        "Selection { sequences: None }",
        "Some(3)",
    ] {
        assert!(looks_like_debug(bad), "{bad}");
    }
    for good in [
        "upright",
        "sequences all; frames 0..4; cameras 2,3; limit none",
        r#"{"voxel_size_m":0.1,"num_points":40960}"#,
        "vp2p-synth seed 1, sequences b00, 2 frames each",
        "CAM_FRONT",
        "<embedded default model>",
    ] {
        assert!(!looks_like_debug(good), "{good}");
    }
}

/// A `vp2p synth` drive of `frames` frames (camera 2 only, as synth writes without --image-3).
fn synth(d: &Path, frames: usize) -> PathBuf {
    let root = d.join("synth");
    let (code, _, err) =
        vp2p(&["synth", "--out", s(&root), "--frames", &frames.to_string(), "--seed", "3"]);
    assert_eq!(code, 0, "{err}");
    root
}

#[test]
fn synth_then_bench_leaves_out_the_missing_camera_and_counts_failures_by_cause() {
    let d = tmp_dir("synth-bench");
    let root = synth(&d, 2);
    // The default cameras of KITTI odometry are 2 and 3; the drive has camera 2 only.
    let out = d.join("bench");
    let (code, stdout, err) = vp2p(&[
        "bench",
        "--dataset",
        "kitti-odometry",
        "--root",
        s(&root),
        "--models",
        "oracle",
        "--shard",
        "1/1",
        "--no-plots",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("camera 3: no images") && err.contains("left out"), "{err}");
    assert!(stdout.contains("| oracle | 2 | 0 |"), "camera 2's two pairs ran: {stdout}");
    assert!(stdout.contains("PnP-RANSAC with upright."), "{stdout}");
    for file in ["run.json", "summary.json"] {
        assert_no_debug(&json(&out.join(file)), file);
    }
    assert_eq!(
        json(&out.join("run.json"))["shard"]["selection"],
        "sequences all; frames all; cameras 2; limit none"
    );

    // Named in --cameras, camera 3 stays: a warning at the start, its pairs failed, and the
    // table counts them under their cause.
    let out = d.join("bench-23");
    let (code, stdout, err) = vp2p(&[
        "bench",
        "--dataset",
        "kitti-odometry",
        "--root",
        s(&root),
        "--models",
        "oracle",
        "--cameras",
        "2,3",
        "--no-plots",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("warning: camera 3: no images"), "{err}");
    assert!(stdout.contains("| oracle | 4 | 2 |"), "{stdout}");
    assert!(stdout.contains("Failed pairs by cause"), "{stdout}");
    assert!(
        stdout.contains("| oracle | 2 | error | "),
        "both of camera 3's pairs, one cause: {stdout}"
    );
    let v = json(&out.join("summary.json"));
    assert_eq!(v["failure_causes"][0]["pairs"], 2, "{v}");
    assert_eq!(v["failure_causes"][0]["kind"], "error", "{v}");
    assert!(v["failure_causes"][0]["example"].as_str().unwrap().contains("image_3"), "{v}");
    assert_no_debug(&v, "summary.json");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn register_takes_a_drive_folder_and_labels_its_overlay() {
    if !have_runtime() || !have_default_model() {
        return;
    }
    let Some(date) = shared("kitti-raw/2011_09_26") else { return };
    let drive = date.join("2011_09_26_drive_unknown_sync");
    let d = tmp_dir("drive");
    let (j, png) = (d.join("r.json"), d.join("r.png"));
    let (code, out, err) = vp2p(&[
        "register",
        "--image",
        s(&drive.join("image_02/data/0000000000.png")),
        "--cloud",
        s(&drive.join("velodyne_points/data/0000000000.bin")),
        "--calib",
        s(&drive),
        "--json",
        s(&j),
        "--overlay",
        s(&png),
    ]);
    // A weak model may find no pose (exit 3); the calibration was read either way.
    if code == 3 {
        return;
    }
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("cam_from_lidar (camera 2)"), "{out}");
    assert!(out.contains("of the 5120 cells of the 40x128 feature grid"), "{out}");
    assert!(out.contains("the estimate above, the ground truth of the calibration below"), "{out}");
    assert!(!err.contains("assumed"), "KITTI's axes are known: {err}");
    let v = json(&j);
    assert_no_debug(&v, "register's JSON");
    assert_eq!(v["lidar_axes"], "forward-left-up");
    assert!(v["error"]["rte_m"].is_number(), "the drive's calibration holds the ground truth");
    let img = image::open(&png).unwrap().to_rgb8();
    assert!(img.height() > 2 * 375 + 60, "two panels, their titles, the legend and the bar");
    // The title band above the first panel holds white text on the dark band.
    let white = (0..20).flat_map(|y| (0..400).map(move |x| (x, y)));
    assert!(white.filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c > 200)).count() > 50);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn lidar_axes_come_from_the_calibration_or_are_said_to_be_assumed() {
    if !have_runtime() || !have_default_model() {
        return;
    }
    let d = tmp_dir("axes");
    if let Some(n) = shared("nuscenes-sample") {
        let file = |suffix: &str| {
            std::fs::read_dir(&n)
                .unwrap()
                .map(|e| e.unwrap().path())
                .find(|p| p.to_str().unwrap().ends_with(suffix))
                .unwrap()
        };
        let (image, cloud) = (file(".jpg"), file(".pcd.bin"));
        let args = ["register", "--image", s(&image), "--cloud", s(&cloud), "--calib"];
        let (code, out, err) =
            vp2p(&[&args[..], &[s(&n.join("calib.json")), "--json", "-"]].concat());
        assert!(code == 0 || code == 3, "{err}");
        assert!(!err.contains("assumed"), "nuScenes' axes are known: {err}");
        if code == 0 {
            let v: Value = serde_json::from_str(&out).unwrap();
            assert_eq!(v["lidar_axes"], "right-forward-up", "nuScenes' LiDAR: x right, y forward");
            assert_eq!(v["camera"], "CAM_FRONT");
            assert_no_debug(&v, "register's JSON");
        }
    }
    // A plain intrinsics file says nothing of the LiDAR: the axes are assumed, and said so.
    let root = synth(&d, 1);
    let seq = root.join("sequences/00");
    let plain = d.join("intrinsics.txt");
    std::fs::write(
        &plain,
        "fx: 721.5377\nfy: 721.5377\ncx: 609.5593\ncy: 172.854\nwidth: 1242\nheight: 375\n",
    )
    .unwrap();
    let (code, out, err) = vp2p(&[
        "register",
        "--image",
        s(&seq.join("image_2/000000.png")),
        "--cloud",
        s(&seq.join("velodyne/000000.bin")),
        "--calib",
        s(&plain),
    ]);
    // With the report (an error or no pose is one line).
    assert!(code == 0 || code == 3, "{err}");
    if code == 0 {
        assert!(err.contains("assumed x forward, y left, z up"), "{err}");
        assert!(out.contains("cam_from_lidar (camera):"), "the plain file's camera, once: {out}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn an_installed_binary_finds_onnx_runtime_in_the_lib_folder_beside_its_bin() {
    if !have_runtime() {
        return;
    }
    let lib = vp2p_core::network::runtime::locate_library().unwrap();
    let d = tmp_dir("install");
    let prefix = d.join("prefix");
    std::fs::create_dir_all(prefix.join("bin")).unwrap();
    std::fs::create_dir_all(prefix.join("lib")).unwrap();
    std::fs::copy(env!("CARGO_BIN_EXE_vp2p"), prefix.join("bin/vp2p")).unwrap();
    std::fs::copy(&lib, prefix.join("lib").join(lib.file_name().unwrap())).unwrap();
    let elsewhere = d.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let out = Command::new(prefix.join("bin/vp2p"))
        .args(["model", "info"])
        .current_dir(&elsewhere)
        .env_remove("ORT_DYLIB_PATH")
        .output()
        .unwrap();
    let (stdout, stderr) =
        (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    let want = format!("run by {}", prefix.join("lib").join(lib.file_name().unwrap()).display());
    assert!(stdout.contains(&want), "expected '{want}' in: {stdout}");
    std::fs::remove_dir_all(&d).ok();
}
