//! Recordings (ROS 2 bags, MCAP) as input. The shared KITTI raw drive is written as MCAP by
//! the `mcap-ros2-support` writer (tests/bag/kitti_to_mcap.py), then: vp2p's reader agrees with
//! the same package's decoder message for message (pixels and points by CRC-32,
//! tests/bag/decode_mcap.py); the frames equal the KITTI layout's; `vp2p calibrate --bag`
//! gives the same extrinsic as `vp2p calibrate --root`; `vp2p bench --dataset bag` the same
//! RTE and RRE as `vp2p bench --dataset kitti-raw`. Those cases skip when `../shared/data`
//! is absent, or when the Python tools (target/bag-venv, made by `make bag-venv`, which
//! `make test` runs) are, unless `VP2P_REQUIRE_BAG_TOOLS` is set (`make test` sets it).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use vp2p_core::io::bag::frames::{self, BagPairs};
use vp2p_core::io::bag::messages::{self, MessageKind};
use vp2p_core::io::bag::{image_msg, pointcloud2, Bag};
use vp2p_core::io::{Dataset, Limits};

fn vp2p(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vp2p")).args(args).output().expect("run vp2p");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-bag-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The Python of target/bag-venv, or `None` with a message (a failure when
/// `VP2P_REQUIRE_BAG_TOOLS` is set).
fn bag_python() -> Option<PathBuf> {
    let p = repo().join("target/bag-venv/bin/python");
    if p.is_file() {
        return Some(p);
    }
    let why = "target/bag-venv is absent (`make bag-venv` installs mcap-ros2-support there)";
    assert!(
        std::env::var_os("VP2P_REQUIRE_BAG_TOOLS").is_none(),
        "VP2P_REQUIRE_BAG_TOOLS is set but {why}"
    );
    eprintln!("skipped: {why}");
    None
}

fn shared_raw() -> Option<PathBuf> {
    let d = repo().join("../shared/data/kitti-raw/2011_09_26");
    if d.is_dir() {
        Some(d)
    } else {
        eprintln!("skipped: ../shared/data is absent");
        None
    }
}

const DRIVE: &str = "2011_09_26_drive_unknown_sync";
const IMAGE: &str = "/kitti/camera_color_left/image_raw";
const COMPRESSED: &str = "/kitti/camera_color_left/image_raw/compressed";
const CLOUD: &str = "/kitti/velo/pointcloud";

/// The shared drive as MCAP, written once for the tests of this file (`None`: skipped).
fn kitti_bag() -> Option<&'static (PathBuf, PathBuf)> {
    static BAG: OnceLock<Option<(PathBuf, PathBuf)>> = OnceLock::new();
    BAG.get_or_init(|| {
        let (raw, python) = (shared_raw()?, bag_python()?);
        let d = tmp_dir("kitti");
        let bag = d.join("drive.mcap");
        let status = Command::new(&python)
            .arg(repo().join("tests/bag/kitti_to_mcap.py"))
            .args([&raw, &raw.join(DRIVE), &bag])
            .status()
            .unwrap();
        assert!(status.success(), "kitti_to_mcap.py failed");
        Some((bag, raw))
    })
    .as_ref()
}

fn crc(b: &[u8]) -> u64 {
    crc32fast::hash(b) as u64
}

/// float64 values as their bit patterns, as decode_mcap.py writes them.
fn bits(v: &[f64]) -> serde_json::Value {
    serde_json::json!(v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>())
}

fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

