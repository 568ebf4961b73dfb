//! The `vp2p` binary end to end: good inputs print what they hold, bad inputs exit with code 2
//! and one clear line naming the file.

use std::path::{Path, PathBuf};
use std::process::Command;

fn vp2p(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vp2p")).args(args).output().expect("run vp2p");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn floats(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Exit code 2, a single stderr line that names the file and contains `what`.
fn assert_bad(path: &Path, what: &str) {
    let (code, _, err) = vp2p(&["inspect", path.to_str().unwrap()]);
    assert_eq!(code, 2, "{}: {err}", path.display());
    assert_eq!(err.trim_end().lines().count(), 1, "one line expected, got: {err}");
    assert!(err.contains(&path.display().to_string()), "the message names the file: {err}");
    assert!(err.contains(what), "expected '{what}' in: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_inputs_exit_2_with_one_line_naming_the_file() {
    let d = tmp_dir("bad");
    let good = floats(&[1.0, 2.0, 3.0, 0.5, 4.0, 5.0, 6.0, 0.25]);
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated.bin", good[..30].to_vec(), "not a multiple of the 16-byte record"),
        ("nan.bin", floats(&[1.0, f32::NAN, 3.0, 0.5]), "non-finite value"),
        ("inf.pcd.bin", floats(&[1.0, 2.0, f32::INFINITY, 0.5, 1.0]), "non-finite value"),
        ("empty.bin", vec![], "holds no points"),
        ("short.pcd.bin", good[..16].to_vec(), "not a multiple of the 20-byte record"),
        ("header.pcd", b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2\n".to_vec(), "no z field"),
        ("trunc.pcd", [b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary\n".to_vec(), vec![0u8; 13]].concat(), "truncated"),
        ("nohead.ply", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\n".to_vec(), "no end_header"),
        ("trunc.ply", [b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec(), vec![0u8; 20]].concat(), "truncated"),
        ("garbage.png", b"not an image".to_vec(), "unreadable image"),
        ("calib.txt", b"P0: 1 2 3\nTr: 1 0 0 0 0 1 0 0 0 0 1 0\n".to_vec(), "'P0' has 3 values, expected 12"),
        ("unknown.txt", b"hello: world\n".to_vec(), "not a known calibration"),
        ("calib.json", b"{\"cameras\": 3".to_vec(), "invalid JSON"),
    ];
    for (name, bytes, what) in &cases {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        assert_bad(&p, what);
    }
    // A truncated PNG (a real header, half the data).
    let png = d.join("half.png");
    image::RgbImage::new(64, 64).save(&png).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    std::fs::write(&png, &bytes[..bytes.len() / 2]).unwrap();
    assert_bad(&png, "truncated at byte");
    assert_bad(&d.join("missing.bin"), "no such file");
    // A folder that is no dataset.
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert_bad(&empty, "not a dataset folder");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn good_inputs_are_described() {
    let d = tmp_dir("good");
    let bin = d.join("000000.bin");
    std::fs::write(&bin, floats(&[1.0, 2.0, 3.0, 0.5, -4.0, 5.0, 6.0, 0.25])).unwrap();
    let (code, out, err) = vp2p(&["inspect", "--json", bin.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["points"], 2);
    assert_eq!(v["bounds_min"][0], -4.0);
    let calib = d.join("camera.txt");
    std::fs::write(&calib, "fx: 500\nfy: 500\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n").unwrap();
    let (code, out, _) = vp2p(&["inspect", calib.to_str().unwrap()]);
    assert_eq!(code, 0);
    assert!(out.contains("camera camera: fx 500.000"), "{out}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn inspect_reports_the_shared_kitti_raw_drive() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti-raw/2011_09_26");
    if !root.is_dir() {
        eprintln!("skipping inspect_reports_the_shared_kitti_raw_drive: ../shared/data is absent");
        return;
    }
    let (code, out, err) = vp2p(&["inspect", root.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("KITTI raw dataset, 78 frames"), "{out}");
    assert!(out.contains("2011_09_26_drive_unknown_sync: 78 frames"), "{out}");
}

#[test]
fn synth_writes_a_sequence_that_inspect_reads() {
    let d = tmp_dir("synth");
    let out = d.join("seq");
    let (code, _, err) = vp2p(&["synth", "--out", out.to_str().unwrap(), "--frames", "2", "--seed", "1"]);
    assert_eq!(code, 0, "{err}");
    let (code, text, err) = vp2p(&["inspect", "--json", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["layout"], "kitti-odometry");
    assert_eq!(v["frames"], 2);
    assert_eq!(v["first_frame"]["image_size"], serde_json::json!([1242, 375]));
    std::fs::remove_dir_all(&d).ok();
}
