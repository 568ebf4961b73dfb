//! `vp2p inspect PATH`: detects what PATH is (cloud, image, calibration, dataset folder) and
//! prints what it holds.

use std::path::{Path, PathBuf};
use vp2p_core::names::{path_json, Shown};

use anyhow::{bail, Result};
use serde_json::{json, Value};
use vp2p_core::geometry::rigid_to_rows;
use vp2p_core::io::cloud::CloudFormat;
use vp2p_core::io::image::{is_image_path, read_image_size};
use vp2p_core::io::{read_cloud, Calibration, Dataset};

#[derive(clap::Args)]
pub struct InspectArgs {
    /// A cloud (.bin, .pcd.bin, .pcd, .ply), an image (.png, .jpg), a calibration
    /// (calib.txt, KITTI object/raw calib, calib.json, plain intrinsics), a dataset folder or
    /// a recording (ROS 2 bag, .mcap).
    pub path: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &InspectArgs) -> Result<()> {
    let path = &args.path;
    if !path.exists() {
        bail!("{}: no such file or folder", path.shown());
    }
    let report = if path.is_dir() {
        inspect_folder(path)?
    } else if vp2p_core::io::bag::is_mcap(path) {
        crate::cmd_bag_inspect::report(path)?
    } else if let Some(format) = CloudFormat::from_path(path) {
        inspect_cloud(path, format)?
    } else if is_image_path(path) {
        let (w, h) = read_image_size(path)?;
        vp2p_core::io::read_image(path)?; // decode fully, so a corrupt file is reported
        json!({ "path": path_json(path), "kind": "image", "width": w, "height": h })
    } else {
        calib_report(&Calibration::read(path)?)
    };
    let text = if args.json {
        serde_json::to_string_pretty(&report)? + "\n"
    } else {
        text_report(&report)
    };
    crate::output::print(&text)?;
    Ok(())
}

fn inspect_cloud(path: &Path, format: CloudFormat) -> Result<Value> {
    let cloud = read_cloud(path)?;
    let b = cloud.bounds().expect("readers never return an empty cloud");
    let (imin, imax) = cloud.intensity_range().unwrap_or((0.0, 0.0));
    Ok(json!({
        "path": path_json(path), "kind": "cloud", "format": format.name(), "points": cloud.len(),
        "bounds_min": b.min, "bounds_max": b.max, "intensity_range": [imin, imax],
    }))
}

fn inspect_folder(path: &Path) -> Result<Value> {
    match Dataset::open(path) {
        Ok(ds) => dataset_report(&ds),
        Err(ds_err) => match Calibration::read(path) {
            Ok(calib) => Ok(calib_report(&calib)),
            Err(_) => Err(ds_err.into()),
        },
    }
}

fn dataset_report(ds: &Dataset) -> Result<Value> {
    let sequences: Vec<Value> =
        ds.sequences().into_iter().map(|(name, n)| json!({ "name": name, "frames": n })).collect();
    let first = &ds.frames()[0];
    let calib = Calibration::read(&first.calib_path)?;
    let camera = ds.kind.default_camera();
    let image = first.image_path(camera)?;
    let (w, h) = read_image_size(&image)?;
    let cam = calib.camera(camera)?;
    let k = cam.intrinsics_for_image(w, h)?;
    Ok(json!({
        "path": path_json(&ds.root), "kind": "dataset", "layout": ds.kind, "layout_name": ds.kind.name(),
        "frames": ds.frames().len(), "sequences": sequences,
        "first_frame": {
            "sequence": first.sequence, "name": first.name, "camera": camera,
            "image": path_json(&image), "cloud": path_json(&first.cloud_path), "image_size": [w, h],
            "intrinsics": { "fx": k.fx(), "fy": k.fy(), "cx": k.cx(), "cy": k.cy() },
            "cam_from_lidar": cam.cam_from_lidar.as_ref().map(rigid_to_rows),
        },
    }))
}