/// Every message as vp2p decodes it against the Python decoder's record of it.
fn agree_with_python(bag_path: &Path, python: &Path) -> usize {
    let jsonl = bag_path.with_extension("jsonl");
    let status = Command::new(python)
        .arg(repo().join("tests/bag/decode_mcap.py"))
        .args([bag_path, &jsonl])
        .status()
        .unwrap();
    assert!(status.success(), "decode_mcap.py failed");
    let records: Vec<serde_json::Value> = std::fs::read_to_string(&jsonl)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let bag = Bag::open(bag_path).unwrap();
    assert_eq!(bag.messages.len(), records.len(), "message count");
    let limits = Limits::DEFAULT;
    let src = Path::new("m");
    // A few hundred messages at a time, to bound memory.
    for block in bag.messages.chunks(64) {
        let idx: Vec<usize> = block.iter().map(|m| m.index).collect();
        let payloads = bag.payloads(&idx).unwrap();
        for m in block {
            let r = &records[m.index];
            let topic = &bag.topics[m.topic];
            assert_eq!(r["topic"], topic.name.as_str());
            assert_eq!(r["schema"], topic.schema.as_str());
            assert_eq!(r["log_time"].as_u64(), Some(m.log_time_ns));
            let data = &payloads[&m.index];
            let at = format!("message {} ({})", m.index, topic.name);
            match topic.kind.unwrap() {
                MessageKind::Image => {
                    let msg = messages::read_image(data).unwrap();
                    assert_eq!(r["stamp"].as_u64(), msg.header.stamp_ns(), "{at}");
                    assert_eq!(m.time_ns, msg.header.stamp_ns().unwrap(), "{at}");
                    assert_eq!(
                        (r["width"].as_u64(), r["height"].as_u64()),
                        (Some(msg.width as u64), Some(msg.height as u64)),
                        "{at}"
                    );
                    assert_eq!(r["encoding"], msg.encoding.as_str());
                    assert_eq!(r["step"].as_u64(), Some(msg.step as u64));
                    assert_eq!(r["data_crc"].as_u64(), Some(crc(msg.data)), "{at}");
                    let rgb = image_msg::raw_to_rgb(&msg, src, &limits).unwrap();
                    if msg.encoding == "rgb8" {
                        assert_eq!(r["data_crc"].as_u64(), Some(crc(rgb.as_raw())), "{at}");
                    }
                }
                MessageKind::CompressedImage => {
                    let msg = messages::read_compressed_image(data).unwrap();
                    assert_eq!(r["stamp"].as_u64(), msg.header.stamp_ns(), "{at}");
                    assert_eq!(r["format"], msg.format.as_str());
                    assert_eq!(r["data_crc"].as_u64(), Some(crc(msg.data)), "{at}");
                    let rgb = image_msg::compressed_to_rgb(&msg, src, &limits).unwrap();
                    assert_eq!(r["rgb_crc"].as_u64(), Some(crc(rgb.as_raw())), "{at}: pixels");
                    assert_eq!(r["width"].as_u64(), Some(rgb.width() as u64));
                }
                MessageKind::PointCloud2 => {
                    let msg = messages::read_point_cloud2(data).unwrap();
                    assert_eq!(r["stamp"].as_u64(), msg.header.stamp_ns(), "{at}");
                    assert_eq!(r["frame_id"], msg.header.frame_id.as_str());
                    let u = pointcloud2::unpack(&msg, limits.max_cloud_points).unwrap();
                    assert_eq!(r["points"].as_u64(), Some(u.cloud.len() as u64), "{at}");
                    assert_eq!(r["dropped"].as_u64(), Some(u.dropped_non_finite as u64), "{at}");
                    let xyz = f32_bytes(u.cloud.xyz.iter().flatten().copied());
                    assert_eq!(r["xyz_crc"].as_u64(), Some(crc(&xyz)), "{at}: points");
                    let i = f32_bytes(u.cloud.intensity.iter().copied());
                    assert_eq!(r["intensity_crc"].as_u64(), Some(crc(&i)), "{at}: intensity");
                }
                MessageKind::CameraInfo => {
                    let msg = messages::read_camera_info(data).unwrap();
                    assert_eq!(r["k"], bits(&msg.k), "{at}");
                    assert_eq!(r["d"], bits(&msg.d), "{at}");
                    assert_eq!(r["model"], msg.distortion_model.as_str());
                    assert_eq!(
                        (r["width"].as_u64(), r["height"].as_u64()),
                        (Some(msg.width as u64), Some(msg.height as u64))
                    );
                }
                MessageKind::TfMessage => {
                    let ts = messages::read_tf_message(data).unwrap();
                    let want: Vec<serde_json::Value> = ts
                        .iter()
                        .map(|t| serde_json::json!({ "parent": t.header.frame_id, "child": t.child_frame_id, "t": bits(&t.translation), "q": bits(&t.rotation_xyzw) }))
                        .collect();
                    assert_eq!(r["transforms"], serde_json::json!(want), "{at}");
                }
            }
        }
    }
    records.len()
}

