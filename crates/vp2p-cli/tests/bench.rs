//! `vp2p bench` end to end: synthetic frames, a generated KITTI odometry folder, resume,
//! failing pairs, bad roots; the shipped model and the shared KITTI raw frames when present.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn vp2p(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vp2p")).args(args).output().expect("run vp2p");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-bench-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn summary(out: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// The summary without what depends on the machine (times, threads).
fn without_timings(mut v: Value) -> Value {
    fn strip(v: &mut Value) {
        if let Value::Object(m) = v {
            m.remove("time_ms");
            m.remove("threads");
            m.remove("latency");
            m.values_mut().for_each(strip);
        } else if let Value::Array(a) = v {
            a.iter_mut().for_each(strip);
        }
    }
    strip(&mut v);
    v
}

/// A KITTI odometry folder: sequence `00` with `frames` frames of a street (ground plane and two
/// walls, moved a little per frame) seen by a KITTI-like camera 2 (black images).
fn write_odometry(root: &Path, frames: usize) {
    let seq = root.join("sequences/00");
    std::fs::create_dir_all(seq.join("velodyne")).unwrap();
    std::fs::create_dir_all(seq.join("image_2")).unwrap();
    let fx = 721.5377;
    let p = |tx: f64| format!("{fx} 0 609.5593 {} 0 {fx} 172.854 0 0 0 1 0", fx * tx);
    let tr = "0 -1 0 0 0 0 -1 -0.08 1 0 0 -0.27";
    std::fs::write(
        seq.join("calib.txt"),
        format!("P0: {}\nP1: {}\nP2: {}\nP3: {}\nTr: {tr}\n", p(0.0), p(-0.54), p(0.06), p(-0.48)),
    )
    .unwrap();
    for f in 0..frames {
        let mut bytes = Vec::new();
        for i in 0..100 {
            for j in 0..50 {
                let (x, y) = (i as f32 * 0.4 - 4.0 + f as f32 * 0.3, j as f32 * 0.4 - 10.0);
                for p in
                    [[x, y, -1.7], [x, 6.0, j as f32 * 0.1 - 1.7], [x, -6.0, j as f32 * 0.1 - 1.7]]
                {
                    bytes.extend(p.iter().chain(&[0.5f32]).flat_map(|v| v.to_le_bytes()));
                }
            }
        }
        std::fs::write(seq.join(format!("velodyne/{f:06}.bin")), bytes).unwrap();
        image::RgbImage::new(1242, 375).save(seq.join(format!("image_2/{f:06}.png"))).unwrap();
    }
}

