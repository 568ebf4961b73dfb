//! Options as JSON objects: the trainer's configs and the ONNX model's metadata carry the pair
//! protocol's and the geometry plan's options this way (`vp2p.pair_options`,
//! `vp2p.plan_options`). One conversion for every reader: the defaults overlaid with the given
//! keys; an unknown key, a value of the wrong type or an invalid size is an error.
//!
//! The matcher's settings, [`MatchOptions`], are defined here too (and re-exported by
//! [`crate::matcher`]): a model's metadata carries them, so the model's contract
//! ([`crate::network::ModelContract`]) holds them, and the network sits below the matcher in the
//! data path.

use serde_json::{Map, Value};

use crate::error::{Error, Result};
use crate::pairs::augment::AUGMENT_KEYS;
use crate::pairs::PairOptions;
use crate::plan::PlanOptions;

/// How the kept pixels and points are capped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Selection {
    /// The highest overlap scores.
    TopScore,
    /// The published code: the first in raster / point order.
    FirstInOrder,
}

/// Matcher settings ([`crate::matcher`], which re-exports them); the defaults are the published
/// inference settings except `min_kept` and `dual_softmax`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MatchOptions {
    pub score_threshold: f32,
    pub max_pixels: usize,
    pub max_points: usize,
    pub selection: Selection,
    /// Keep only mutual best matches.
    pub mutual: bool,
    /// When fewer than this many pixels (points) pass the threshold, keep this many of the
    /// highest scores instead (capped as above), so a frame whose overlap scores are all low
    /// still gets correspondences for RANSAC to judge; 0 keeps the published behaviour.
    #[serde(default)]
    pub min_kept: usize,
    /// Dual-softmax matching at this temperature ([`crate::matcher::dual_softmax`]); `None`: the
    /// plain arg-max of the similarity (the published matcher). Default 0.1.
    #[serde(default)]
    pub dual_softmax: Option<f32>,
}

impl Default for MatchOptions {
    fn default() -> Self {
        Self {
            score_threshold: 0.95,
            max_pixels: 2800,
            max_points: 8500,
            selection: Selection::TopScore,
            mutual: false,
            min_kept: 256,
            dual_softmax: Some(0.1),
        }
    }
}

fn invalid(what: String) -> Error {
    Error::InvalidInput { what }
}

/// Parses `text` as a JSON object (`None`: the empty object).
pub fn json_object(text: Option<&str>, what: &str) -> Result<Map<String, Value>> {
    match text {
        None => Ok(Map::new()),
        Some(t) => match serde_json::from_str::<Value>(t) {
            Ok(Value::Object(m)) => Ok(m),
            Ok(_) => Err(invalid(format!("{what} must be a JSON object"))),
            Err(e) => Err(invalid(format!("{what}: {e}"))),
        },
    }
}

/// [`PlanOptions`]: the defaults overlaid with the keys of `given`.
pub fn plan_options_from_json(given: &Map<String, Value>) -> Result<PlanOptions> {
    let mut base = match serde_json::to_value(PlanOptions::default()) {
        Ok(Value::Object(m)) => m,
        _ => unreachable!("PlanOptions serialises to an object"),
    };
    for (k, v) in given {
        if !base.contains_key(k) {
            let known: Vec<&String> = base.keys().collect();
            return Err(invalid(format!("unknown plan option '{k}' (known: {known:?})")));
        }
        base.insert(k.clone(), v.clone());
    }
    let o: PlanOptions = serde_json::from_value(Value::Object(base))
        .map_err(|e| invalid(format!("plan options: {e}")))?;
    o.check()?;
    Ok(o)
}

/// The most points a pair may hold ([`PairOptions::num_points`]).
pub const MAX_PAIR_POINTS: usize = 1 << 22;