#[test]
fn the_kitti_drive_as_mcap_reads_as_pythons_decoder_reads_it() {
    let Some((bag, _)) = kitti_bag() else { return };
    let python = bag_python().unwrap();
    let n = agree_with_python(bag, &python);
    eprintln!("{n} messages agree with mcap-ros2-support's decoding");
    assert_eq!(n, 2 + 79 + 79 + 78);
}

#[test]
fn the_kitti_drive_as_mcap_gives_the_layouts_frames() {
    let Some((bag_path, raw)) = kitti_bag() else { return };
    let bag = Bag::open(bag_path).unwrap();
    let dataset = Dataset::open(&raw.join(DRIVE)).unwrap();
    let refs = dataset.frames();
    let camera = frames::camera_from_topic(&bag, "/kitti/camera_color_left/camera_info").unwrap();
    for topic in [IMAGE, COMPRESSED] {
        let pairs = BagPairs::new(&bag, topic, CLOUD, 50_000_000).unwrap();
        assert_eq!(pairs.pairs.len(), refs.len());
        // The extra image, 1 s before the first scan, is reported, not dropped in silence.
        assert_eq!(pairs.unpaired.len(), 1);
        assert!(pairs.pairs.iter().all(|p| (1_000_000..=9_000_000).contains(&p.skew_ns)));
        // In blocks, to bound memory.
        for (block, refs) in pairs.pairs.chunks(13).zip(refs.chunks(13)) {
            let loaded =
                frames::load_pairs(&bag, block, &camera, "camera", &Limits::DEFAULT).unwrap();
            for (l, r) in loaded.iter().zip(refs) {
                let k = dataset.load(r, "2").unwrap();
                let (a, b) = (&l.frame.intrinsics, &k.intrinsics);
                for (x, y) in
                    [(a.fx(), b.fx()), (a.fy(), b.fy()), (a.cx(), b.cx()), (a.cy(), b.cy())]
                {
                    assert!(
                        (x - y).abs() <= 1e-9,
                        "{topic} {}: intrinsics {x} against {y}",
                        r.name
                    );
                }
                assert_eq!((a.width(), a.height()), (b.width(), b.height()));
                assert!(l.frame.image == k.image, "{topic} {}: pixels differ", r.name);
                assert_eq!(l.frame.cloud, k.cloud, "{topic} {}: points differ", r.name);
                assert_eq!(l.frame.name, r.name);
            }
        }
    }
}

#[test]
fn inspect_lists_the_recordings_topics_and_pairs() {
    let Some((bag, _)) = kitti_bag() else { return };
    let (code, out, err) = vp2p(&["inspect", bag.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    for t in [IMAGE, COMPRESSED, CLOUD, "/kitti/camera_color_left/camera_info", "/tf_static"] {
        assert!(out.contains(&format!("    {t}  ")), "{t} missing:\n{out}");
    }
    assert!(
        out.contains(&format!(
            "pairs {IMAGE} + {CLOUD} within 50 ms: 78 pairs, 1 images without a scan"
        )),
        "{out}"
    );
    assert!(out.contains("/tf_static: camera_color_left -> velo_link"), "{out}");
    let (code, out, _) = vp2p(&["inspect", "--json", bag.to_str().unwrap()]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["kind"], "recording");
    assert_eq!(v["topics"].as_array().unwrap().len(), 5);
}

fn cam_from_lidar(dir: &Path) -> serde_json::Value {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("calibration.json")).unwrap())
            .unwrap();
    v["cam_from_lidar"].clone()
}