#[test]
fn synthetic_bench_writes_the_table_summary_csv_and_plots() {
    let out = tmp_dir("synthetic");
    let (code, stdout, err) = vp2p(&[
        "bench",
        "--dataset",
        "synthetic",
        "--synthetic-sequences",
        "1",
        "--synthetic-frames",
        "1",
        "--models",
        "oracle",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("| oracle | 1 | 0 |"), "{stdout}");
    let v = summary(&out);
    assert_eq!(
        (v["dataset"].as_str(), v["pairs"].as_u64(), v["failed"].as_u64()),
        (Some("synthetic"), Some(1), Some(0))
    );
    for m in ["rte_m", "rre_deg", "rre_geodesic_deg"] {
        for k in ["mean", "std", "median", "acc"] {
            assert!(v[m][k].is_number(), "{m}.{k} in {v}");
        }
    }
    assert_eq!(v["acc"].as_f64(), Some(1.0), "ground-truth matches register: {v}");
    for k in ["preprocess", "plan", "network", "match", "pnp", "refine", "total"] {
        assert!(v["time_ms"][k].is_number(), "time_ms.{k}");
    }
    assert!(
        v["time_ms"]["total"].as_f64().unwrap() >= v["time_ms"]["preprocess"].as_f64().unwrap()
    );
    assert_eq!(v["models"][0]["model"], "oracle");
    assert!(v["source"].as_str().unwrap().contains("b00"), "held-out synthetic streets: {v}");
    let csv = std::fs::read_to_string(out.join("pairs.csv")).unwrap();
    assert_eq!(csv.lines().count(), 2, "{csv}");
    assert!(csv.lines().nth(1).unwrap().starts_with("oracle,b00,000000,2,posed,"));
    assert!(std::fs::read_to_string(out.join("summary.md"))
        .unwrap()
        .contains("| model | pairs | failed | RTE (m)"));
    for png in ["errors_cdf.png", "errors_hist_oracle.png"] {
        let img = image::open(out.join(png)).unwrap().to_rgb8();
        assert!(
            img.width() >= 1000 && img.height() >= 400,
            "two panels in {png}: {:?}",
            img.dimensions()
        );
        let ink = img.pixels().filter(|p| p.0.iter().any(|&v| v < 128)).count();
        assert!(ink > 2000, "{png} has text, axes and data: {ink} dark pixels");
        assert!(
            img.pixels().any(|p| p.0[2] as i32 > p.0[0] as i32 + 80),
            "{png} shows the model in its colour"
        );
    }
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn resume_gives_the_same_summary_as_an_uninterrupted_run() {
    let root = tmp_dir("resume-data");
    write_odometry(&root, 4);
    // One frame's image is missing: its pair is recorded with the error and the run goes on.
    std::fs::remove_file(root.join("sequences/00/image_2/000002.png")).unwrap();
    let common = [
        "bench",
        "--dataset",
        "kitti-odometry",
        "--root",
        s(&root),
        "--cameras",
        "2",
        "--models",
        "oracle,oracle",
        "--seed",
        "5",
        "--no-plots",
    ];
    let full = tmp_dir("resume-full");
    let (code, _, err) = vp2p(&[&common[..], &["--out", s(&full)]].concat());
    assert_eq!(code, 0, "{err}");
    let want = summary(&full);
    assert_eq!(
        (want["pairs"].as_u64(), want["failed"].as_u64(), want["errors"].as_u64()),
        (Some(4), Some(1), Some(1)),
        "{want}"
    );
    assert_eq!(want["models"][1]["model"], "oracle#2");
    let csv = std::fs::read_to_string(full.join("pairs.csv")).unwrap();
    assert!(
        csv.lines().any(|l| l.contains(",000002,2,error,") && l.contains("000002.png")),
        "{csv}"
    );

    // One pair at a time (`--latency`): the same results.
    let one = tmp_dir("resume-latency");
    let (code, _, err) = vp2p(&[&common[..], &["--out", s(&one), "--latency"]].concat());
    assert_eq!(code, 0, "{err}");
    assert_eq!(summary(&one)["latency"], true);
    assert_eq!(without_timings(summary(&one)), without_timings(want.clone()));
    std::fs::remove_dir_all(&one).ok();

    // Interrupted after two pairs (a limit), with a torn last line as a kill would leave.
    let part = tmp_dir("resume-part");
    let (code, _, err) = vp2p(&[&common[..], &["--out", s(&part), "--limit", "2"]].concat());
    assert_eq!(code, 0, "{err}");
    assert_eq!(summary(&part)["pairs"].as_u64(), Some(2));
    let mut f = std::fs::OpenOptions::new().append(true).open(part.join("pairs.csv")).unwrap();
    std::io::Write::write_all(&mut f, b"oracle,00,000003,2,pos").unwrap();
    drop(f);
    let (code, stdout, err) = vp2p(&[&common[..], &["--out", s(&part), "--resume"]].concat());
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("4 records there, 2 of 4 pairs to run"), "{stdout}");
    assert_eq!(without_timings(summary(&part)), without_timings(want));
    let lines = std::fs::read_to_string(part.join("pairs.csv")).unwrap().lines().count();
    assert_eq!(lines, 1 + 8, "a header and 4 pairs x 2 models");

    // Resuming once more runs nothing; resuming with another seed is refused.
    let (code, stdout, _) = vp2p(&[&common[..], &["--out", s(&part), "--resume"]].concat());
    assert_eq!(code, 0);
    assert!(stdout.contains("0 of 4 pairs to run"), "{stdout}");
    let mut other = common.to_vec();
    other[10] = "6";
    let (code, _, err) = vp2p(&[&other[..], &["--out", s(&part), "--resume"]].concat());
    assert_eq!(code, 2);
    assert!(err.contains("run.json") && err.contains("seed 5, not 6"), "{err}");
    // ...and so is resuming with another PnP solver (the summary names the one used).
    assert_eq!(summary(&part)["solver"], "upright");
    let (code, _, err) =
        vp2p(&[&common[..], &["--out", s(&part), "--resume", "--solver", "p3p"]].concat());
    assert_eq!(code, 2);
    assert!(err.contains("run.json") && err.contains("PnP solver upright, not p3p"), "{err}");
    for d in [root, full, part] {
        std::fs::remove_dir_all(d).ok();
    }
}

#[test]
fn bad_roots_and_arguments_exit_2_with_one_line() {
    let d = tmp_dir("bad");
    let missing = d.join("no-such-folder");
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let odometry = d.join("odo");
    write_odometry(&odometry, 1);
    let cases: Vec<(Vec<&str>, String)> = vec![
        (vec!["--dataset", "kitti-raw", "--root", s(&missing)], missing.display().to_string()),
        (vec!["--dataset", "kitti-object", "--root", s(&empty)], empty.display().to_string()),
        (
            vec!["--dataset", "kitti-raw", "--root", s(&odometry)],
            format!("{}: a KITTI odometry folder, not KITTI raw", odometry.display()),
        ),
        (vec!["--dataset", "kitti-odometry"], "needs --root".into()),
        (
            vec!["--dataset", "kitti-odometry", "--root", s(&odometry), "--sequences", "09"],
            "no sequence '09' (there are: 00)".into(),
        ),
        (
            vec!["--dataset", "kitti-odometry", "--root", s(&odometry), "--frames", "5..2"],
            "frame range '5..2'".into(),
        ),
        (
            vec!["--dataset", "kitti-odometry", "--root", s(&odometry), "--models", "nope.onnx"],
            "nope.onnx: no such model file".into(),
        ),
    ];
    for (args, what) in cases {
        let out = d.join("out");
        let (code, _, err) = vp2p(
            &[&["bench"][..], &args[..], &["--out", s(&out), "--models", "oracle"][..]].concat(),
        );
        assert_eq!(code, 2, "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line expected, got: {err}");
        assert!(err.contains(&what), "expected '{what}' in: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn kitti_raw_shared_frames_bench() {
    let data =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti-raw/2011_09_26");
    if !data.is_dir() {
        eprintln!("skipping kitti_raw_shared_frames_bench: {} is absent", data.display());
        return;
    }
    let out = tmp_dir("kitti-raw");
    let (code, _, err) = vp2p(&[
        "bench",
        "--dataset",
        "kitti-raw",
        "--root",
        s(&data),
        "--limit",
        "2",
        "--models",
        "oracle",
        "--out",
        s(&out),
        "--no-plots",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = summary(&out);
    assert_eq!((v["pairs"].as_u64(), v["failed"].as_u64()), (Some(2), Some(0)), "{v}");
    assert!(v["acc"].as_f64().unwrap() >= 0.5, "ground-truth matches register real frames: {v}");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn shipped_model_bench() {
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/vp2p-small.onnx");
    if !model.is_file() {
        eprintln!("skipping shipped_model_bench: {} is absent", model.display());
        return;
    }
    let out = tmp_dir("model");
    let (code, _, err) = vp2p(&[
        "bench",
        "--dataset",
        "synthetic",
        "--synthetic-sequences",
        "1",
        "--synthetic-frames",
        "1",
        "--models",
        s(&model),
        "--out",
        s(&out),
        "--no-plots",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = summary(&out);
    assert_eq!((v["pairs"].as_u64(), v["errors"].as_u64()), (Some(1), Some(0)), "{v}");
    assert!(v["time_ms"]["network"].as_f64().unwrap() > 0.0, "{v}");
    std::fs::remove_dir_all(&out).ok();
}

/// This host's name as the lock file records it (empty when unknown).
fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_default()
}

#[test]
fn a_folder_of_another_run_is_refused_unless_resumed_or_forced_and_locked_while_written() {
    let root = tmp_dir("guard-data");
    write_odometry(&root, 2);
    let out = tmp_dir("guard-out");
    let run = |extra: &[&str]| {
        vp2p(
            &[
                &[
                    "bench",
                    "--dataset",
                    "kitti-odometry",
                    "--root",
                    s(&root),
                    "--cameras",
                    "2",
                    "--models",
                    "oracle",
                    "--no-plots",
                    "--out",
                    s(&out),
                ][..],
                extra,
            ]
            .concat(),
        )
    };
    // Thousands of threads are capped, with a warning, and the run goes on.
    let (code, _, err) = run(&["--threads", "5000"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("warning: --threads 5000 is more than this machine can use: capped to"),
        "{err}"
    );
    assert!(!out.join("bench.lock").exists(), "the lock is gone after the run");
    let csv = std::fs::read(out.join("pairs.csv")).unwrap();
    // Again without --resume: refused, the records untouched.
    let (code, _, err) = run(&["--seed", "3"]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains(&format!(
            "{}: holds another run's results (pairs.csv, run.json, summary.json, summary.md)",
            out.display()
        )),
        "{err}"
    );
    assert!(err.contains("--resume") && err.contains("--force"), "{err}");
    assert_eq!(std::fs::read(out.join("pairs.csv")).unwrap(), csv);
    // --force replaces it (and cannot go with --resume).
    let (code, _, err) = run(&["--seed", "3", "--force"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(summary(&out)["seed"], 3);
    let (code, _, _) = run(&["--force", "--resume"]);
    assert_eq!(code, 2);
    // A folder locked by a running bench (this test's own process stands for it): refused,
    // naming the lock file; nothing written.
    let lock = out.join("bench.lock");
    let started =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs();
    std::fs::write(
        &lock,
        format!(
            "vp2p bench lock\npid {}\nhost {}\nstarted {started}\n",
            std::process::id(),
            host()
        ),
    )
    .unwrap();
    let csv = std::fs::read(out.join("pairs.csv")).unwrap();
    let (code, _, err) = run(&["--seed", "3", "--resume"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(&format!(
            "{}: another vp2p bench is writing this folder (process {}",
            lock.display(),
            std::process::id()
        )),
        "{err}"
    );
    assert!(err.contains("stale: remove this file"), "{err}");
    assert_eq!(std::fs::read(out.join("pairs.csv")).unwrap(), csv);
    assert!(lock.exists(), "another run's lock is left alone");
    // The lock of a run that was killed (its process gone): taken over, with a note.
    if !host().is_empty() && Path::new("/proc/self").exists() {
        std::fs::write(
            &lock,
            format!("vp2p bench lock\npid 2147483646\nhost {}\nstarted 1\n", host()),
        )
        .unwrap();
        let (code, _, err) = run(&["--seed", "3", "--resume"]);
        assert_eq!(code, 0, "{err}");
        assert!(
            err.contains("took over a stale lock (process 2147483646 is no longer running)"),
            "{err}"
        );
        assert!(!lock.exists());
    }
    for d in [root, out] {
        std::fs::remove_dir_all(d).ok();
    }
}

#[test]
fn a_bench_whose_every_pair_fails_exits_2_with_the_cause() {
    let root = tmp_dir("failing-data");
    write_odometry(&root, 2);
    let out = tmp_dir("failing-out");
    // A camera the dataset does not have.
    let (code, stdout, err) = vp2p(&[
        "bench",
        "--dataset",
        "kitti-odometry",
        "--root",
        s(&root),
        "--cameras",
        "9",
        "--models",
        "oracle",
        "--no-plots",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains("every pair failed (2 of 2), for one cause:")
            && err.contains("KITTI cameras are 0-3, not '9'"),
        "{err}"
    );
    assert!(stdout.contains("| oracle | 2 | 2 |"), "the table is printed: {stdout}");
    assert_eq!(summary(&out)["errors"].as_u64(), Some(2), "and written");
    // Clouds whose coordinates are all huge but finite: every pair an error, not a panic.
    let far: Vec<u8> = (0..500)
        .flat_map(|i| [3e38f32, 1e30 * i as f32, -2e37, 0.5])
        .flat_map(f32::to_le_bytes)
        .collect();
    for f in 0..2 {
        std::fs::write(root.join(format!("sequences/00/velodyne/{f:06}.bin")), &far).unwrap();
    }
    let (code, _, err) = vp2p(&[
        "bench",
        "--dataset",
        "kitti-odometry",
        "--root",
        s(&root),
        "--cameras",
        "2",
        "--models",
        "oracle",
        "--no-plots",
        "--force",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("every pair failed (2 of 2); the first error:")
            && err.contains("000000.bin: no point left"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // --threads 0 is refused.
    let (code, _, err) = vp2p(&[
        "bench",
        "--dataset",
        "synthetic",
        "--threads",
        "0",
        "--models",
        "oracle",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--threads 0: at least 1 thread"), "{err}");
    for d in [root, out] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// The records of a run's `pairs.csv` in file order, without the stage times (which depend on
/// the machine).
fn records_without_times(out: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(out.join("pairs.csv")).unwrap();
    text.lines()
        .map(|l| {
            let f = vp2p_core::benchmark::csv::split_line(l).unwrap();
            [&f[..10], &f[18..]].concat().join(",")
        })
        .collect()
}

/// Exit code 2 and one stderr line holding every one of `what`.
fn assert_refused((code, _, err): (i32, String, String), what: &[&str]) {
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line expected, got: {err}");
    for w in what {
        assert!(err.contains(w), "expected '{w}' in: {err}");
    }
}

#[test]
fn sharded_runs_merge_into_the_unsharded_run() {
    let root = tmp_dir("shard-data");
    write_odometry(&root, 7);
    // One pair fails (its image is missing): its error record merges like the others.
    std::fs::remove_file(root.join("sequences/00/image_2/000004.png")).unwrap();
    let common = [
        "bench",
        "--dataset",
        "kitti-odometry",
        "--root",
        s(&root),
        "--cameras",
        "2",
        "--models",
        "oracle,oracle",
        "--seed",
        "2",
        "--latency",
        "--no-plots",
    ];
    let with = |extra: &[&str]| vp2p(&[&common[..], extra].concat());
    let whole = tmp_dir("shard-whole");
    let (code, _, err) = with(&["--threads", "3", "--out", s(&whole)]);
    assert_eq!(code, 0, "{err}");
    // Three shards, each on another number of threads.
    let shards: Vec<PathBuf> = (1..=3)
        .map(|k| {
            let d = tmp_dir(&format!("shard-{k}"));
            let (code, _, err) =
                with(&["--shard", &format!("{k}/3"), "--threads", &k.to_string(), "--out", s(&d)]);
            assert_eq!(code, 0, "{err}");
            d
        })
        .collect();
    // Shard 2 of 3 takes the pairs at positions 1 and 4, and its files say so.
    let run: Value =
        serde_json::from_str(&std::fs::read_to_string(shards[1].join("run.json")).unwrap())
            .unwrap();
    assert_eq!(run["shard"]["shard"], serde_json::json!({"index": 2, "count": 3}));
    let positions: Vec<u64> = run["shard"]["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["pair"].as_u64().unwrap())
        .collect();
    assert_eq!(positions, [1, 4]);
    assert_eq!(
        (summary(&shards[1])["shard"].as_str(), summary(&shards[1])["pairs"].as_u64()),
        (Some("2/3"), Some(2))
    );

    // Merged, the folders given in any order: the unsharded run's records, in its order, and its summary.
    let merged = whole.with_file_name(format!("vp2p-bench-{}-shard-merged", std::process::id()));
    let _ = std::fs::remove_dir_all(&merged);
    let merge = |dirs: &[&PathBuf], extra: &[&str]| {
        let mut args: Vec<&str> = vec!["bench", "merge"];
        args.extend(dirs.iter().map(|d| s(d)));
        vp2p(&[&args[..], extra].concat())
    };
    let (code, stdout, err) = merge(&[&shards[2], &shards[0], &shards[1]], &["--out", s(&merged)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains("3 shards merged (7 pairs)") && stdout.contains("| oracle | 7 | 1 |"),
        "{stdout}"
    );
    assert_eq!(without_timings(summary(&merged)), without_timings(summary(&whole)));
    assert_eq!(summary(&merged)["threads"], 3);
    assert!(summary(&merged).get("shard").is_none());
    assert_eq!(records_without_times(&merged), records_without_times(&whole));
    let md = |d: &Path| {
        std::fs::read_to_string(d.join("summary.md"))
            .unwrap()
            .split("\nMedian time per pair")
            .next()
            .unwrap()
            .to_string()
    };
    assert_eq!(md(&merged), md(&whole));
    assert_eq!(
        std::fs::read_to_string(merged.join("run.json")).unwrap(),
        std::fs::read_to_string(whole.join("run.json")).unwrap()
    );
    assert!(!merged.join("bench.lock").exists());

    // The output folder: never a shard folder; one holding a run only with --force.
    assert_refused(
        merge(&[&shards[0], &shards[1], &shards[2]], &["--out", s(&shards[1])]),
        &["--out names the shard folder", "refusing to write into an input"],
    );
    assert_refused(
        merge(&[&shards[0], &shards[1], &shards[2]], &["--out", s(&merged)]),
        &["holds another run's results", "--force"],
    );
    let (code, _, err) =
        merge(&[&shards[0], &shards[1], &shards[2]], &["--out", s(&merged), "--force"]);
    assert_eq!(code, 0, "{err}");
    // Shards missing, given twice, of other settings, not shards at all.
    let out = merged.with_file_name(format!("vp2p-bench-{}-shard-refused", std::process::id()));
    let o = ["--out", s(&out)];
    assert_refused(merge(&[&shards[0], &shards[1]], &o), &["shard 3/3 missing"]);
    assert_refused(
        merge(&[&shards[0], &shards[1], &shards[1], &shards[2]], &o),
        &[&format!("{}: shard 2/3 is given twice", shards[1].display())],
    );
    assert_refused(
        merge(&[&whole, &shards[1]], &o),
        &[&format!("{}: not a shard", whole.display())],
    );
    let other = tmp_dir("shard-other");
    let mut reseeded = common.to_vec();
    reseeded[10] = "9";
    let (code, _, err) = vp2p(&[&reseeded[..], &["--shard", "3/3", "--out", s(&other)]].concat());
    assert_eq!(code, 0, "{err}");
    assert_refused(
        merge(&[&shards[0], &shards[1], &other], &o),
        &[&format!(
            "{}: a shard of another run than {}: seed 2, not 9",
            other.display(),
            shards[0].display()
        )],
    );
    let (code, _, err) = vp2p(
        &[&common[..], &["--shard", "3/3", "--force", "--out", s(&other)]]
            .concat()
            .into_iter()
            .filter(|a| *a != "--latency")
            .collect::<Vec<_>>(),
    );
    assert_eq!(code, 0, "{err}");
    assert_refused(merge(&[&shards[0], &shards[1], &other], &o), &["--latency true, not false"]);
    // A shard holding another shard's pair, and one interrupted (a record missing).
    let csv3 = std::fs::read_to_string(shards[2].join("pairs.csv")).unwrap();
    let csv1 = std::fs::read_to_string(shards[0].join("pairs.csv")).unwrap();
    std::fs::write(
        shards[2].join("pairs.csv"),
        format!("{csv3}{}\n", csv1.lines().nth(1).unwrap()),
    )
    .unwrap();
    assert_refused(
        merge(&[&shards[0], &shards[1], &shards[2]], &o),
        &[
            &format!("{}: pairs.csv holds pair 00/", shards[2].display()),
            "which is not one of shard 3/3's pairs",
        ],
    );
    let cut: Vec<&str> = csv3.lines().take(csv3.lines().count() - 1).collect();
    std::fs::write(shards[2].join("pairs.csv"), cut.join("\n") + "\n").unwrap();
    assert_refused(
        merge(&[&shards[0], &shards[1], &shards[2]], &o),
        &["shard 3/3 is incomplete: 3 of 4 records", "--resume"],
    );
    assert!(!out.exists(), "nothing written for a refused merge");
    // ...which --resume completes; resuming it as another shard is refused.
    assert_refused(
        with(&["--shard", "2/3", "--resume", "--out", s(&shards[2])]),
        &["run.json: cannot resume", "shard 3/3", "not shard 2/3"],
    );
    let (code, stdout, err) = with(&["--shard", "3/3", "--resume", "--out", s(&shards[2])]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("1 of 2 pairs to run"), "{stdout}");
    let (code, _, err) = merge(&[&shards[0], &shards[1], &shards[2]], &o);
    assert_eq!(code, 0, "{err}");
    assert_eq!(without_timings(summary(&out)), without_timings(summary(&whole)));

    // Shard specs out of range, and more shards than pairs.
    for bad in ["0/3", "4/3", "1/0", "2", "a/b", "1/100001"] {
        assert_refused(
            with(&["--shard", bad, "--out", s(&other)]),
            &["--shard", "1 <= K <= N <= 100000"],
        );
    }
    assert_refused(
        with(&["--shard", "1/9", "--out", s(&other)]),
        &["--shard 1/9: the run has 7 pairs, fewer than its 9 shards"],
    );
    for d in [root, whole, merged, out, other].into_iter().chain(shards) {
        std::fs::remove_dir_all(d).ok();
    }
}

#[test]
fn the_frame_protocol_refuses_the_oracle() {
    for models in ["oracle", "default,oracle@published"] {
        let out = tmp_dir("frames-oracle");
        assert_refused(
            vp2p(&[
                "bench",
                "--dataset",
                "synthetic",
                "--protocol",
                "frames",
                "--models",
                models,
                "--out",
                s(&out),
            ]),
            &["--models", "the oracle cannot register whole frames (--protocol frames)"],
        );
        assert!(!out.join("run.json").exists(), "refused before the folder is written");
        std::fs::remove_dir_all(&out).ok();
    }
}

#[test]
fn the_frame_protocol_registers_whole_frames_resumes_and_merges_as_one_run() {
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/vp2p-small.onnx");
    if !model.is_file() {
        eprintln!("skipping the frame protocol's bench: {} is absent", model.display());
        return;
    }
    // Two models on the same frames, one thread (the records of shards and of the whole run
    // are then the same to the digit).
    let common = [
        "bench",
        "--dataset",
        "synthetic",
        "--synthetic-sequences",
        "1",
        "--synthetic-frames",
        "3",
        "--protocol",
        "frames",
        "--models",
        "default,default@published",
        "--threads",
        "1",
        "--no-plots",
    ];
    let with = |extra: &[&str]| vp2p(&[&common[..], extra].concat());
    let whole = tmp_dir("frames-whole");
    let (code, stdout, err) = with(&["--out", s(&whole)]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("Protocol: frames"), "{stdout}");
    let v = summary(&whole);
    assert_eq!(v["protocol"], "frames", "{v}");
    let counts = |m: &Value| (m["model"].clone(), m["pairs"].as_u64(), m["errors"].as_u64());
    assert_eq!(
        v["models"].as_array().unwrap().iter().map(counts).collect::<Vec<_>>(),
        [("default".into(), Some(3), Some(0)), ("default@published".into(), Some(3), Some(0))],
        "{v}"
    );
    // Each frame registered whole: the registrar's own preprocess (axes, levelling, pair steps).
    assert!(v["time_ms"]["preprocess"].as_f64().unwrap() > 0.0, "{v}");
    let run: Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["protocol"], "frames");
    assert_eq!(std::fs::read_to_string(whole.join("pairs.csv")).unwrap().lines().count(), 7);

    // Resumed under the frame protocol: nothing left to run. Under the pair protocol: refused.
    let (code, stdout, err) = with(&["--out", s(&whole), "--resume"]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("0 of 3 pairs to run"), "{stdout}");
    let pairs: Vec<&str> =
        common.iter().map(|a| if *a == "frames" { "pairs" } else { *a }).collect();
    assert_refused(
        vp2p(&[&pairs[..], &["--out", s(&whole), "--resume"]].concat()),
        &["run.json: cannot resume: the run was made with --protocol frames, not pairs"],
    );
    // The default protocol is the pairs: refused too.
    let no_protocol: Vec<&str> =
        common.iter().filter(|a| **a != "frames" && **a != "--protocol").copied().collect();
    assert_refused(
        vp2p(&[&no_protocol[..], &["--out", s(&whole), "--resume"]].concat()),
        &["--protocol frames, not pairs"],
    );

    // Two shards merged: the whole run's records and summary.
    let shards: Vec<PathBuf> = (1..=2)
        .map(|k| {
            let d = tmp_dir(&format!("frames-shard-{k}"));
            let (code, _, err) = with(&["--shard", &format!("{k}/2"), "--out", s(&d)]);
            assert_eq!(code, 0, "{err}");
            d
        })
        .collect();
    let merged = tmp_dir("frames-merged");
    std::fs::remove_dir_all(&merged).unwrap();
    let (code, _, err) =
        vp2p(&["bench", "merge", s(&shards[0]), s(&shards[1]), "--out", s(&merged)]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(without_timings(summary(&merged)), without_timings(summary(&whole)));
    assert_eq!(records_without_times(&merged), records_without_times(&whole));
    for d in [&whole, &shards[0], &shards[1], &merged] {
        std::fs::remove_dir_all(d).ok();
    }
}
