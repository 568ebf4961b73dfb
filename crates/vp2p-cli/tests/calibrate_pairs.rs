//! `vp2p calibrate --pairs LIST.csv --calib FILE`: a drive given as a list of files (here the
//! frames `vp2p synth` writes, with a known extrinsic), calibrated from a perturbed guess, with
//! the calibration's extrinsic as the layout's when it holds one; and its bad inputs: one line,
//! exit code 2, nothing written.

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
    let d = std::env::temp_dir().join(format!("vp2p-pairs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

type Pose = ([[f64; 3]; 3], [f64; 3]);

/// A synthetic drive of `frames` frames in `d/drive`, its sequence folder and the rig's
/// extrinsic of camera 2 (calib.txt's `Tr` with `P2`'s baseline, as the data layer reads it).
fn synth(d: &Path, frames: usize) -> (PathBuf, Pose) {
    let root = d.join("drive");
    let (code, _, err) =
        vp2p(&["synth", "--out", s(&root), "--frames", &frames.to_string(), "--seed", "3"]);
    assert_eq!(code, 0, "{err}");
    let seq = root.join("sequences/00");
    let text = std::fs::read_to_string(seq.join("calib.txt")).unwrap();
    let row = |key: &str| -> Vec<f64> {
        let line = text.lines().find(|l| l.starts_with(&format!("{key}:"))).unwrap();
        line.split_once(':').unwrap().1.split_whitespace().map(|t| t.parse().unwrap()).collect()
    };
    let (p, tr) = (row("P2"), row("Tr"));
    let (fx, cx, fy, cy) = (p[0], p[2], p[5], p[6]);
    let z = p[11];
    let b = [(p[3] - cx * z) / fx, (p[7] - cy * z) / fy, z];
    let mut rot = [[0.0; 3]; 3];
    let mut t = [0.0; 3];
    for i in 0..3 {
        for j in 0..3 {
            rot[i][j] = tr[4 * i + j];
        }
        t[i] = tr[4 * i + 3] + b[i];
    }
    (seq, (rot, t))
}

/// The synthetic camera's intrinsics as a plain calibration file, with the extrinsic or not.
fn plain_calib(path: &Path, seq: &Path, extrinsic: Option<&Pose>) {
    let text = std::fs::read_to_string(seq.join("calib.txt")).unwrap();
    let line = text.lines().find(|l| l.starts_with("P2:")).unwrap();
    let p: Vec<f64> = line[3..].split_whitespace().map(|t| t.parse().unwrap()).collect();
    let png = std::fs::read(seq.join("image_2/000000.png")).unwrap();
    let (w, h) = (
        u32::from_be_bytes(png[16..20].try_into().unwrap()),
        u32::from_be_bytes(png[20..24].try_into().unwrap()),
    );
    let mut out = format!(
        "fx: {}\nfy: {}\ncx: {}\ncy: {}\nwidth: {w}\nheight: {h}\n",
        p[0], p[5], p[2], p[6]
    );
    if let Some((r, t)) = extrinsic {
        let v: Vec<String> =
            (0..3).flat_map(|i| [r[i][0], r[i][1], r[i][2], t[i]]).map(|x| x.to_string()).collect();
        out.push_str(&format!("cam_from_lidar: {}\n", v.join(" ")));
    }
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, out).unwrap();
}

/// `list_dir/list.csv` naming the frames of `seq` by paths relative to the list's folder, with
/// a `name` column when `names` is set.
fn write_list(list_dir: &Path, seq: &Path, frames: usize, names: bool) -> PathBuf {
    std::fs::create_dir_all(list_dir).unwrap();
    // The lists lie beside the drive: `../drive/sequences/00/...`.
    let rel = Path::new("..").join(seq.strip_prefix(list_dir.parent().unwrap()).unwrap());
    let mut text = String::from(if names { "name,cloud,image\n" } else { "image,cloud\n" });
    for i in 0..frames {
        let (img, cloud) =
            (rel.join(format!("image_2/{i:06}.png")), rel.join(format!("velodyne/{i:06}.bin")));
        if names {
            text.push_str(&format!("frame-{i},{},{}\n", s(&cloud), s(&img)));
        } else {
            text.push_str(&format!("{},{}\n", s(&img), s(&cloud)));
        }
    }
    let p = list_dir.join("list.csv");
    std::fs::write(&p, text).unwrap();
    p
}

/// `truth` turned by 1.5 deg about a tilted axis and moved by 6 cm: a guess as JSON.
fn perturbed_guess(d: &Path, truth: &Pose) -> PathBuf {
    let (a, k) = (1.5f64.to_radians(), (1.0f64 / 3.0).sqrt());
    let (c, sn) = (a.cos(), a.sin());
    // Rodrigues about (k, k, k).
    let m = [[0.0, -k, k], [k, 0.0, -k], [-k, k, 0.0]];
    let mut turn = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let mm: f64 = (0..3).map(|l| m[i][l] * m[l][j]).sum();
            turn[i][j] = if i == j { 1.0 } else { 0.0 } + sn * m[i][j] + (1.0 - c) * mm;
        }
    }
    let rot: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| (0..3).map(|l| turn[i][l] * truth.0[l][j]).sum()).collect())
        .collect();
    let t = [truth.1[0] + 0.04, truth.1[1] - 0.03, truth.1[2] + 0.03];
    let v = serde_json::json!({ "rotation": rot, "translation": t });
    let p = d.join("guess.json");
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