#[test]
fn calibrate_bag_gives_the_layouts_extrinsic() {
    let Some((bag, raw)) = kitti_bag() else { return };
    let d = tmp_dir("calibrate");
    let (raw_s, bag_s) = (raw.to_str().unwrap(), bag.to_str().unwrap());
    let common = ["--every", "4", "--bootstrap", "0", "--no-plots"];
    let out_k = d.join("layout");
    let mut a =
        vec!["calibrate", "--root", raw_s, "--initial", raw_s, "--out", out_k.to_str().unwrap()];
    a.extend(common);
    let (code, text_k, err) = vp2p(&a);
    assert_eq!(code, 0, "{err}");
    for (topic, name) in [(IMAGE, "bag"), (COMPRESSED, "bag-compressed")] {
        let out_b = d.join(name);
        let mut a = vec![
            "calibrate",
            "--bag",
            bag_s,
            "--image-topic",
            topic,
            "--initial",
            raw_s,
            "--out",
            out_b.to_str().unwrap(),
        ];
        a.extend(common);
        let (code, text_b, err) = vp2p(&a);
        assert_eq!(code, 0, "{err}");
        assert!(err.contains("78 of 79 images paired"), "{err}");
        assert_eq!(
            cam_from_lidar(&out_b),
            cam_from_lidar(&out_k),
            "{topic}:\n{text_b}\nagainst\n{text_k}"
        );
    }
    // From the recording's /tf_static (the drive's own calibration, as a quaternion).
    let out_t = d.join("tf");
    let mut a =
        vec!["calibrate", "--bag", bag_s, "--image-topic", IMAGE, "--out", out_t.to_str().unwrap()];
    a.extend(common);
    let (code, text, err) = vp2p(&a);
    assert_eq!(code, 0, "{err}");
    assert!(text.contains("start: the recording's /tf_static"), "{text}");
    let (t, k) = (cam_from_lidar(&out_t), cam_from_lidar(&out_k));
    let diff = (0..3)
        .flat_map(|i| (0..4).map(move |j| (i, j)))
        .map(|(i, j)| (t[i][j].as_f64().unwrap() - k[i][j].as_f64().unwrap()).abs())
        .fold(0.0, f64::max);
    eprintln!("calibrate from /tf_static against from the layout's file: largest entry difference {diff:.2e}");
    assert!(diff < 1e-3, "{diff}");
    let _ = std::fs::remove_dir_all(&d);
}

// ---- Bad recordings: one line naming the file and the problem, exit code 2, nothing written.

use vp2p_core::io::bag::messages::{CameraInfoMsg, Header, ImageMsg, PointCloud2Msg, TransformMsg};
use vp2p_core::io::bag::write::{xyzi_bytes, xyzi_fields, BagWriter, ChunkCompression};

/// What to spoil in a small recording.
#[derive(Clone, Copy, PartialEq)]
enum Spoil {
    Nothing,
    Encoding,
    K,
    PointStep,
}

/// A recording of 3 pairs of 64 x 48 rgb8 images and 40-point scans (5 ms apart), a CameraInfo.
fn small_recording(path: &Path, spoil: Spoil) {
    small_recording_with_tf(path, spoil, &[]);
}