/// [`PairOptions`]: the defaults overlaid with the keys of `given`.
pub fn pair_options_from_json(given: &Map<String, Value>) -> Result<PairOptions> {
    let mut o = PairOptions::default();
    for (k, v) in given {
        let num =
            || v.as_f64().ok_or_else(|| invalid(format!("pair option '{k}' must be a number")));
        let int = || {
            v.as_u64()
                .ok_or_else(|| invalid(format!("pair option '{k}' must be a non-negative integer")))
        };
        match k.as_str() {
            "voxel_size_m" => o.voxel_size_m = num()? as f32,
            "normal_radius_m" => o.normal_radius_m = num()? as f32,
            "normal_max_neighbors" => o.normal_max_neighbors = int()? as usize,
            "num_points" => o.num_points = int()? as usize,
            "resize_scale" => o.resize_scale = num()?,
            "focal_px" => o.focal_px = num()?,
            "crop_height" => o.crop_height = int()? as u32,
            "crop_width" => o.crop_width = int()? as u32,
            "grid_stride" => o.grid_stride = int()? as u32,
            "max_yaw_rad" => o.max_yaw_rad = num()?,
            "max_translation_m" => o.max_translation_m = num()?,
            "jitter_spread" => o.jitter_spread = num()? as f32,
            "jitter_hue" => o.jitter_hue = num()? as f32,
            "train_tilt_rad" => o.train_tilt_rad = num()?,
            "train_height_m" => o.train_height_m = num()?,
            _ if k.starts_with("aug_") => {
                if !o.augment.set(k, num()?)? {
                    return Err(invalid(format!(
                        "unknown pair option '{k}' (augmentations: {})",
                        AUGMENT_KEYS.join(", ")
                    )));
                }
            }
            _ => return Err(invalid(format!("unknown pair option '{k}'"))),
        }
    }
    if o.num_points == 0 || o.crop_width == 0 || o.crop_height == 0 || o.grid_stride == 0 {
        return Err(invalid(
            "pair options: num_points, crop sizes and grid_stride must be positive".into(),
        ));
    }
    // Bounds far beyond any network's, so that nothing sized by them exhausts memory.
    if o.num_points > MAX_PAIR_POINTS
        || o.crop_width > 16_384
        || o.crop_height > 16_384
        || o.grid_stride > 64
        || o.normal_max_neighbors > 1_024
    {
        return Err(invalid(format!(
            "pair options: num_points {} (at most {MAX_PAIR_POINTS}), crop {}x{} (at most 16384 a side), grid_stride {} (at most 64) or normal_max_neighbors {} (at most 1024) out of range",
            o.num_points, o.crop_width, o.crop_height, o.grid_stride, o.normal_max_neighbors
        )));
    }
    if !(o.resize_scale.is_finite() && o.resize_scale > 0.0) {
        return Err(invalid(format!(
            "pair options: resize_scale {} must be finite and positive",
            o.resize_scale
        )));
    }
    if !(o.focal_px.is_finite() && (0.0..=1e6).contains(&o.focal_px)) {
        return Err(invalid(format!(
            "pair options: focal_px {} must be 0 (off) or a focal length in pixels (at most 1e6)",
            o.focal_px
        )));
    }
    Ok(o)
}

