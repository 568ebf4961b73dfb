//! `vp2p inspect drive.mcap`: a recording's topics (type, encoding, count, rate, time span),
//! its span, its cameras and static transforms, and which image and scan topics pair up.

use std::path::Path;

use anyhow::Result;
use serde_json::{json, Value};
use vp2p_core::io::bag::frames::{self, BagPairs};
use vp2p_core::io::bag::messages::MessageKind;
use vp2p_core::io::bag::pairing::{tolerance_ns, DEFAULT_MAX_SKEW_MS};
use vp2p_core::io::bag::Bag;
use vp2p_core::names::path_json;

pub fn report(path: &Path) -> Result<Value> {
    let bag = Bag::open(path)?;
    let (first, last) = bag.span_ns().unwrap_or((0, 0));
    let topics: Vec<Value> = bag
        .topics
        .iter()
        .map(|t| {
            json!({
                "name": t.name, "schema": t.schema, "encoding": t.encoding, "count": t.count,
                "rate_hz": t.rate_hz(), "first_s": (t.first_ns as f64 - first as f64) * 1e-9,
                "last_s": (t.last_ns as f64 - first as f64) * 1e-9, "read_by_vp2p": t.readable(),
            })
        })
        .collect();
    let of = |kinds: &[MessageKind]| -> Vec<&str> {
        bag.topics
            .iter()
            .filter(|t| t.readable() && t.kind.is_some_and(|k| kinds.contains(&k)))
            .map(|t| t.name.as_str())
            .collect()
    };
    let max = tolerance_ns(DEFAULT_MAX_SKEW_MS).expect("the default is in range");
    let mut pairings = Vec::new();
    for image in of(&[MessageKind::Image, MessageKind::CompressedImage]) {
        for cloud in of(&[MessageKind::PointCloud2]) {
            pairings.push(json!(BagPairs::new(&bag, image, cloud, max)?.report()));
        }
    }
    let mut cameras = Vec::new();
    for topic in of(&[MessageKind::CameraInfo]) {
        cameras.push(match frames::camera_from_topic(&bag, topic) {
            Ok(c) => json!({ "topic": topic, "camera": c }),
            Err(e) => json!({ "topic": topic, "error": e.to_string() }),
        });
    }
    let tf = frames::static_transforms(&bag)?;
    Ok(json!({
        "path": path_json(path), "kind": "recording", "format": "mcap",
        "messages": bag.messages.len(), "duration_s": (last - first) as f64 * 1e-9,
        "start_ns": first, "topics": topics, "pairings": pairings, "cameras": cameras,
        "static_transforms": tf.edges().iter().map(|(p, c)| json!({ "parent": p, "child": c })).collect::<Vec<_>>(),
    }))
}

/// Appends a formatted line to a String (writing to a String cannot fail).
macro_rules! line {
    ($out:expr, $($arg:tt)*) => {{
        use std::fmt::Write as _;
        let _ = writeln!($out, $($arg)*);
    }};
}

pub fn text(r: &Value) -> String {
    let mut out = String::new();
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let st = |v: &Value| v.as_str().unwrap_or("").to_string();
    line!(
        out,
        "{}: recording (MCAP), {} messages over {:.3} s",
        st(&r["path"]),
        r["messages"],
        f(&r["duration_s"])
    );
    line!(out, "  topics:");
    for t in r["topics"].as_array().into_iter().flatten() {
        line!(
            out,
            "    {}  {} ({}): {} messages, {}, {:.3}..{:.3} s{}",
            st(&t["name"]),
            st(&t["schema"]),
            st(&t["encoding"]),
            t["count"],
            t["rate_hz"].as_f64().map_or("-".into(), |r| format!("{r:.2} Hz")),
            f(&t["first_s"]),
            f(&t["last_s"]),
            if t["read_by_vp2p"].as_bool() == Some(true) { "" } else { "  [not read]" }
        );
    }
    for p in r["pairings"].as_array().into_iter().flatten() {
        line!(
            out,
            "  pairs {} + {} within {:.0} ms: {} pairs, {} images without a scan, skew largest {:.1} ms, mean {:.1} ms",
            st(&p["image_topic"]),
            st(&p["cloud_topic"]),
            f(&p["max_skew_ms"]),
            p["pairs"],
            p["unpaired_images"],
            f(&p["largest_skew_ms"]),
            f(&p["mean_abs_skew_ms"])
        );
    }
    for c in r["cameras"].as_array().into_iter().flatten() {
        let cam = &c["camera"];
        if cam.is_null() {
            line!(out, "  camera {}: {}", st(&c["topic"]), st(&c["error"]));
            continue;
        }
        line!(
            out,
            "  camera {}: fx {:.3} fy {:.3} cx {:.3} cy {:.3}, distortion {}",
            st(&c["topic"]),
            f(&cam["fx"]),
            f(&cam["fy"]),
            f(&cam["cx"]),
            f(&cam["cy"]),
            st(&cam["distortion"]["model"])
        );
    }
    for t in r["static_transforms"].as_array().into_iter().flatten() {
        line!(out, "  /tf_static: {} -> {}", st(&t["parent"]), st(&t["child"]));
    }
    out
}
