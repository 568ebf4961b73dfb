//! Calibrations that carry lens distortion, read as a [`LensCamera`]:
//!
//! | format | file | read |
//! |---|---|---|
//! | ROS `camera_calibration` YAML | `image_width`, `image_height`, `camera_matrix: {rows, cols, data}`, `distortion_model`, `distortion_coefficients: {data}` | `K`, `D`, model, size |
//! | OpenCV FileStorage YAML | `%YAML:1.0`, `camera_matrix` (or `K`): `!!opencv-matrix` with `data: [...]`, `distortion_coefficients` (or `D`), optional `image_width`/`image_height`, `distortion_model` | the same |
//! | JSON intrinsics | `K` (or `camera_matrix`, `intrinsics`): 3x3 rows or 9 numbers; `dist` (or `D`, `distortion_coefficients`); optional `distortion_model`, `width`/`height` (or `image_width`/`image_height`, `image_size`) | the same |
//! | any other calibration [`Calibration::read`] takes | | its default camera, no distortion |
//!
//! A YAML model name is required only to tell a fisheye: without one, 4 or 5 coefficients are
//! `plumb_bob`. A file without the image size takes the image's.

use std::path::Path;

use serde_json::Value;

use super::calib::Calibration;
use super::distortion::{pinhole_from_k, Distortion, LensCamera};
use super::file::{read_text, Limits};
use super::text::parse_json_strict;
use crate::error::{Error, Result};

/// Reads the camera of any calibration file, with its distortion where the format has one.
pub fn read_lens_camera(path: &Path) -> Result<LensCamera> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("").to_ascii_lowercase();
    if path.is_file() && (name.ends_with(".yaml") || name.ends_with(".yml")) {
        let text = read_text(path, Limits::DEFAULT.max_text_bytes, "a calibration")?;
        return from_yaml(&text).map_err(|e| Error::calib(path, e));
    }
    if path.is_file() && name.ends_with(".json") {
        let text = read_text(path, Limits::DEFAULT.max_text_bytes, "a calibration")?;
        let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
        if let Ok(v) = parse_json_strict(text) {
            if ["K", "camera_matrix", "intrinsics"].iter().any(|k| v.get(k).is_some()) {
                return from_json(&v).map_err(|e| Error::calib(path, e));
            }
        }
    }
    let calib = Calibration::read(path)?;
    let cam = calib.camera(calib.default_camera()).or_else(|e| calib.cameras.first().ok_or(e))?;
    Ok(LensCamera {
        fx: cam.fx,
        fy: cam.fy,
        cx: cam.cx,
        cy: cam.cy,
        image_size: cam.image_size,
        distortion: Distortion::None,
    })
}

fn image_size(w: Option<f64>, h: Option<f64>) -> std::result::Result<Option<(u32, u32)>, String> {
    match (w, h) {
        (None, None) => Ok(None),
        (Some(w), Some(h))
            if w >= 1.0
                && h >= 1.0
                && w <= 1e6
                && h <= 1e6
                && w.fract() == 0.0
                && h.fract() == 0.0 =>
        {
            Ok(Some((w as u32, h as u32)))
        }
        (w, h) => Err(format!("image size {w:?} x {h:?} is not two whole numbers of pixels")),
    }
}

fn camera(
    k: &[f64],
    d: &[f64],
    model: &str,
    size: Option<(u32, u32)>,
) -> std::result::Result<LensCamera, String> {
    let k: [f64; 9] = k.try_into().map_err(|_| format!("K has {} numbers, not 9", k.len()))?;
    let [fx, fy, cx, cy] = pinhole_from_k(&k)?;
    let model = if model.is_empty() && d.len() == 4 { "plumb_bob" } else { model };
    Ok(LensCamera {
        fx,
        fy,
        cx,
        cy,
        image_size: size,
        distortion: Distortion::from_coefficients(model, d)?,
    })
}

/// The numbers of a JSON value: a number, a list, or a list of lists (rows).
fn numbers(v: &Value) -> Option<Vec<f64>> {
    match v {
        Value::Number(n) => Some(vec![n.as_f64()?]),
        Value::Array(a) => {
            let mut out = Vec::new();
            for x in a {
                out.extend(numbers(x)?);
            }
            Some(out)
        }
        Value::Object(o) => numbers(o.get("data")?),
        _ => None,
    }
}

fn from_json(v: &Value) -> std::result::Result<LensCamera, String> {
    let first = |keys: &[&str]| keys.iter().find_map(|k| v.get(*k));
    let k = first(&["K", "camera_matrix", "intrinsics"]).expect("checked by the caller");
    let k = numbers(k).ok_or("K: expected 3x3 rows or 9 numbers")?;
    let d = match first(&["dist", "D", "distortion_coefficients", "distortion"]) {
        Some(d) => numbers(d).ok_or("dist: expected a list of numbers")?,
        None => Vec::new(),
    };
    let model = first(&["distortion_model", "model"]).and_then(Value::as_str).unwrap_or("");
    let num = |keys: &[&str]| first(keys).and_then(Value::as_f64);
    let (w, h) = match first(&["image_size", "resolution"]).and_then(numbers) {
        Some(s) if s.len() == 2 => (Some(s[0]), Some(s[1])),
        _ => (num(&["width", "image_width"]), num(&["height", "image_height"])),
    };
    camera(&k, &d, model, image_size(w, h)?)
}

