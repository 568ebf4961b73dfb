//! Hostile inputs, second round (issue 27): degenerate scans, paths that are not UTF-8, write
//! errors on stdout, records that would corrupt summaries, writes outside the chosen output,
//! ONNX Runtime's files in HOME. Each test is named after what broke. Cases that register need
//! ONNX Runtime and the default model (they skip without them, as `register.rs` does).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

#[path = "../../../tests/common/runtime.rs"]
#[allow(dead_code)] // its test_model: this suite tests the model built into the binary
mod runtime_check;
use runtime_check::have_runtime;

fn vp2p_in(home: Option<&Path>, args: &[&std::ffi::OsStr]) -> (i32, String, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vp2p"));
    cmd.args(args);
    if let Some(h) = home {
        cmd.env("HOME", h).env_remove("XDG_CACHE_HOME").env_remove("ORT_DISABLE_TELEMETRY");
    }
    let out = cmd.output().expect("run vp2p");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn vp2p(args: &[&str]) -> (i32, String, String) {
    let args: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
    vp2p_in(None, &args)
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-hostile-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Whether the binary was built with the default model.
fn have_default_model() -> bool {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/vp2p-small.onnx");
    if !p.is_file() {
        eprintln!("skipped: no default model at {}", p.display());
    }
    p.is_file()
}

/// One synthetic frame (`vp2p synth`) under `d`: its image, scan and calibration.
fn synthetic_frame(d: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let (code, _, err) =
        vp2p(&["synth", "--out", s(&d.join("ds")), "--frames", "1", "--threads", "2"]);
    assert_eq!(code, 0, "{err}");
    let seq = d.join("ds/sequences/00");
    (seq.join("image_2/000000.png"), seq.join("velodyne/000000.bin"), seq.join("calib.txt"))
}

/// Exit code 2 and one stderr line containing every one of `what`, no panic.
fn assert_refused(result: (i32, String, String), what: &[&str]) {
    let (code, out, err) = result;
    assert_eq!(code, 2, "{out}{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line expected, got: {err}");
    for w in what {
        assert!(err.contains(w), "expected '{w}' in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

fn scan_bytes(points: impl Iterator<Item = [f32; 3]>) -> Vec<u8> {
    points.flat_map(|p| [p[0], p[1], p[2], 0.5]).flat_map(f32::to_le_bytes).collect()
}

#[test]
fn register_on_collinear_scans_finishes_quickly_not_hangs() {
    if !have_runtime() || !have_default_model() {
        return;
    }
    let d = tmp_dir("collinear");
    let (img, _, calib) = synthetic_frame(&d);
    let n = 114_000;
    for (name, lo, hi) in [("far.bin", 2.0f32, 9990.0f32), ("near.bin", 2.0, 50.0)] {
        let path = d.join(name);
        std::fs::write(
            &path,
            scan_bytes((0..n).map(|i| [lo + (hi - lo) * i as f32 / (n - 1) as f32, 0.0, 0.0])),
        )
        .unwrap();
        let start = std::time::Instant::now();
        let mut child = Command::new(env!("CARGO_BIN_EXE_vp2p"))
            .args([
                "register",
                "--image",
                s(&img),
                "--cloud",
                s(&path),
                "--calib",
                s(&calib),
                "--threads",
                "2",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Seconds on any machine (it hung for over 580 s); 60 s leaves room for a loaded one.
        let status = loop {
            if let Some(st) = child.try_wait().unwrap() {
                break st;
            }
            if start.elapsed().as_secs() > 60 {
                child.kill().ok();
                panic!("{name}: register still running after 60 s");
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        };
        assert!(matches!(status.code(), Some(0) | Some(3)), "{name}: {status:?}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[cfg(unix)]
#[test]
fn non_utf8_paths_in_json_and_messages_never_panic() {
    use std::ffi::OsStr;
    use std::os::unix::ffi::OsStrExt;
    let d = tmp_dir("non-utf8");
    let (img, cloud, calib) = synthetic_frame(&d);
    let bad_img = d.join(OsStr::from_bytes(b"bad\xff.png"));
    std::fs::copy(&img, &bad_img).unwrap();
    // inspect --json of an image, of a dataset folder whose name is not UTF-8.
    let (code, out, err) =
        vp2p_in(None, &[OsStr::new("inspect"), OsStr::new("--json"), bad_img.as_os_str()]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["path"].as_str().unwrap().ends_with("bad\\xFF.png"), "{v}");
    let bad_ds = d.join(OsStr::from_bytes(b"ds\xfe"));
    std::fs::rename(d.join("ds"), &bad_ds).unwrap();
    let (code, out, err) =
        vp2p_in(None, &[OsStr::new("inspect"), OsStr::new("--json"), bad_ds.as_os_str()]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(
        v["path"].as_str().unwrap().ends_with("ds\\xFE")
            && v["first_frame"]["cloud"].as_str().unwrap().contains("ds\\xFE"),
        "{v}"
    );
    std::fs::rename(&bad_ds, d.join("ds")).unwrap();
    // A message naming such a path, and one naming a path with a line break: one line each.
    let missing = d.join(OsStr::from_bytes(b"gone\xff\n.bin"));
    let (code, _, err) = vp2p_in(None, &[OsStr::new("inspect"), missing.as_os_str()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("gone\\xFF\\n.bin") && err.trim_end().lines().count() == 1, "{err:?}");
    if !have_runtime() || !have_default_model() {
        return;
    }
    // register --json with an image and an output whose names are not UTF-8 (exit 101 after the
    // whole run, before).
    let json = d.join(OsStr::from_bytes(b"out\xff.json"));
    let args = [
        OsStr::new("register"),
        OsStr::new("--image"),
        bad_img.as_os_str(),
        OsStr::new("--cloud"),
        cloud.as_os_str(),
        OsStr::new("--calib"),
        calib.as_os_str(),
        OsStr::new("--json"),
        json.as_os_str(),
        OsStr::new("--threads"),
        OsStr::new("2"),
    ];
    let (code, _, err) = vp2p_in(None, &args);
    assert!(code == 0 || code == 3, "{err}");
    if code == 0 {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert!(v["image"].as_str().unwrap().ends_with("bad\\xFF.png"), "{}", v["image"]);
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn write_errors_on_stdout_fail_the_command() {
    let full = Path::new("/dev/full");
    if !full.exists() {
        eprintln!("skipped: no /dev/full");
        return;
    }
    let d = tmp_dir("dev-full");
    let img = d.join("image.png");
    image::RgbImage::new(8, 4).save(&img).unwrap();
    let to_full = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_vp2p"))
            .args(args)
            .stdout(std::fs::File::create(full).unwrap())
            .output()
            .unwrap();
        (
            out.status.code().unwrap_or(-1),
            String::new(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    assert_refused(to_full(&["inspect", s(&img)]), &["standard output: cannot write"]);
    if have_runtime() && have_default_model() {
        let (img, cloud, calib) = synthetic_frame(&d);
        let (code, _, err) = to_full(&[
            "register",
            "--image",
            s(&img),
            "--cloud",
            s(&cloud),
            "--calib",
            s(&calib),
            "--threads",
            "2",
        ]);
        // The pose was lost: not a success. (Exit 3, no pose, prints its times there too.)
        assert!(code == 2 || code == 3, "{err}");
        if code == 2 {
            assert!(err.contains("standard output: cannot write"), "{err}");
        }
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_temporary_home_stays_empty_after_register_model_info_demo_and_bench() {
    if !have_runtime() || !have_default_model() {
        return;
    }
    let d = tmp_dir("home");
    let home = d.join("home");
    std::fs::create_dir_all(&home).unwrap();
    let (img, cloud, calib) = synthetic_frame(&d);
    let os = |v: &[&Path]| v.iter().map(|p| p.as_os_str().to_os_string()).collect::<Vec<_>>();
    let run = |args: Vec<std::ffi::OsString>| {
        let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        let (code, _, err) = vp2p_in(Some(&home), &refs);
        assert!(code == 0 || code == 3, "{err}");
        let left: Vec<PathBuf> = walk(&home);
        assert!(left.is_empty(), "HOME written: {left:?}");
    };
    run(os(&[Path::new("model"), Path::new("info")]));
    run(os(&[
        Path::new("register"),
        Path::new("--image"),
        &img,
        Path::new("--cloud"),
        &cloud,
        Path::new("--calib"),
        &calib,
        Path::new("--threads"),
        Path::new("2"),
    ]));
    run(os(&[
        Path::new("demo"),
        Path::new("--out"),
        &d.join("demo"),
        Path::new("--threads"),
        Path::new("2"),
    ]));
    let bench = d.join("bench");
    let bench_args = [
        "bench",
        "--dataset",
        "synthetic",
        "--synthetic-sequences",
        "1",
        "--synthetic-frames",
        "1",
        "--models",
        "default",
        "--no-plots",
        "--out",
    ];
    run(bench_args.iter().map(std::ffi::OsString::from).chain([bench.into_os_string()]).collect());
    std::fs::remove_dir_all(&d).ok();
}

/// Every path under `dir`.
fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        }
        out.push(p);
    }
    out
}

/// A finished one-pair oracle run in `out`.
fn oracle_run(out: &Path, extra: &[&str]) -> (i32, String, String) {
    let mut args = vec![
        "bench",
        "--dataset",
        "synthetic",
        "--synthetic-sequences",
        "1",
        "--synthetic-frames",
        "2",
        "--models",
        "oracle",
        "--out",
        s(out),
        "--no-plots",
    ];
    args.extend(extra);
    vp2p(&args)
}

#[test]
fn bench_resume_refuses_records_without_run_json_nan_and_twice_listed_pairs() {
    let d = tmp_dir("resume-records");
    let out = d.join("run");
    let (code, _, err) = oracle_run(&out, &[]);
    assert_eq!(code, 0, "{err}");
    let csv = std::fs::read_to_string(out.join("pairs.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    let fields: Vec<&str> = lines[1].split(',').collect();
    // A pair listed twice with other values (the last won).
    let mut changed = fields.clone();
    changed[12] = "99"; // plan_ms
    std::fs::write(out.join("pairs.csv"), format!("{csv}{}\n", changed.join(","))).unwrap();
    assert_refused(oracle_run(&out, &["--resume"]), &["pairs.csv", "line 4", "recorded twice"]);
    // A value that is NaN, infinite or negative.
    for bad in ["NaN", "inf", "-1"] {
        let mut f = fields.clone();
        f[5] = bad; // rte_m
        f[12] = "1"; // plan_ms
        std::fs::write(
            out.join("pairs.csv"),
            format!("{}\n{}\n{}\n", lines[0], f.join(","), lines[2]),
        )
        .unwrap();
        assert_refused(oracle_run(&out, &["--resume"]), &["pairs.csv", "line 2", "rte_m"]);
    }
    // Rows without the run.json that says which run they are of.
    std::fs::write(out.join("pairs.csv"), &csv).unwrap();
    std::fs::remove_file(out.join("run.json")).unwrap();
    assert_refused(oracle_run(&out, &["--resume", "--seed", "7"]), &["run.json", "missing"]);
    std::fs::remove_dir_all(&d).ok();
}

#[cfg(unix)]
#[test]
fn bench_resume_never_appends_through_a_symlinked_pairs_csv() {
    let d = tmp_dir("resume-link");
    let (a, b) = (d.join("a"), d.join("b"));
    assert_eq!(oracle_run(&a, &[]).0, 0);
    assert_eq!(oracle_run(&b, &["--seed", "3"]).0, 0);
    let other = std::fs::read(a.join("pairs.csv")).unwrap();
    std::fs::remove_file(b.join("pairs.csv")).unwrap();
    std::os::unix::fs::symlink(a.join("pairs.csv"), b.join("pairs.csv")).unwrap();
    assert_refused(oracle_run(&b, &["--resume"]), &["pairs.csv", "symbolic link"]);
    assert_eq!(
        std::fs::read(a.join("pairs.csv")).unwrap(),
        other,
        "the other run's file is untouched"
    );
    // A fresh run (--force) replaces the link, never writes through it; a dangling one too.
    assert_eq!(oracle_run(&b, &["--force"]).0, 0);
    assert_eq!(std::fs::read(a.join("pairs.csv")).unwrap(), other);
    assert!(!b.join("pairs.csv").symlink_metadata().unwrap().file_type().is_symlink());
    std::fs::remove_dir_all(&d).ok();
}

#[cfg(unix)]
#[test]
fn synth_never_writes_through_links_and_takes_bench_lock_and_clobber_rules() {
    let d = tmp_dir("synth");
    let out = d.join("ds");
    let synth_frames = |frames: &str, extra: &[&str]| {
        let mut args = vec!["synth", "--out", s(&out), "--frames", frames, "--threads", "2"];
        args.extend(extra);
        vp2p(&args)
    };
    let synth = |extra: &[&str]| synth_frames("2", extra);
    // A pre-created link where a scan goes: replaced, its target untouched.
    let victim = d.join("victim.txt");
    std::fs::write(&victim, b"keep").unwrap();
    std::fs::create_dir_all(out.join("sequences/00/velodyne")).unwrap();
    std::os::unix::fs::symlink(&victim, out.join("sequences/00/velodyne/000000.bin")).unwrap();
    // The sequence is there already (a link in it): refused, then replaced with --force.
    assert_refused(synth(&[]), &["holds sequence 00 already", "--force"]);
    let (code, _, err) = synth(&["--force"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(std::fs::read(&victim).unwrap(), b"keep");
    assert!(!out
        .join("sequences/00/velodyne/000000.bin")
        .symlink_metadata()
        .unwrap()
        .file_type()
        .is_symlink());
    // A second run with fewer frames would mix two datasets: refused.
    assert_refused(synth_frames("1", &[]), &["holds sequence 00 already"]);
    // Another sequence beside it is fine; `sequences/` as a link is refused.
    assert_eq!(synth(&["--sequence", "01"]).0, 0);
    let elsewhere = d.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let linked = d.join("linked");
    std::fs::create_dir_all(&linked).unwrap();
    std::os::unix::fs::symlink(&elsewhere, linked.join("sequences")).unwrap();
    assert_refused(
        vp2p(&["synth", "--out", s(&linked), "--frames", "1"]),
        &["sequences", "symbolic link"],
    );
    assert!(std::fs::read_dir(&elsewhere).unwrap().next().is_none());
    // Locked while another run holds the folder; a sequence name may not climb out.
    std::fs::write(
        out.join("bench.lock"),
        format!("vp2p bench lock\npid {}\nhost x\nstarted 0\n", std::process::id()),
    )
    .unwrap();
    assert_refused(synth(&["--sequence", "02"]), &["bench.lock"]);
    std::fs::remove_file(out.join("bench.lock")).unwrap();
    assert_refused(synth(&["--sequence", "../02", "--force"]), &["--sequence"]);
    std::fs::remove_dir_all(&d).ok();
}

#[cfg(unix)]
#[test]
fn a_symlink_loop_as_output_folder_is_named_not_file_exists() {
    let d = tmp_dir("loop");
    let looped = d.join("loop");
    std::os::unix::fs::symlink(&looped, &looped).unwrap();
    assert_refused(oracle_run(&looped, &[]), &["symbolic link loop"]);
    assert_refused(vp2p(&["synth", "--out", s(&looped), "--frames", "1"]), &["symbolic link loop"]);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn options_are_checked_before_any_work_and_nothing_is_written() {
    let d = tmp_dir("options");
    let img = d.join("image.png");
    image::RgbImage::from_pixel(1242, 375, image::Rgb([90, 90, 90])).save(&img).unwrap();
    let calib = d.join("calib.txt");
    std::fs::write(
        &calib,
        "fx: 721.5\nfy: 721.5\ncx: 609.6\ncy: 172.9\nwidth: 1242\nheight: 375\n",
    )
    .unwrap();
    let cloud = d.join("cloud.bin");
    std::fs::write(
        &cloud,
        scan_bytes((0..2000).map(|i| [10.0 + (i % 40) as f32, (i / 40) as f32 * 0.2 - 5.0, -1.7])),
    )
    .unwrap();
    let json = d.join("out.json");
    let reg = |extra: &[&str]| {
        let mut args =
            vec!["register", "--image", s(&img), "--cloud", s(&cloud), "--calib", s(&calib)];
        args.extend(extra);
        vp2p(&args)
    };
    // --overlay with a bad extension: refused before inference, the JSON not written.
    assert_refused(
        reg(&["--json", s(&json), "--overlay", s(&d.join("o.gif"))]),
        &["--overlay", "o.gif", ".png"],
    );
    assert_refused(reg(&["--overlay", s(&d.join("o"))]), &["--overlay"]);
    assert!(!json.exists());
    // Bounds of RANSAC, the same as a model's metadata.
    assert_refused(reg(&["--ransac-iterations", "18000000000000000000"]), &["--ransac-iterations"]);
    assert_refused(reg(&["--ransac-iterations", "0"]), &["--ransac-iterations"]);
    assert_refused(reg(&["--ransac-threshold-px", "1e30"]), &["--ransac-threshold-px", "pixels"]);
    assert_refused(reg(&["--max-pixels", "0"]), &["--max-pixels"]);
    assert_refused(reg(&["--ground-plane", "0,1,0,-1.65"]), &["--ground-plane", "height D"]);
    // A calibration of another camera: cx = 1e5 for a 1242-pixel image.
    let far = d.join("far.txt");
    std::fs::write(&far, "fx: 721.5\nfy: 721.5\ncx: 100000\ncy: 172.9\nwidth: 1242\nheight: 375\n")
        .unwrap();
    assert_refused(
        vp2p(&["register", "--image", s(&img), "--cloud", s(&cloud), "--calib", s(&far)]),
        &["far.txt", "principal point"],
    );
    // A camera named twice counted its pairs twice.
    let out = d.join("bench");
    assert_refused(oracle_run(&out, &["--cameras", "2,2"]), &["--cameras", "named twice"]);
    assert!(!out.join("pairs.csv").exists());
    // A BOM, as some editors write it, is no reason to refuse a calibration.
    let bom = d.join("bom.txt");
    std::fs::write(&bom, format!("\u{feff}{}", std::fs::read_to_string(&calib).unwrap())).unwrap();
    let (code, _, err) = vp2p(&["inspect", s(&bom)]);
    assert_eq!(code, 0, "{err}");
    if have_runtime() && have_default_model() {
        // `--json -` is standard output, not a file named `-`.
        let (code, out, err) = reg(&["--json", "-", "--threads", "2"]);
        assert!(code == 0 || code == 3, "{err}");
        if code == 0 {
            let v: serde_json::Value = serde_json::from_str(&out).unwrap();
            assert!(v["cam_from_lidar"].is_array(), "{out}");
        }
        assert!(!Path::new("-").exists() && !d.join("-").exists());
        // A legal 255-byte output name works (its temporary name once exceeded NAME_MAX).
        let long = d.join("j".repeat(250) + ".json");
        let (code, _, err) = reg(&["--json", s(&long), "--threads", "2"]);
        assert!(code == 3 || (code == 0 && long.is_file()), "{err}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_write_past_the_file_size_limit_is_an_error_not_a_silent_death() {
    // `ulimit -f 1`: at most 1 KiB a file; the JSON of a synthetic dataset is longer.
    let d = tmp_dir("file-size-limit");
    let root = d.join("drive");
    let (code, _, err) = vp2p(&["synth", "--out", root.to_str().unwrap(), "--frames", "1"]);
    assert_eq!(code, 0, "{err}");
    let out = d.join("inspect.json");
    let script = format!(
        "ulimit -f 1; exec '{}' inspect --json '{}' > '{}'",
        env!("CARGO_BIN_EXE_vp2p"),
        root.display(),
        out.display()
    );
    let run = Command::new("sh").arg("-c").arg(&script).output().expect("run sh");
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "killed by a signal, or no error: {err}");
    assert!(err.contains("File too large"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}