/// [`small_recording`] with a `/tf_static` of `tf` (parent, child) identity transforms, if any.
fn small_recording_with_tf(path: &Path, spoil: Spoil, tf: &[(&str, &str)]) {
    let f = std::fs::File::create(path).unwrap();
    let mut w = BagWriter::new(f, ChunkCompression::Lz4).unwrap();
    let h = |t: u64, f: &str| Header {
        sec: (t / 1_000_000_000) as i32,
        nanosec: (t % 1_000_000_000) as u32,
        frame_id: f.into(),
    };
    let t0 = 1_700_000_000_000_000_000u64;
    let mut k = [50.0, 0.0, 32.0, 0.0, 50.0, 24.0, 0.0, 0.0, 1.0];
    if spoil == Spoil::K {
        k[4] = -50.0;
    }
    let info = CameraInfoMsg {
        header: h(t0, "cam"),
        height: 48,
        width: 64,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k,
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [0.0; 12],
        binning_x: 0,
        binning_y: 0,
    };
    w.camera_info("/cam/camera_info", t0, &info).unwrap();
    if !tf.is_empty() {
        let ts: Vec<TransformMsg> = tf
            .iter()
            .map(|(parent, child)| TransformMsg {
                header: h(t0, parent),
                child_frame_id: child.to_string(),
                translation: [0.0; 3],
                rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            })
            .collect();
        w.tf_message("/tf_static", t0, &ts).unwrap();
    }
    let pixels: Vec<u8> = (0..64 * 48 * 3).map(|i| (i * 7 % 251) as u8).collect();
    let xyz: Vec<[f32; 3]> =
        (0..40).map(|i| [5.0 + i as f32 * 0.1, (i % 5) as f32 - 2.0, -1.0]).collect();
    let bytes = xyzi_bytes(&xyz, &[0.5; 40]);
    for i in 0..3u64 {
        let t = t0 + i * 100_000_000;
        let img = ImageMsg {
            header: h(t, "cam"),
            height: 48,
            width: 64,
            encoding: if spoil == Spoil::Encoding { "yuv422".into() } else { "rgb8".into() },
            is_bigendian: false,
            step: 64 * 3,
            data: &pixels,
        };
        w.image("/cam/image_raw", t, &img).unwrap();
        let step = if spoil == Spoil::PointStep { 12 } else { 16 };
        let scan = PointCloud2Msg {
            header: h(t + 5_000_000, "velo"),
            height: 1,
            width: 40,
            fields: xyzi_fields(),
            is_bigendian: false,
            point_step: step,
            row_step: 40 * step,
            data: &bytes,
            is_dense: true,
        };
        w.point_cloud2("/velo", t + 5_000_000, &scan).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn bad_recordings_get_one_line_exit_2_and_nothing_written() {
    let d = tmp_dir("bad");
    let good = d.join("good.mcap");
    small_recording(&good, Spoil::Nothing);
    let bytes = std::fs::read(&good).unwrap();
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let corrupt = d.join("corrupt.mcap");
    let mut c = bytes.clone();
    for b in &mut c[200..260] {
        *b ^= 0xa5;
    }
    std::fs::write(&corrupt, &c).unwrap();
    let text = d.join("text.mcap");
    std::fs::write(&text, "not a recording\n").unwrap();
    let spoilt = |name: &str, s: Spoil| {
        let p = d.join(name);
        small_recording(&p, s);
        p
    };
    let encoding = spoilt("encoding.mcap", Spoil::Encoding);
    let k = spoilt("k.mcap", Spoil::K);
    let step = spoilt("step.mcap", Spoil::PointStep);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let json = d.join("out.json");
    let cases: Vec<(Vec<String>, String, &str)> = vec![
        (vec![s(&cut)], s(&cut), "truncated"),
        (vec![s(&corrupt)], s(&corrupt), ""),
        (vec![s(&text)], s(&text), "not an MCAP recording"),
        (vec![s(&encoding)], s(&encoding), "image encoding 'yuv422'"),
        (vec![s(&k)], s(&k), "not positive definite"),
        (vec![s(&step)], s(&step), "point_step 12 is smaller than field 'intensity'"),
        (vec![s(&good), "--image-topic".into(), "/nope".into()], s(&good), "no topic '/nope' (topics: /cam/camera_info, /cam/image_raw, /velo)"),
        (vec![s(&good), "--max-skew-ms".into(), "1".into()], s(&good), "no image of '/cam/image_raw' has a scan of '/velo' within 1.0 ms (3 images; the nearest is 5.0 ms apart)"),
        (vec![s(&good), "--index".into(), "7".into()], "--index 7".into(), "holds 3 images"),
    ];
    for (args, names, says) in &cases {
        let mut a = vec!["register", "--bag"];
        a.extend(args.iter().map(String::as_str));
        a.extend(["--json", json.to_str().unwrap()]);
        let (code, out, err) = vp2p(&a);
        assert_eq!(code, 2, "{args:?}: {out}{err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(names.as_str()) && err.contains(says), "{args:?}: {err}");
        assert!(!json.exists(), "{args:?} wrote its output");
        // calibrate refuses it the same way, before its output folder exists.
        let out_dir = d.join("calibrated");
        let mut a = vec!["calibrate", "--bag"];
        a.extend(args.iter().map(String::as_str).filter(|x| *x != "--index" && *x != "7"));
        a.extend(["--out", out_dir.to_str().unwrap(), "--initial", json.to_str().unwrap()]);
        let (code, _, err) = vp2p(&a);
        if names != "--index 7" {
            assert_eq!(code, 2, "calibrate {args:?}: {err}");
            assert_eq!(err.lines().count(), 1, "calibrate {args:?}: {err}");
            assert!(!out_dir.exists(), "calibrate {args:?} made its output folder");
        }
    }
    // The good one reads: inspect lists it.
    let (code, out, err) = vp2p(&["inspect", good.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("pairs /cam/image_raw + /velo within 50 ms: 3 pairs, 0 images without a scan"),
        "{out}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

// ---- `vp2p bench --dataset bag`.

/// The records of a bench folder's `pairs.csv` by frame: (status, RTE, RRE) as written.
fn bench_errors(dir: &Path) -> Vec<(String, String, String, String)> {
    let csv = std::fs::read_to_string(dir.join("pairs.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (frame, status, rte, rre) = (col("frame"), col("status"), col("rte_m"), col("rre_deg"));
    let mut rows: Vec<_> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[frame].to_string(), f[status].to_string(), f[rte].to_string(), f[rre].to_string())
        })
        .collect();
    rows.sort();
    rows
}

#[test]
fn bench_bag_gives_the_layouts_errors() {
    let Some((bag, raw)) = kitti_bag() else { return };
    let d = tmp_dir("bench");
    let (raw_s, bag_s) = (raw.to_str().unwrap(), bag.to_str().unwrap());
    let common = ["--protocol", "frames", "--frames", "0..2", "--no-plots", "--threads", "2"];
    let run = |extra: &[&str], out: &Path| {
        let mut a = vec!["bench"];
        a.extend(extra);
        a.extend(common);
        a.extend(["--out", out.to_str().unwrap()]);
        let (code, text, err) = vp2p(&a);
        assert_eq!(code, 0, "{extra:?}: {text}{err}");
        (text, err)
    };
    let out_k = d.join("layout");
    run(&["--dataset", "kitti-raw", "--root", raw_s], &out_k);
    let layout = bench_errors(&out_k);
    assert_eq!(layout.len(), 2, "{layout:?}");
    assert!(layout.iter().all(|r| r.1 == "posed"), "{layout:?}");
    // The ground truth from the layout's calibration (--calib): the very same records.
    let out_c = d.join("bag-calib");
    let bag_args = ["--dataset", "bag", "--bag", bag_s, "--image-topic", IMAGE];
    let mut a = bag_args.to_vec();
    a.extend(["--calib", raw_s]);
    let (_, err) = run(&a, &out_c);
    assert!(err.contains("78 of 79 images paired"), "{err}");
    assert_eq!(bench_errors(&out_c), layout);
    // From the recording's /tf_static (the same extrinsic, as a quaternion): the same frames'
    // errors, to the rounding of the quaternion.
    let out_t = d.join("bag-tf");
    run(&bag_args, &out_t);
    let tf = bench_errors(&out_t);
    assert_eq!(tf.len(), layout.len());
    let mut largest = 0.0f64;
    for (t, k) in tf.iter().zip(&layout) {
        assert_eq!((&t.0, &t.1), (&k.0, &k.1));
        for (x, y) in [(&t.2, &k.2), (&t.3, &k.3)] {
            let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
            assert!((x - y).abs() < 1e-6, "frame {}: {x} against {y}", t.0);
            largest = largest.max((x - y).abs());
        }
    }
    eprintln!("bench from /tf_static against the layout: largest RTE/RRE difference {largest:.2e}");
    // A resume must be of the same recording and topics.
    let mut a = vec!["bench", "--dataset", "bag", "--bag", bag_s, "--image-topic", COMPRESSED];
    a.extend(common);
    a.extend(["--out", out_t.to_str().unwrap(), "--resume"]);
    let (code, _, err) = vp2p(&a);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("cannot resume") && err.contains(COMPRESSED), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bench_bag_without_ground_truth_is_refused() {
    let d = tmp_dir("bench-no-truth");
    let none = d.join("none.mcap");
    small_recording(&none, Spoil::Nothing);
    let apart = d.join("apart.mcap");
    small_recording_with_tf(&apart, Spoil::Nothing, &[("base_link", "imu")]);
    for (bag, says) in [
        (&none, "the recording has no /tf_static"),
        (&apart, "/tf_static joins no chain from 'velo' (the scans' frame) to 'cam' (the images')"),
    ] {
        let out = d.join("out");
        let (code, text, err) = vp2p(&[
            "bench",
            "--dataset",
            "bag",
            "--bag",
            bag.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 2, "{text}{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(bag.to_str().unwrap()) && err.contains("no ground truth"), "{err}");
        assert!(err.contains(says) && err.contains("--calib"), "{err}");
        assert!(!out.exists(), "the run's folder was made");
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// `vp2p synth`'s drive written as a recording (its camera 2, scans, intrinsics and ground
/// truth as CameraInfo and /tf_static): `bench --dataset bag --protocol frames` gives the
/// layout's RTE and RRE, frame for frame. Needs neither the shared data nor the Python tools.
#[test]
fn bench_bag_of_a_synthetic_drive_gives_its_layouts_errors() {
    let d = tmp_dir("bench-synth");
    let root = d.join("drive");
    let (code, _, err) = vp2p(&["synth", "--out", root.to_str().unwrap(), "--frames", "3"]);
    assert_eq!(code, 0, "{err}");
    let ds = Dataset::open(&root).unwrap();
    let bag = d.join("synth.mcap");
    let f = std::fs::File::create(&bag).unwrap();
    let mut w = BagWriter::new(f, ChunkCompression::Zstd).unwrap();
    let h = |t: u64, f: &str| Header {
        sec: (t / 1_000_000_000) as i32,
        nanosec: (t % 1_000_000_000) as u32,
        frame_id: f.into(),
    };
    let t0 = 1_600_000_000_000_000_000u64;
    let first = ds.load(&ds.frames()[0], "2").unwrap();
    let k = &first.intrinsics;
    let info = CameraInfoMsg {
        header: h(t0, "cam"),
        height: k.height(),
        width: k.width(),
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [k.fx(), 0.0, k.cx(), 0.0, k.fy(), k.cy(), 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [k.fx(), 0.0, k.cx(), 0.0, 0.0, k.fy(), k.cy(), 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
    };
    w.camera_info("/cam/camera_info", t0, &info).unwrap();
    let truth = first.cam_from_lidar.unwrap();
    let (q, t) = (truth.rotation, truth.translation.vector);
    let tf = TransformMsg {
        header: h(t0, "cam"),
        child_frame_id: "velo".into(),
        translation: [t.x, t.y, t.z],
        rotation_xyzw: [q.i, q.j, q.k, q.w],
    };
    w.tf_message("/tf_static", t0, &[tf]).unwrap();
    for (i, r) in ds.frames().iter().enumerate() {
        let frame = ds.load(r, "2").unwrap();
        let t = t0 + i as u64 * 100_000_000;
        let img = &frame.image;
        let m = ImageMsg {
            header: h(t, "cam"),
            height: img.height(),
            width: img.width(),
            encoding: "rgb8".into(),
            is_bigendian: false,
            step: img.width() * 3,
            data: img.as_raw(),
        };
        w.image("/cam/image_raw", t, &m).unwrap();
        let n = frame.cloud.xyz.len() as u32;
        let bytes = xyzi_bytes(&frame.cloud.xyz, &frame.cloud.intensity);
        let scan = PointCloud2Msg {
            header: h(t + 3_000_000, "velo"),
            height: 1,
            width: n,
            fields: xyzi_fields(),
            is_bigendian: false,
            point_step: 16,
            row_step: 16 * n,
            data: &bytes,
            is_dense: true,
        };
        w.point_cloud2("/velo", t + 3_000_000, &scan).unwrap();
    }
    w.finish().unwrap();
    let common = ["--protocol", "frames", "--no-plots", "--threads", "2"];
    let run = |extra: &[&str], out: &Path| {
        let mut a = vec!["bench"];
        a.extend(extra);
        a.extend(common);
        a.extend(["--out", out.to_str().unwrap()]);
        let (code, text, err) = vp2p(&a);
        assert_eq!(code, 0, "{extra:?}: {text}{err}");
        err
    };
    let (out_k, out_b) = (d.join("layout"), d.join("bag"));
    run(
        &["--dataset", "kitti-odometry", "--root", root.to_str().unwrap(), "--cameras", "2"],
        &out_k,
    );
    let err = run(&["--dataset", "bag", "--bag", bag.to_str().unwrap()], &out_b);
    assert!(err.contains("3 of 3 images paired"), "{err}");
    let (layout, recording) = (bench_errors(&out_k), bench_errors(&out_b));
    assert_eq!(layout.len(), 3, "{layout:?}");
    assert_eq!(recording.len(), 3, "{recording:?}");
    let mut largest = 0.0f64;
    for (b, k) in recording.iter().zip(&layout) {
        assert_eq!(b.1, k.1, "{b:?} against {k:?}");
        for (x, y) in [(&b.2, &k.2), (&b.3, &k.3)] {
            let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
            assert!((x - y).abs() < 1e-6, "frame {}: {x} against {y}", b.0);
            largest = largest.max((x - y).abs());
        }
    }
    eprintln!("bench of a synthetic recording against its layout: largest RTE/RRE difference {largest:.2e}");
    let _ = std::fs::remove_dir_all(&d);
}
