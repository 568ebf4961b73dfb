//! `vp2p calibrate` end to end on a synthetic rig with a known extrinsic (vp2p synth), and its
//! bad inputs: one line, exit code 2, nothing half-written. The case on the shared KITTI raw
//! drive skips when `../shared/data` is absent.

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
    let d = std::env::temp_dir().join(format!("vp2p-calibrate-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A synthetic drive of `frames` frames.
fn synth(d: &Path, frames: usize) -> PathBuf {
    let root = d.join("drive");
    let (code, _, err) = vp2p(&[
        "synth",
        "--out",
        root.to_str().unwrap(),
        "--frames",
        &frames.to_string(),
        "--seed",
        "3",
    ]);
    assert_eq!(code, 0, "{err}");
    root
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The synthetic rig's extrinsic (the KITTI rig's nominal axes and lever arm), turned by 1.5 deg
/// about a tilted axis and moved by 6 cm: a guess as JSON.
fn perturbed_guess(d: &Path) -> PathBuf {
    let (a, s) = (1.5f64.to_radians(), (1.0f64 / 3.0).sqrt());
    let (c, sn) = (a.cos(), a.sin());
    // Rodrigues about (s, s, s).
    let k = [[0.0, -s, s], [s, 0.0, -s], [-s, s, 0.0]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let kk: f64 = (0..3).map(|m| k[i][m] * k[m][j]).sum();
            r[i][j] = if i == j { 1.0 } else { 0.0 } + sn * k[i][j] + (1.0 - c) * kk;
        }
    }
    let nominal = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]];
    let mut rot = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            rot[i][j] = (0..3).map(|m| r[i][m] * nominal[m][j]).sum();
        }
    }
    let v = serde_json::json!({ "rotation": rot, "translation": [0.05, -0.02, -0.25] });
    let p = d.join("guess.json");
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