/// Rotation (degrees) and translation (metres) between a 4x4 JSON pose and `truth`.
fn error_of(v: &serde_json::Value, truth: &Pose) -> (f64, f64) {
    let m: Vec<Vec<f64>> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect();
    let tr: f64 = (0..3).map(|i| (0..3).map(|k| m[k][i] * truth.0[k][i]).sum::<f64>()).sum();
    let angle = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    let dist = (0..3).map(|i| (m[i][3] - truth.1[i]).powi(2)).sum::<f64>().sqrt();
    (angle, dist)
}

#[test]
fn a_list_with_a_plain_calibration_is_calibrated_from_a_perturbed_guess() {
    let d = tmp_dir("plain");
    let (seq, truth) = synth(&d, 6);
    let list = write_list(&d.join("lists"), &seq, 6, false);
    let calib = d.join("calib/plain.txt");
    plain_calib(&calib, &seq, None);
    let guess = perturbed_guess(&d, &truth);
    let out = d.join("out");
    let (code, text, err) = vp2p(&[
        "calibrate",
        "--pairs",
        s(&list),
        "--calib",
        s(&calib),
        "--initial",
        s(&guess),
        "--prior-deg",
        "4",
        "--prior-m",
        "0.3",
        "--bootstrap",
        "2",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("from 6 frames"), "{text}");
    // The plain file holds no extrinsic: nothing to compare with.
    assert!(!text.contains("against the layout's"), "{text}");
    let v = json(&out.join("calibration.json"));
    assert_eq!(v["layout"], "pair list");
    assert_eq!(v["sequence"], "list");
    assert!(v.get("layout_calibration").is_none(), "{v}");
    assert_eq!(v["frames"].as_array().unwrap().len(), 6);
    let (a0, t0) = error_of(&v["initial"], &truth);
    let (a, t) = error_of(&v["cam_from_lidar"], &truth);
    assert!(a0 > 1.0 && t0 > 0.04, "the start: {a0} deg, {t0} m");
    assert!(a < 0.6 * a0 && a < 1.0, "rotation error {a} deg, from {a0}: {v}");
    assert!(t < 0.15, "translation error {t} m, from {t0}: {v}");
    for f in ["calib_plain.txt", "score_axes.png", "overlay_000000.png", "overlay_000005.png"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // The written plain file reads back as a calibration of the same camera.
    let (code, _, err) = vp2p(&["inspect", s(&out.join("calib_plain.txt"))]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn a_calibration_with_the_extrinsic_is_the_layouts_and_frames_and_every_choose_rows() {
    let d = tmp_dir("kitti");
    let (seq, truth) = synth(&d, 6);
    let list = write_list(&d.join("lists"), &seq, 6, true);
    let guess = perturbed_guess(&d, &truth);
    let out = d.join("out");
    let (code, text, err) = vp2p(&[
        "calibrate",
        "--pairs",
        s(&list),
        "--calib",
        s(&seq.join("calib.txt")),
        "--camera",
        "2",
        "--frames",
        "1..",
        "--every",
        "2",
        "--initial",
        s(&guess),
        "--prior-deg",
        "4",
        "--prior-m",
        "0.3",
        "--bootstrap",
        "0",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("from 3 frames"), "{text}");
    assert!(text.contains("against the layout's own calibration"), "{text}");
    let v = json(&out.join("calibration.json"));
    let names: Vec<&str> =
        v["frames"].as_array().unwrap().iter().map(|f| f["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["frame-1", "frame-3", "frame-5"], "{v}");
    let (a, t) = error_of(&v["layout_calibration"], &truth);
    assert!(a < 1e-3 && t < 1e-4, "the layout's calibration is calib.txt's: {a} deg, {t} m");
    let e = &v["error_against_layout"];
    assert!(e["rre_deg"].as_f64().unwrap() < 1.0 && e["rte_m"].as_f64().unwrap() < 0.15, "{v}");
    // A KITTI calib.txt gets its calibrated copy; the overlays are named by the rows' names.
    for f in ["calib.txt", "overlay_frame-1.png", "overlay_frame-5.png"] {
        assert!(out.join(f).is_file(), "{f}");
    }
}

#[test]
fn the_bench_takes_a_list_and_needs_a_known_extrinsic() {
    let d = tmp_dir("bench");
    let (seq, truth) = synth(&d, 3);
    let list = write_list(&d.join("lists"), &seq, 3, false);
    let known = d.join("calib/known.txt");
    plain_calib(&known, &seq, Some(&truth));
    let out = d.join("bench");
    let (code, text, err) = vp2p(&[
        "calibrate",
        "--bench",
        "--pairs",
        s(&list),
        "--calib",
        s(&known),
        "--levels",
        "1.5:0.05",
        "--seeds",
        "1",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("1.5 deg, 0.05 m"), "{text}");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 2, "{csv}");
    assert!(csv.lines().nth(1).unwrap().starts_with("camera,"), "the plain file's camera: {csv}");
    let unknown = d.join("calib/unknown.txt");
    plain_calib(&unknown, &seq, None);
    let out = d.join("bench-unknown");
    let (code, _, err) = vp2p(&[
        "calibrate",
        "--bench",
        "--pairs",
        s(&list),
        "--calib",
        s(&unknown),
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("unknown.txt") && err.contains("holds no extrinsic"), "{err}");
    assert!(!out.exists(), "nothing written");
}

/// Exit code 2, one stderr line containing each of `what`, and no output folder.
fn assert_bad(args: &[&str], out: &Path, what: &[&str]) {
    let (code, _, err) = vp2p(args);
    assert_eq!(code, 2, "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line expected, got: {err}");
    for w in what {
        assert!(err.contains(w), "expected '{w}' in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "nothing written: {err}");
}

#[test]
fn bad_lists_get_one_line_naming_the_file_and_exit_2() {
    let d = tmp_dir("bad");
    let (seq, truth) = synth(&d, 2);
    let calib = d.join("calib/plain.txt");
    plain_calib(&calib, &seq, None);
    let guess = perturbed_guess(&d, &truth);
    let out = d.join("out");
    let (c, g, o) = (s(&calib), s(&guess), s(&out));
    let img = |i: usize| seq.join(format!("image_2/{i:06}.png"));
    let cloud = |i: usize| seq.join(format!("velodyne/{i:06}.bin"));
    let list = |name: &str, bytes: &[u8]| {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let run = |l: &Path, what: &[&str]| {
        assert_bad(
            &["calibrate", "--pairs", s(l), "--calib", c, "--initial", g, "--out", o],
            &out,
            what,
        )
    };
    // A missing column, an empty list, a header alone.
    let l = list("scan.csv", format!("image,scan\n{},{}\n", s(&img(0)), s(&cloud(0))).as_bytes());
    run(&l, &["scan.csv", "no column cloud"]);
    run(&list("empty.csv", b""), &["empty.csv", "is empty"]);
    run(&list("header.csv", b"image,cloud\r\n\r\n"), &["header.csv", "no rows"]);
    // A row whose file is missing, or is no image, or no scan.
    let good = format!("{},{}\n", s(&img(0)), s(&cloud(0)));
    let l =
        list("missing.csv", format!("image,cloud\n{good}{},nowhere.bin\n", s(&img(1))).as_bytes());
    run(&l, &["missing.csv: row 2 (line 3)", "nowhere.bin", "no such cloud file"]);
    let not_png = list("not-an-image.png", b"hello");
    let l = list(
        "bad-image.csv",
        format!("image,cloud\n{},{}\n", s(&not_png), s(&cloud(0))).as_bytes(),
    );
    run(&l, &["bad-image.csv: row 1 (line 2)", "not-an-image.png", "unreadable image"]);
    let short = list("short.bin", b"12345");
    let l = list(
        "bad-cloud.csv",
        format!("image,cloud\n{good}{},{}\n", s(&img(1)), s(&short)).as_bytes(),
    );
    run(&l, &["bad-cloud.csv: row 2 (line 3)", "short.bin", "not a multiple"]);
    // A list that is not UTF-8, or absurdly large (a sparse file: nothing is read).
    let l = list("latin1.csv", b"image,cloud\n\xe9t\xe9.png,a.bin\n");
    run(&l, &["latin1.csv", "not UTF-8"]);
    let huge = d.join("huge.csv");
    std::fs::File::create(&huge).unwrap().set_len(64 << 20).unwrap();
    run(&huge, &["huge.csv", "too large"]);
    // A row whose fields do not match the header.
    let l = list("fields.csv", format!("image,cloud\n{good}{}\n", s(&img(1))).as_bytes());
    run(&l, &["fields.csv: row 2 (line 3)", "1 fields"]);
    // Rows outside --frames.
    let l =
        list("two.csv", format!("image,cloud\n{good}{},{}\n", s(&img(1)), s(&cloud(1))).as_bytes());
    assert_bad(
        &[
            "calibrate",
            "--pairs",
            s(&l),
            "--calib",
            c,
            "--initial",
            g,
            "--frames",
            "5..",
            "--out",
            o,
        ],
        &out,
        &["two.csv", "no frames"],
    );
    // One image of another size: the plain file states the size; KITTI's calib.txt does not,
    // and the intrinsics then differ.
    let small = d.join("small.png");
    image::RgbImage::new(620, 188).save(&small).unwrap();
    let l = list(
        "sizes.csv",
        format!("image,cloud\n{good}{},{}\n", s(&small), s(&cloud(1))).as_bytes(),
    );
    run(&l, &["sizes.csv: row 2 (line 3)", "small.png", "620x188"]);
    let kitti = s(&seq.join("calib.txt")).to_string();
    assert_bad(
        &["calibrate", "--pairs", s(&l), "--calib", &kitti, "--initial", g, "--out", o],
        &out,
        &["small.png", "one drive, one camera"],
    );
    // A camera the calibration lacks.
    assert_bad(
        &["calibrate", "--pairs", s(&l), "--calib", c, "--camera", "3", "--initial", g, "--out", o],
        &out,
        &["plain.txt", "no camera '3'"],
    );
    // --pairs goes with --calib and without --root or --bag.
    for args in [
        vec!["calibrate", "--pairs", s(&l), "--initial", g, "--out", o],
        vec!["calibrate", "--pairs", s(&l), "--calib", c, "--root", s(&d), "--out", o],
        vec!["calibrate", "--pairs", s(&l), "--calib", c, "--bag", s(&l), "--out", o],
        vec!["calibrate", "--root", s(&d), "--calib", c, "--out", o],
    ] {
        let (code, _, err) = vp2p(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(!out.exists());
    }
}