fn calib_report(calib: &Calibration) -> Value {
    let cams: Vec<Value> = calib
        .cameras
        .iter()
        .map(|c| {
            json!({
                "name": c.name, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
                "image_size": c.image_size, "cam_from_lidar": c.cam_from_lidar.as_ref().map(rigid_to_rows),
            })
        })
        .collect();
    json!({ "path": path_json(&calib.source), "kind": "calibration", "format": calib.kind, "cameras": cams })
}

fn fmt_rows(v: &Value) -> String {
    v.as_array()
        .map(|rows| {
            rows.iter()
                .take(3)
                .map(|r| {
                    let nums: Vec<String> = r
                        .as_array()
                        .unwrap_or(&vec![])
                        .iter()
                        .map(|x| format!("{:9.5}", x.as_f64().unwrap_or(f64::NAN)))
                        .collect();
                    format!("      [{}]", nums.join(" "))
                })
                .collect::<Vec<_>>()
                .join("\n")
        })
        .unwrap_or_else(|| "      none".into())
}

/// Appends a formatted line to a String (writing to a String cannot fail).
macro_rules! line {
    ($out:expr, $($arg:tt)*) => {{
        use std::fmt::Write as _;
        let _ = writeln!($out, $($arg)*);
    }};
}

fn text_report(r: &Value) -> String {
    let mut out = String::new();
    let s = |k: &str| r[k].as_str().map(str::to_string).unwrap_or_else(|| r[k].to_string());
    match r["kind"].as_str() {
        Some("cloud") => {
            line!(out, "{}: cloud, {}", s("path"), s("format"));
            line!(out, "  points:    {}", r["points"]);
            line!(out, "  bounds:    min {}  max {}", r["bounds_min"], r["bounds_max"]);
            line!(out, "  intensity: {}", r["intensity_range"]);
        }
        Some("image") => line!(out, "{}: image, {} x {}", s("path"), r["width"], r["height"]),
        Some("calibration") => {
            line!(out, "{}: calibration ({})", s("path"), s("format"));
            for c in r["cameras"].as_array().into_iter().flatten() {
                line!(
                    out,
                    "  camera {}: fx {:.3} fy {:.3} cx {:.3} cy {:.3}{}",
                    c["name"].as_str().unwrap_or(""),
                    c["fx"].as_f64().unwrap_or(0.0),
                    c["fy"].as_f64().unwrap_or(0.0),
                    c["cx"].as_f64().unwrap_or(0.0),
                    c["cy"].as_f64().unwrap_or(0.0),
                    c["image_size"]
                        .as_array()
                        .map(|s| format!(", image {} x {}", s[0], s[1]))
                        .unwrap_or_default()
                );
                line!(out, "    cam_from_lidar:\n{}", fmt_rows(&c["cam_from_lidar"]));
            }
        }
        Some("dataset") => {
            line!(out, "{}: {} dataset, {} frames", s("path"), s("layout_name"), r["frames"]);
            for q in r["sequences"].as_array().into_iter().flatten() {
                line!(out, "  {}: {} frames", q["name"].as_str().unwrap_or(""), q["frames"]);
            }
            let f = &r["first_frame"];
            line!(
                out,
                "  first frame {} (camera {}): image {} x {}",
                f["name"].as_str().unwrap_or(""),
                f["camera"].as_str().unwrap_or(""),
                f["image_size"][0],
                f["image_size"][1]
            );
            let k = &f["intrinsics"];
            line!(
                out,
                "    intrinsics: fx {:.3} fy {:.3} cx {:.3} cy {:.3}",
                k["fx"].as_f64().unwrap_or(0.0),
                k["fy"].as_f64().unwrap_or(0.0),
                k["cx"].as_f64().unwrap_or(0.0),
                k["cy"].as_f64().unwrap_or(0.0)
            );
            line!(out, "    cam_from_lidar:\n{}", fmt_rows(&f["cam_from_lidar"]));
        }
        Some("recording") => out = crate::cmd_bag_inspect::text(r),
        _ => line!(out, "{r}"),
    }
    out
}