/// The YAML key `key` at any indentation: the text after `key:` to the end of its block (the
/// next line indented no more than the key's), for the few keys a calibration has.
fn yaml_block<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    let mut offset = 0;
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    for (i, line) in lines.iter().enumerate() {
        let trimmed = line.trim_start();
        let indent = line.len() - trimmed.len();
        if let Some(rest) = trimmed.strip_prefix(key).and_then(|r| r.strip_prefix(':')) {
            let start = offset + indent + key.len() + 1;
            let mut end = offset + line.len();
            for next in &lines[i + 1..] {
                let t = next.trim_start();
                let ind = next.len() - t.len();
                if !t.trim().is_empty() && ind <= indent && !t.starts_with(']') {
                    break;
                }
                end += next.len();
            }
            let _ = rest;
            return Some(&text[start..end]);
        }
        offset += line.len();
    }
    None
}

/// The numbers of a YAML block: its `data: [...]` list when it has one, else its value.
fn yaml_numbers(block: &str) -> std::result::Result<Vec<f64>, String> {
    let body = match block.find("data:") {
        Some(i) => &block[i + 5..],
        None => block,
    };
    let body = body.trim();
    let inner = match (body.find('['), body.find(']')) {
        (Some(a), Some(b)) if a < b => &body[a + 1..b],
        _ => body.lines().next().unwrap_or(""),
    };
    inner
        .split([',', ' ', '\n', '\r', '\t'])
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse::<f64>().map_err(|_| format!("'{}' is not a number", s.trim())))
        .collect()
}

fn yaml_scalar(text: &str, key: &str) -> Option<String> {
    let block = yaml_block(text, key)?;
    let v = block.lines().next()?.trim().trim_matches(['"', '\'']);
    (!v.is_empty()).then(|| v.to_string())
}

fn from_yaml(text: &str) -> std::result::Result<LensCamera, String> {
    let k_block = ["camera_matrix", "K", "cameraMatrix"]
        .iter()
        .find_map(|k| yaml_block(text, k))
        .ok_or("no camera_matrix (or K) in the YAML file")?;
    let k = yaml_numbers(k_block).map_err(|e| format!("camera_matrix: {e}"))?;
    let d = match ["distortion_coefficients", "D", "dist_coeffs", "distCoeffs"]
        .iter()
        .find_map(|k| yaml_block(text, k))
    {
        Some(b) => yaml_numbers(b).map_err(|e| format!("distortion_coefficients: {e}"))?,
        None => Vec::new(),
    };
    let model = yaml_scalar(text, "distortion_model").unwrap_or_default();
    let num = |key: &str| -> std::result::Result<Option<f64>, String> {
        yaml_scalar(text, key)
            .map(|v| v.parse::<f64>().map_err(|_| format!("{key}: '{v}' is not a number")))
            .transpose()
    };
    camera(&k, &d, &model, image_size(num("image_width")?, num("image_height")?)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_ros_camera_calibration_yaml() {
        let text = "image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [500.1, 0, 320.5, 0, 501.2, 240.25, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.28, 0.07, 0.0008, -0.0011, 0]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n";
        let c = from_yaml(text).unwrap();
        assert_eq!(
            (c.fx, c.fy, c.cx, c.cy, c.image_size),
            (500.1, 501.2, 320.5, 240.25, Some((640, 480)))
        );
        assert_eq!(
            c.distortion,
            Distortion::PlumbBob { k1: -0.28, k2: 0.07, p1: 0.0008, p2: -0.0011, k3: 0.0 }
        );
    }

    #[test]
    fn reads_opencv_filestorage_yaml_fisheye_over_lines() {
        let text = "%YAML:1.0\n---\nK: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 4.1e+02, 0., 6.4e+02,\n       0., 4.2e+02, 3.6e+02, 0., 0., 1. ]\nD: !!opencv-matrix\n   rows: 4\n   cols: 1\n   dt: d\n   data: [ -0.01, 0.002, -0.0003, 0.00004 ]\ndistortion_model: equidistant\n";
        let c = from_yaml(text).unwrap();
        assert_eq!((c.fx, c.fy, c.cx, c.cy, c.image_size), (410.0, 420.0, 640.0, 360.0, None));
        assert_eq!(
            c.distortion,
            Distortion::Equidistant { k1: -0.01, k2: 0.002, k3: -0.0003, k4: 0.00004 }
        );
    }

    #[test]
    fn reads_json_intrinsics_and_refuses_bad_ones() {
        let v = parse_json_strict(r#"{"K": [[700, 0, 600], [0, 700, 180], [0, 0, 1]], "dist": [[0.1, -0.05, 0, 0, 0.01]], "width": 1242, "height": 375}"#).unwrap();
        let c = from_json(&v).unwrap();
        assert_eq!((c.fx, c.cy, c.image_size), (700.0, 180.0, Some((1242, 375))));
        assert_eq!(c.distortion.name(), "plumb_bob");
        let v = parse_json_strict(r#"{"K": [700, 0, 600, 0, 700, 180, 0, 0, 1]}"#).unwrap();
        assert!(from_json(&v).unwrap().distortion.is_none());
        let v = parse_json_strict(r#"{"K": [700, 0, 600, 0, -700, 180, 0, 0, 1]}"#).unwrap();
        assert!(from_json(&v).unwrap_err().contains("positive definite"));
        let v = parse_json_strict(r#"{"K": [700, 0, 600]}"#).unwrap();
        assert!(from_json(&v).unwrap_err().contains("not 9"));
        assert!(from_yaml("camera_matrix:\n  data: [1, x]\n").unwrap_err().contains("'x'"));
        assert!(from_yaml("foo: 1\n").is_err());
    }
}
