//! The `vp2p` binary end to end: good inputs print what they hold, bad inputs exit with code 2
//! and one clear line naming the file.

use std::path::{Path, PathBuf};
use std::process::Command;

fn vp2p(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vp2p")).args(args).output().expect("run vp2p");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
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
    std::fs::write(&calib, "fx: 500\nfy: 500\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n")
        .unwrap();
    let (code, out, _) = vp2p(&["inspect", calib.to_str().unwrap()]);
    assert_eq!(code, 0);
    assert!(out.contains("camera camera: fx 500.000"), "{out}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn inspect_reports_the_shared_kitti_raw_drive() {
    let root =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti-raw/2011_09_26");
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
    let (code, _, err) =
        vp2p(&["synth", "--out", out.to_str().unwrap(), "--frames", "2", "--seed", "1"]);
    assert_eq!(code, 0, "{err}");
    let (code, text, err) = vp2p(&["inspect", "--json", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["layout"], "kitti-odometry");
    assert_eq!(v["frames"], 2);
    assert_eq!(v["first_frame"]["image_size"], serde_json::json!([1242, 375]));
    std::fs::remove_dir_all(&d).ok();
}

/// Runs vp2p, killed after `secs` seconds (a hang is a failure, not a stuck test run).
fn vp2p_within(secs: u64, args: &[&str]) -> (i32, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vp2p"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run vp2p");
    let start = std::time::Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            return (status.code().unwrap_or(-1), err);
        }
        if start.elapsed().as_secs() >= secs {
            child.kill().ok();
            panic!("vp2p {args:?} still running after {secs} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn hostile_files_exit_2_before_memory_is_reserved() {
    let d = tmp_dir("hostile");
    let odo = |tr: &str| {
        let p = "721.5 0 609.6 0 0 721.5 172.9 0 0 0 1 0";
        format!("P0: {p}\nP1: {p}\nP2: {p}\nP3: {p}\nTr: {tr}\n")
    };
    let mut jpeg = Vec::new();
    let noise = image::RgbImage::from_fn(64, 32, |x, y| {
        image::Rgb([(x * 7 + y * 13) as u8, (x * y) as u8, (x ^ y) as u8])
    });
    noise.write_to(&mut std::io::Cursor::new(&mut jpeg), image::ImageFormat::Jpeg).unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        // Headers announcing far more points than the file holds, or than a cloud may hold.
        ("count.pcd", [b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 4000000000000\nDATA binary\n".to_vec(), vec![0u8; 12]].concat(), "4000000000000 points, more than the 10000000 points a cloud may hold"),
        ("count-bin.pcd", [b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 9000000\nDATA binary\n".to_vec(), vec![0u8; 12]].concat(), "truncated at byte"),
        ("count-ascii.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 9000000\nDATA ascii\n1 2 3\n".to_vec(), "the 6 bytes after the header hold at most 1"),
        ("count.ply", [b"ply\nformat binary_little_endian 1.0\nelement vertex 18446744073709551615\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec(), vec![0u8; 12]].concat(), "more than the 10000000 points"),
        ("count-ascii.ply", b"ply\nformat ascii 1.0\nelement vertex 9999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n".to_vec(), "truncated at byte"),
        ("count-width.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 18446744073709551615\nHEIGHT 2\nDATA ascii\n1 2 3\n".to_vec(), "overflows"),
        // An image that would decode to 20000 x 20000 pixels; a truncated JPEG.
        ("huge.png", vp2p_core::io::image::png_announcing(20_000, 20_000), "image is 20000 x 20000 pixels, more than the 16384 pixels a side"),
        ("cut.jpg", jpeg[..jpeg.len() - 40].to_vec(), "truncated at byte"),
        // Calibrations without meaning.
        ("scaled.txt", odo("0 -2 0 0 0 0 -1 0 1 0 0 0").into_bytes(), "'Tr' is not a rotation"),
        ("mirror.txt", odo("0 1 0 0 0 0 -1 0 1 0 0 0").into_bytes(), "determinant is -1.000000"),
        ("focal.txt", b"fx: 1e-300\nfy: 1e-300\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n".to_vec(), "focal length fx = 1e-300 pixels is outside [1, 1e6]"),
        ("twice.txt", format!("{}Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n", odo("1 0 0 0 0 1 0 0 0 0 1 0")).into_bytes(), "'Tr' is given twice (lines 5 and 6)"),
        ("twice.json", b"{\"cameras\": {}, \"cameras\": {}}".to_vec(), "the key 'cameras' is given twice"),
    ];
    for (name, bytes, what) in &cases {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        assert_bad(&p, what);
    }
    // A calibration of 17 MB (sparse): refused from its size, not read.
    let big = d.join("big.txt");
    std::fs::File::create(&big).unwrap().set_len(17 << 20).unwrap();
    assert_bad(&big, "too large: 17825792 bytes, more than the 16777216 bytes this reader accepts (a calibration)");
    // Devices and FIFOs are refused without opening them (a FIFO would block forever).
    let (code, err) = vp2p_within(30, &["inspect", "/dev/zero"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("/dev/zero: not a regular file (a character device)"), "{err}");
    let fifo = d.join("fifo.bin");
    if Command::new("mkfifo").arg(&fifo).status().is_ok_and(|s| s.success()) {
        let (code, err) = vp2p_within(30, &["inspect", fifo.to_str().unwrap()]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains("fifo.bin: not a regular file (a FIFO)"), "{err}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn numeric_options_outside_their_range_exit_2_with_one_line_naming_flag_and_range() {
    let register = ["register", "--image", "i.png", "--cloud", "c.bin", "--calib", "calib.txt"];
    let bench = ["bench", "--dataset", "synthetic", "--models", "oracle"];
    let cases: Vec<(Vec<&str>, &str, &str)> = vec![
        (
            [&register[..], &["--score-threshold", "1.5"]].concat(),
            "--score-threshold",
            "outside [0, 1]",
        ),
        (
            [&register[..], &["--score-threshold", "NaN"]].concat(),
            "--score-threshold",
            "outside [0, 1]",
        ),
        (
            [&register[..], &["--score-threshold", "high"]].concat(),
            "--score-threshold",
            "expected [0, 1]",
        ),
        (
            [&register[..], &["--ground-band-m", "0"]].concat(),
            "--ground-band-m",
            "outside (0, 1] metres",
        ),
        (
            [&register[..], &["--ground-band-m", "25"]].concat(),
            "--ground-band-m",
            "outside (0, 1] metres",
        ),
        (vec!["demo", "--score-threshold", "-0.5"], "--score-threshold", "outside [0, 1]"),
        ([&bench[..], &["--limit", "0"]].concat(), "--limit", "at least 1"),
        (
            [&bench[..], &["--synthetic-sequences", "0"]].concat(),
            "--synthetic-sequences",
            "outside [1, 10000] sequences",
        ),
        (
            [&bench[..], &["--synthetic-frames", "0"]].concat(),
            "--synthetic-frames",
            "outside [1, 100000] frames",
        ),
        (
            [&bench[..], &["--synthetic-frames", "1000000000000"]].concat(),
            "--synthetic-frames",
            "outside [1, 100000] frames",
        ),
        ([&bench[..], &["--shard", "3/2"]].concat(), "--shard", "1 <= K <= N <= 100000"),
        (vec!["synth", "--out", "x", "--frames", "0"], "--frames", "outside [1, 100000] frames"),
        (vec!["synth", "--out", "x", "--frames", "-4"], "--frames", "expected [1, 100000] frames"),
    ];
    for (args, flag, range) in cases {
        let (code, _, err) = vp2p(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: one line expected, got: {err}");
        assert!(
            err.contains(flag) && err.contains(range),
            "{args:?}: expected '{flag}' and '{range}' in: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!Path::new("x").exists(), "nothing written");
}