#[test]
fn a_synthetic_rig_is_recovered_from_a_perturbed_guess_and_its_calib_file_reads_back() {
    let d = tmp_dir("synthetic");
    let root = synth(&d, 6);
    let guess = perturbed_guess(&d);
    let out = d.join("out");
    let (code, text, err) = vp2p(&[
        "calibrate",
        "--root",
        root.to_str().unwrap(),
        "--initial",
        guess.to_str().unwrap(),
        "--prior-deg",
        "4",
        "--prior-m",
        "0.3",
        "--bootstrap",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("against the layout's own calibration"), "{text}");
    let v = json(&out.join("calibration.json"));
    let start = &v["error_against_layout"];
    let rre = start["rre_deg"].as_f64().unwrap();
    // The guess is about 1.5 deg off (the turn, on top of the rig's own small rotation).
    let initial = vp2p_core_free_angle(&v);
    assert!(initial > 1.0, "{v}");
    assert!(rre < 0.6 * initial, "rotation error {rre} deg, from {initial}: {v}");
    assert!(start["rte_m"].as_f64().unwrap() < 0.15, "{v}");
    assert!(v["frames"].as_array().unwrap().len() == 6);
    assert!(v["curvature"].as_array().unwrap().len() == 6);
    for f in ["calib.txt", "calib_plain.txt", "score_axes.png", "overlay_000000.png"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // The written calib.txt gives back the result for camera 2.
    let (code, text, err) = vp2p(&["inspect", out.join("calib.txt").to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let row0 = v["cam_from_lidar"][0]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect::<Vec<_>>();
    let cam2 = text.split("camera 2").nth(1).expect("camera 2 listed");
    let printed: Vec<f64> = cam2
        .lines()
        .nth(2)
        .unwrap()
        .trim()
        .trim_matches(|c| c == '[' || c == ']')
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    for (a, b) in row0.iter().zip(&printed) {
        assert!((a - b).abs() < 1e-4, "{row0:?} against {printed:?}");
    }
    // A second run into the same folder is refused; nothing it would write is touched.
    let before = std::fs::read(out.join("calibration.json")).unwrap();
    let (code, _, err) = vp2p(&[
        "calibrate",
        "--root",
        root.to_str().unwrap(),
        "--initial",
        guess.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("not empty"), "{err}");
    assert_eq!(std::fs::read(out.join("calibration.json")).unwrap(), before);
}

#[test]
fn the_bench_runs_seeded_guesses_and_summarises_them() {
    let d = tmp_dir("bench");
    let root = synth(&d, 4);
    let out = d.join("bench");
    let (code, text, err) = vp2p(&[
        "calibrate",
        "--bench",
        "--root",
        root.to_str().unwrap(),
        "--levels",
        "1.5:0.05",
        "--seeds",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("1.5 deg, 0.05 m"), "{text}");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    let s = json(&out.join("summary.json"));
    let g = &s["groups"][0];
    assert_eq!(g["runs"], 2);
    assert!(g["median_rre_deg"].as_f64().unwrap() < 1.0, "{s}");
    let (code, _, err) = vp2p(&[
        "calibrate",
        "--bench",
        "--root",
        root.to_str().unwrap(),
        "--cameras",
        "2,2",
        "--out",
        d.join("twice").to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("given twice"), "{err}");
}

#[test]
fn the_bench_resumes_where_it_stopped_and_shards_split_its_runs() {
    let d = tmp_dir("bench-resume");
    let root = synth(&d, 3);
    let out = d.join("bench");
    let run = |extra: &[&str], out: &std::path::Path| {
        let mut a = vec![
            "calibrate",
            "--bench",
            "--root",
            root.to_str().unwrap(),
            "--levels",
            "1.5:0.05",
            "--seeds",
            "3",
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        vp2p(&a)
    };
    let (code, _, err) = run(&[], &out);
    assert_eq!(code, 0, "{err}");
    assert!(out.join("errors.png").is_file());
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 4, "{csv}");
    // An interrupted run: its last row lost, the one before it cut short.
    let cut = format!("{}\n{}\n{}", rows[0], rows[1], &rows[2][..rows[2].len() / 2]);
    std::fs::write(out.join("results.csv"), cut).unwrap();
    let (code, _, err) = run(&[], &out);
    assert_eq!(code, 2, "a fresh run refuses the folder: {err}");
    let (code, _, err) = run(&["--resume", "--first-seed", "1"], &out);
    assert_eq!(code, 2, "other settings are refused: {err}");
    assert!(err.contains("other settings"), "{err}");
    let (code, _, err) = run(&["--resume"], &out);
    assert_eq!(code, 0, "{err}");
    let again = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let mut a: Vec<&str> = again.lines().collect();
    let mut b = rows.clone();
    a.sort();
    b.sort();
    // The same runs, each once; the seeded results repeat to the digit (times aside).
    let strip = |v: Vec<&str>| -> Vec<String> {
        v.iter().map(|l| l.rsplit_once(',').map_or(l.to_string(), |(h, _)| h.to_string())).collect()
    };
    assert_eq!(strip(a), strip(b));
    assert_eq!(json(&out.join("summary.json"))["groups"][0]["runs"], 3);
    // Two shards hold the three runs between them.
    let mut seeds = Vec::new();
    for k in ["1/2", "2/2"] {
        let o = d.join(format!("shard{}", &k[..1]));
        let (code, _, err) = run(&["--shard", k], &o);
        assert_eq!(code, 0, "{err}");
        let csv = std::fs::read_to_string(o.join("results.csv")).unwrap();
        seeds.extend(csv.lines().skip(1).map(|l| l.split(',').nth(3).unwrap().to_string()));
    }
    seeds.sort();
    assert_eq!(seeds, ["0", "1", "2"]);
}

/// The start's rotation error, from `calibration.json`'s `initial` and `layout_calibration`.
fn vp2p_core_free_angle(v: &serde_json::Value) -> f64 {
    let m = |k: &str| -> Vec<Vec<f64>> {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
            .collect()
    };
    let (a, b) = (m("initial"), m("layout_calibration"));
    // trace(A_r^T B_r) = 1 + 2 cos(angle).
    let tr: f64 = (0..3).map(|i| (0..3).map(|k| a[k][i] * b[k][i]).sum::<f64>()).sum();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Exit code 2, one stderr line containing `what`, and no output folder left behind.
fn assert_bad(args: &[&str], out: &Path, what: &str) {
    let (code, _, err) = vp2p(args);
    assert_eq!(code, 2, "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line expected, got: {err}");
    assert!(err.contains(what), "expected '{what}' in: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.join("calibration.json").exists(), "nothing half-written");
}

#[test]
fn bad_inputs_get_one_line_and_exit_2() {
    let d = tmp_dir("bad");
    let root = synth(&d, 2);
    let r = root.to_str().unwrap();
    let out = d.join("out");
    let o = out.to_str().unwrap();
    // A guess that is not a rotation.
    let scaled = d.join("scaled.json");
    std::fs::write(
        &scaled,
        r#"{"rotation": [[0, -2, 0], [0, 0, -1], [1, 0, 0]], "translation": [0, 0, 0]}"#,
    )
    .unwrap();
    assert_bad(
        &["calibrate", "--root", r, "--initial", scaled.to_str().unwrap(), "--out", o],
        &out,
        "not a rotation",
    );
    let mirror = d.join("mirror.json");
    std::fs::write(
        &mirror,
        r#"{"rotation": [[0, 1, 0], [0, 0, -1], [1, 0, 0]], "translation": [0, 0, 0]}"#,
    )
    .unwrap();
    assert_bad(
        &["calibrate", "--root", r, "--initial", mirror.to_str().unwrap(), "--out", o],
        &out,
        "not a rotation",
    );
    // A guess that puts the camera a kilometre behind the scans: no overlap.
    let away = d.join("away.json");
    std::fs::write(
        &away,
        r#"{"rotation": [[0, -1, 0], [0, 0, -1], [1, 0, 0]], "translation": [0, 0, -1000]}"#,
    )
    .unwrap();
    assert_bad(
        &["calibrate", "--root", r, "--initial", away.to_str().unwrap(), "--out", o],
        &out,
        "do not overlap",
    );
    // An empty frame list.
    let good = d.join("good.json");
    std::fs::write(
        &good,
        r#"{"rotation": [[0, -1, 0], [0, 0, -1], [1, 0, 0]], "translation": [0, -0.08, -0.27]}"#,
    )
    .unwrap();
    assert_bad(
        &[
            "calibrate",
            "--root",
            r,
            "--initial",
            good.to_str().unwrap(),
            "--frames",
            "50..60",
            "--out",
            o,
        ],
        &out,
        "no frames",
    );
    // Out of range priors, a folder that is no drive.
    assert_bad(&["calibrate", "--root", r, "--prior-deg", "0", "--out", o], &out, "prior-deg");
    assert_bad(
        &[
            "calibrate",
            "--root",
            d.join("nothing").to_str().unwrap(),
            "--initial",
            good.to_str().unwrap(),
            "--out",
            o,
        ],
        &out,
        "not a folder",
    );
}

#[test]
fn clouds_without_reflectance_still_calibrate() {
    // The score uses depth edges only: a scan whose reflectance is all zero is no problem.
    let d = tmp_dir("zero-reflectance");
    let root = synth(&d, 2);
    let velo = root.join("sequences/00/velodyne");
    for e in std::fs::read_dir(&velo).unwrap() {
        let p = e.unwrap().path();
        let mut b = std::fs::read(&p).unwrap();
        for rec in b.chunks_mut(16) {
            rec[12..16].copy_from_slice(&0f32.to_le_bytes());
        }
        std::fs::write(&p, b).unwrap();
    }
    let guess = perturbed_guess(&d);
    let out = d.join("out");
    let (code, _, err) = vp2p(&[
        "calibrate",
        "--root",
        root.to_str().unwrap(),
        "--initial",
        guess.to_str().unwrap(),
        "--bootstrap",
        "0",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.join("calibration.json").is_file());
}

#[test]
fn register_initial_aligns_one_frame_from_a_guess_and_says_so() {
    let d = tmp_dir("register-initial");
    let root = synth(&d, 1);
    let guess = perturbed_guess(&d);
    let seq = root.join("sequences/00");
    let json_out = d.join("fine.json");
    let (code, text, err) = vp2p(&[
        "register",
        "--image",
        seq.join("image_2/000000.png").to_str().unwrap(),
        "--cloud",
        seq.join("velodyne/000000.bin").to_str().unwrap(),
        "--calib",
        seq.join("calib.txt").to_str().unwrap(),
        "--initial",
        guess.to_str().unwrap(),
        "--prior-deg",
        "4",
        "--prior-m",
        "0.3",
        "--json",
        json_out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("from the guess"), "{text}");
    let v = json(&json_out);
    assert_eq!(v["start"]["kind"], "given");
    let (e0, e) = (
        v["start_error"]["rre_geodesic_deg"].as_f64().unwrap(),
        v["error"]["rre_geodesic_deg"].as_f64().unwrap(),
    );
    assert!(e < 0.7 * e0, "{e} deg from {e0}: {v}");
}

#[test]
fn accumulation_merges_neighbouring_scans_and_says_how_many() {
    let d = tmp_dir("accumulate");
    let root = synth(&d, 4);
    let guess = perturbed_guess(&d);
    let out = d.join("out");
    let (code, text, err) = vp2p(&[
        "calibrate",
        "--root",
        root.to_str().unwrap(),
        "--initial",
        guess.to_str().unwrap(),
        "--prior-deg",
        "4",
        "--prior-m",
        "0.3",
        "--accumulate",
        "1",
        "--bootstrap",
        "0",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("accumulation: 1 neighbours each side"), "{text}");
    let v = json(&out.join("calibration.json"));
    let a = &v["accumulation"];
    assert_eq!(a["source"], "scan-to-scan ICP", "{a}");
    assert_eq!(a["neighbours"], 1);
    assert_eq!(a["pairs"], 3);
    let frames = a["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 4);
    // Each scan merges with its registered neighbours: the end frames have one, the others two.
    let failed = a["failures"].as_array().unwrap().len();
    let scans: Vec<u64> = frames.iter().map(|f| f["scans"].as_u64().unwrap()).collect();
    if failed == 0 {
        assert_eq!(scans, vec![2, 3, 3, 2], "{a}");
    }
    assert!(scans.iter().all(|s| (1..=3).contains(s)), "{a}");
    assert!(v["time_s"]["accumulate"].as_f64().unwrap() >= 0.0, "{v}");
    assert!(v["error_against_layout"]["rte_m"].as_f64().unwrap() < 0.15, "{v}");
}