/// Every field of `o` as a JSON object (f32 fields widened to f64, as the trainer stores them).
pub fn pair_options_to_json(o: &PairOptions) -> Value {
    let mut v = serde_json::json!({
        "voxel_size_m": o.voxel_size_m, "normal_radius_m": o.normal_radius_m,
        "normal_max_neighbors": o.normal_max_neighbors, "num_points": o.num_points,
        "resize_scale": o.resize_scale, "crop_height": o.crop_height, "crop_width": o.crop_width,
        "grid_stride": o.grid_stride, "max_yaw_rad": o.max_yaw_rad, "max_translation_m": o.max_translation_m,
        "jitter_spread": o.jitter_spread, "jitter_hue": o.jitter_hue,
        "train_tilt_rad": o.train_tilt_rad, "train_height_m": o.train_height_m,
    });
    // The augmentations and the focal length only where one is on: a model trained without
    // any records the published protocol's keys alone, as before.
    if let Value::Object(m) = &mut v {
        if o.focal_px > 0.0 {
            m.insert("focal_px".into(), o.focal_px.into());
        }
        for k in AUGMENT_KEYS {
            let x = o.augment.get(k).unwrap_or(0.0);
            if x != 0.0 {
                m.insert(k.to_string(), serde_json::json!(x));
            }
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absurd_sizes_are_refused_before_anything_is_sized_by_them() {
        // Found by fuzzing the model contract: a model's metadata announcing 5e12 plan levels
        // made the check reserve memory for every level's inputs (out of memory); 40 levels
        // would overflow the voxel sizes' 2^l.
        for (text, what) in [
            (r#"{"voxel_size_m":0.05,"levels":5000149011612}"#, "levels 5000149011612"),
            (r#"{"levels":40,"trilinear_levels":[0]}"#, "levels 40"),
            (r#"{"sa1_centers":100000000}"#, "sa1_centers 100000000"),
            (r#"{"attention_neighbors":0}"#, "attention_neighbors 0"),
            (r#"{"trilinear_levels":[0,1,2,3,4,0,1,2,3,4,0,1,2,3,4,0,1]}"#, "17 trilinear levels"),
            (r#"{"sa2_radius_m":-1.0}"#, "sa2_radius_m -1"),
        ] {
            let e = plan_options_from_json(&json_object(Some(text), "plan").unwrap())
                .unwrap_err()
                .to_string();
            assert!(e.contains(what) && e.contains("plan options: "), "{text}: {e}");
        }
        for text in [
            r#"{"num_points": 1000000000000}"#,
            r#"{"crop_width": 100000}"#,
            r#"{"grid_stride": 4096}"#,
            r#"{"normal_max_neighbors": 1000000}"#,
        ] {
            let e = pair_options_from_json(&json_object(Some(text), "pair").unwrap())
                .unwrap_err()
                .to_string();
            assert!(e.contains("out of range"), "{text}: {e}");
        }
        assert!(PlanOptions::default().check().is_ok());
    }

    #[test]
    fn roundtrip_and_unknown_keys() {
        let o = PairOptions { num_points: 4096, crop_width: 320, ..Default::default() };
        let Value::Object(m) = pair_options_to_json(&o) else { panic!("an object") };
        assert_eq!(pair_options_from_json(&m).unwrap(), o);
        let bad = json_object(Some(r#"{"num_pointz": 3}"#), "pair").unwrap();
        assert!(pair_options_from_json(&bad).unwrap_err().to_string().contains("num_pointz"));
        let plan =
            json_object(Some(r#"{"levels": 3, "trilinear_levels": [0, 1, 2]}"#), "plan").unwrap();
        let p = plan_options_from_json(&plan).unwrap();
        assert_eq!((p.levels, p.sa1_centers), (3, 1024));
        assert!(plan_options_from_json(&json_object(Some(r#"{"levelz": 3}"#), "plan").unwrap())
            .is_err());
        assert!(json_object(Some("[1]"), "plan").is_err());
    }

    #[test]
    fn the_focal_length_is_recorded_only_when_on_and_checked() {
        let off = PairOptions::default();
        let on = PairOptions { focal_px: 721.5377 / 2.0, ..Default::default() };
        let json = pair_options_to_json(&on);
        assert_eq!(json["focal_px"], 721.5377 / 2.0);
        assert!(pair_options_to_json(&off).get("focal_px").is_none());
        assert_eq!(pair_options_from_json(json.as_object().unwrap()).unwrap(), on);
        let mut bad = json.as_object().unwrap().clone();
        bad.insert("focal_px".into(), (-3.0).into());
        let e = pair_options_from_json(&bad).unwrap_err().to_string();
        assert!(e.contains("focal_px -3"), "{e}");
    }
}
