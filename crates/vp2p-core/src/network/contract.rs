//! The export contract between the trainer and the runtime, checked when a model loads.
//!
//! **Contract** (`crates/vp2p-train-export/python/vp2p_train/export.py`):
//! - inputs, in this order: `image` f32 `[1 x 3 x H x W]` (RGB in [0, 1], `H x W` the pair
//!   protocol's crop), `point_features` f32 `[N x 7]` (x, y, z, intensity, normal), then every
//!   [`GeometryPlan`] array by name in [`GeometryPlan::arrays`] order (i64 indices, f32
//!   weights; ranks and fixed trailing sizes as [`plan_input_specs`] lists);
//! - outputs: `pixel_descriptors` f32 `[T x D]` (`T = H/stride * W/stride` cells, row-major),
//!   `pixel_scores` f32 `[T]`, `point_descriptors` f32 `[N x D]`, `point_scores` f32 `[N]`;
//! - metadata (strings): `vp2p.plan_version` (= [`PLAN_VERSION`]), `vp2p.pair_options` and
//!   `vp2p.plan_options` (JSON objects, read by [`crate::options`]; every size above follows
//!   from them), `vp2p.descriptor_dim`, `vp2p.inference` (the [`InferenceSettings`] the model
//!   was validated with, JSON) and optionally `vp2p.ground_plane` (`nx,ny,nz,d`: where the
//!   training pairs' camera sees the ground, [`crate::ground::GroundPlane`]; models exported
//!   without it are not levelled). Other keys (the training config, the git revision, the keys
//!   of older exports that restated the options) are not read. A model exported before
//!   `vp2p.inference` existed is refused with the command that rewrites its metadata
//!   (`vp2p-train retune MODEL --out NEW`).
//!
//! [`check_contract`] compares a model's signature and metadata with this and returns the
//! [`ModelContract`] (the options the model was trained with) or one [`Error::Model`] that names
//! the file and lists every difference. It needs no ONNX Runtime, so it is tested on its own.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use crate::error::{Error, Result};
use crate::ground::GroundPlane;
use crate::options::{json_object, pair_options_from_json, plan_options_from_json};
use crate::pairs::PairOptions;
use crate::plan::{GeometryPlan, PlanOptions, PLAN_VERSION};
use crate::settings::InferenceSettings;

/// Element type of a tensor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DType {
    F32,
    I64,
    /// Any other type, by ONNX Runtime's name.
    Other(String),
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DType::F32 => f.write_str("float32"),
            DType::I64 => f.write_str("int64"),
            DType::Other(s) => f.write_str(s),
        }
    }
}

/// One dimension of a declared tensor shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Dim {
    Fixed(u64),
    /// A dynamic dimension, by its symbol (empty when unnamed).
    Symbolic(String),
}

impl fmt::Display for Dim {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Dim::Fixed(n) => write!(f, "{n}"),
            Dim::Symbolic(s) if s.is_empty() => f.write_str("?"),
            Dim::Symbolic(s) => f.write_str(s),
        }
    }
}

/// A model input or output as declared in the graph.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorInfo {
    pub name: String,
    pub dtype: DType,
    pub shape: Vec<Dim>,
}

impl TensorInfo {
    /// The shape as `[a x b x ...]`.
    pub fn shape_text(&self) -> String {
        let dims: Vec<String> = self.shape.iter().map(|d| d.to_string()).collect();
        format!("[{}]", dims.join(" x "))
    }
}

/// What a plan input must look like: its type, rank and the sizes that are fixed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputSpec {
    pub name: String,
    pub dtype: DType,
    /// `None` for a dynamic dimension.
    pub dims: Vec<Option<u64>>,
}

/// The plan inputs of a model built for `opts`, in [`GeometryPlan::arrays`] order.
pub fn plan_input_specs(opts: &PlanOptions) -> Vec<InputSpec> {
    GeometryPlan::array_names(opts)
        .into_iter()
        .map(|name| {
            let suffix = |s: &str| name.ends_with(s);
            let dtype = if suffix("_weight") { DType::F32 } else { DType::I64 };
            let dims = if suffix("_neighbors") {
                vec![None, Some(27)]
            } else if suffix("_kmap_offsets") {
                vec![Some(28)]
            } else if suffix("_children")
                || suffix("_trilinear_index")
                || suffix("_trilinear_weight")
            {
                vec![None, Some(8)]
            } else if name == "sa1_groups" {
                vec![None, Some(opts.sa1_neighbors as u64)]
            } else if name == "sa2_groups" {
                vec![None, Some(opts.sa2_neighbors as u64)]
            } else if name == "attn1_knn" || name == "attn2_knn" {
                vec![None, Some(opts.attention_neighbors as u64)]
            } else if name.starts_with("fp") {
                vec![None, Some(3)]
            } else {
                vec![None]
            };
            InputSpec { name, dtype, dims }
        })
        .collect()
}

/// The output names, in order.
pub const OUTPUT_NAMES: [&str; 4] =
    ["pixel_descriptors", "pixel_scores", "point_descriptors", "point_scores"];

/// What a model that passed [`check_contract`] was trained with, and how to use it.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelContract {
    pub plan_version: u32,
    /// The pair protocol's options (point count, voxel size, resize, crop, grid stride).
    pub pair: PairOptions,
    /// The geometry plan's options.
    pub plan: PlanOptions,
    /// Descriptor size `D`.
    pub descriptor_dim: usize,
    /// What runs after the network: matcher, PnP, ground levelling (`vp2p.inference`).
    pub inference: InferenceSettings,
    /// The ground plane of the training pairs in their camera frame, when the export recorded it.
    pub ground_plane: Option<GroundPlane>,
}

impl ModelContract {
    /// The feature grid, `(width, height)` in cells.
    pub fn grid_size(&self) -> (u32, u32) {
        (
            self.pair.crop_width / self.pair.grid_stride,
            self.pair.crop_height / self.pair.grid_stride,
        )
    }
}

fn dims_text(dims: &[Option<u64>]) -> String {
    let d: Vec<String> =
        dims.iter().map(|d| d.map_or("?".to_string(), |n| n.to_string())).collect();
    format!("[{}]", d.join(" x "))
}

/// Whether a declared shape fits the expected one (rank equal, fixed sizes equal where both are
/// fixed).
fn shape_fits(got: &[Dim], want: &[Option<u64>]) -> bool {
    got.len() == want.len()
        && got.iter().zip(want).all(|(g, w)| match (g, w) {
            (Dim::Fixed(a), Some(b)) => a == b,
            _ => true,
        })
}

fn check_tensor(
    diffs: &mut Vec<String>,
    kind: &str,
    got: &TensorInfo,
    dtype: &DType,
    dims: &[Option<u64>],
) {
    if &got.dtype != dtype {
        diffs.push(format!("{kind} '{}' is {}, expected {dtype}", got.name, got.dtype));
    }
    if !shape_fits(&got.shape, dims) {
        diffs.push(format!(
            "{kind} '{}' has shape {}, expected {}",
            got.name,
            got.shape_text(),
            dims_text(dims)
        ));
    }
}

fn list_difference(diffs: &mut Vec<String>, kind: &str, got: &[&str], want: &[&str]) {
    let missing: Vec<&str> = want.iter().filter(|w| !got.contains(w)).copied().collect();
    let extra: Vec<&str> = got.iter().filter(|g| !want.contains(g)).copied().collect();
    if !missing.is_empty() {
        diffs.push(format!("missing {kind} {}", missing.join(", ")));
    }
    if !extra.is_empty() {
        diffs.push(format!("unexpected {kind} {}", extra.join(", ")));
    }
    if missing.is_empty() && extra.is_empty() && got != want {
        diffs.push(format!("{kind} are out of order (expected {})", want.join(", ")));
    }
}

/// Checks a model's inputs, outputs and metadata against the contract (module header).
/// `path` names the model in the error.
pub fn check_contract(
    path: &Path,
    inputs: &[TensorInfo],
    outputs: &[TensorInfo],
    metadata: &BTreeMap<String, String>,
) -> Result<ModelContract> {
    let fail = |what: String| Error::Model { path: path.to_path_buf(), what };
    let meta = |key: &str| {
        metadata.get(key).ok_or_else(|| {
            fail(format!(
                "metadata has no '{key}': not a vp2p model (export it with vp2p-train export)"
            ))
        })
    };
    let parse = |key: &str| -> Result<f64> {
        let v = meta(key)?;
        v.trim()
            .parse::<f64>()
            .map_err(|_| fail(format!("metadata '{key}' = {v:?} is not a number")))
    };

    // Version first: another plan layout makes every other comparison meaningless.
    let version = meta("vp2p.plan_version")?;
    let plan_version: u32 = version
        .trim()
        .parse()
        .map_err(|_| fail(format!("metadata 'vp2p.plan_version' = {version:?} is not a number")))?;
    if plan_version != PLAN_VERSION {
        return Err(fail(format!("the model was exported for plan version {plan_version}, this build uses plan version {PLAN_VERSION}")));
    }
    let options = |key: &str, what: &str| -> Result<serde_json::Map<String, serde_json::Value>> {
        json_object(Some(meta(key)?), what).map_err(|e| fail(format!("metadata '{key}': {e}")))
    };
    let pair = pair_options_from_json(&options("vp2p.pair_options", "pair options")?)
        .map_err(|e| fail(format!("metadata 'vp2p.pair_options': {e}")))?;
    let plan = plan_options_from_json(&options("vp2p.plan_options", "plan options")?)
        .map_err(|e| fail(format!("metadata 'vp2p.plan_options': {e}")))?;
    let descriptor_dim = parse("vp2p.descriptor_dim")?;
    let inference =
        match metadata.get("vp2p.inference") {
            None => return Err(fail(
                "metadata has no 'vp2p.inference' (the inference settings): exported by an older \
                 trainer; `vp2p-train retune MODEL --out NEW` writes them from its recorded config"
                    .into(),
            )),
            Some(text) => InferenceSettings::from_json(text)
                .map_err(|e| fail(format!("metadata 'vp2p.inference': {e}")))?,
        };
    let ground_plane = match metadata.get("vp2p.ground_plane") {
        None => None,
        Some(v) => Some(
            GroundPlane::parse_target(v, true)
                .map_err(|e| fail(format!("metadata 'vp2p.ground_plane' = {v:?}: {e}")))?,
        ),
    };
    let contract = ModelContract {
        plan_version,
        pair,
        plan,
        descriptor_dim: descriptor_dim as usize,
        inference,
        ground_plane,
    };

    let mut diffs = Vec::new();
    let (gw, gh) = contract.grid_size();
    let p = &contract.pair;
    if contract.descriptor_dim == 0 || descriptor_dim.fract() != 0.0 {
        diffs.push(format!(
            "metadata 'vp2p.descriptor_dim' = {descriptor_dim} is not a positive count"
        ));
    }

    // Inputs: names and order, then each one's type and shape.
    let specs = plan_input_specs(&contract.plan);
    let mut want_inputs = vec![
        InputSpec {
            name: "image".into(),
            dtype: DType::F32,
            dims: vec![Some(1), Some(3), Some(p.crop_height as u64), Some(p.crop_width as u64)],
        },
        InputSpec { name: "point_features".into(), dtype: DType::F32, dims: vec![None, Some(7)] },
    ];
    want_inputs.extend(specs);
    let got_names: Vec<&str> = inputs.iter().map(|i| i.name.as_str()).collect();
    let want_names: Vec<&str> = want_inputs.iter().map(|i| i.name.as_str()).collect();
    list_difference(&mut diffs, "inputs", &got_names, &want_names);
    for w in &want_inputs {
        if let Some(g) = inputs.iter().find(|i| i.name == w.name) {
            check_tensor(&mut diffs, "input", g, &w.dtype, &w.dims);
        }
    }

    // Outputs.
    let got_out: Vec<&str> = outputs.iter().map(|o| o.name.as_str()).collect();
    list_difference(&mut diffs, "outputs", &got_out, &OUTPUT_NAMES);
    let d = Some(contract.descriptor_dim as u64);
    let cells = Some(gw as u64 * gh as u64);
    for (name, dims) in [
        ("pixel_descriptors", vec![cells, d]),
        ("pixel_scores", vec![cells]),
        ("point_descriptors", vec![None, d]),
        ("point_scores", vec![None]),
    ] {
        if let Some(g) = outputs.iter().find(|o| o.name == name) {
            check_tensor(&mut diffs, "output", g, &DType::F32, &dims);
        }
    }
    if diffs.is_empty() {
        Ok(contract)
    } else {
        Err(fail(format!("does not fit this build's model contract: {}", diffs.join("; "))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::options::pair_options_to_json;
    use crate::plan::ArrayData;

    /// A signature and metadata that fit the contract for `plan` and `pair`.
    pub(crate) fn good_model(
        pair: &PairOptions,
        plan: &PlanOptions,
    ) -> (Vec<TensorInfo>, Vec<TensorInfo>, BTreeMap<String, String>) {
        let sym = |s: &str| Dim::Symbolic(s.into());
        let spec = |s: &InputSpec| TensorInfo {
            name: s.name.clone(),
            dtype: s.dtype.clone(),
            shape: s.dims.iter().map(|d| d.map_or(sym("n"), Dim::Fixed)).collect(),
        };
        let mut inputs = vec![
            TensorInfo {
                name: "image".into(),
                dtype: DType::F32,
                shape: [1, 3, pair.crop_height as u64, pair.crop_width as u64]
                    .map(Dim::Fixed)
                    .to_vec(),
            },
            TensorInfo {
                name: "point_features".into(),
                dtype: DType::F32,
                shape: vec![sym("num_points"), Dim::Fixed(7)],
            },
        ];
        inputs.extend(plan_input_specs(plan).iter().map(spec));
        let cells =
            (pair.crop_width / pair.grid_stride * (pair.crop_height / pair.grid_stride)) as u64;
        let t = |name: &str, shape: Vec<Dim>| TensorInfo {
            name: name.into(),
            dtype: DType::F32,
            shape,
        };
        let outputs = vec![
            t("pixel_descriptors", vec![Dim::Fixed(cells), Dim::Fixed(32)]),
            t("pixel_scores", vec![Dim::Fixed(cells)]),
            t("point_descriptors", vec![sym("num_points"), sym("")]),
            t("point_scores", vec![sym("num_points")]),
        ];
        let mut m = BTreeMap::new();
        for (k, v) in [
            ("vp2p.plan_version", PLAN_VERSION.to_string()),
            ("vp2p.pair_options", pair_options_to_json(pair).to_string()),
            ("vp2p.plan_options", serde_json::to_string(plan).unwrap()),
            ("vp2p.descriptor_dim", "32".into()),
            ("vp2p.inference", InferenceSettings::default().to_json().to_string()),
        ] {
            m.insert(k.to_string(), v);
        }
        (inputs, outputs, m)
    }

    fn tiny_plan() -> PlanOptions {
        PlanOptions {
            voxel_size_m: 0.4,
            levels: 3,
            trilinear_levels: vec![0, 1, 2],
            sa1_centers: 256,
            sa1_neighbors: 16,
            sa2_centers: 64,
            sa2_neighbors: 16,
            attention_neighbors: 8,
            ..Default::default()
        }
    }

    #[test]
    fn specs_match_a_built_plan() {
        let mut rng = crate::rng::Rng::new(1);
        let pts: Vec<[f32; 3]> = (0..2000)
            .map(|_| {
                [
                    rng.uniform_in(-20.0, 20.0) as f32,
                    rng.uniform_in(-2.0, 2.0) as f32,
                    rng.uniform_in(-20.0, 20.0) as f32,
                ]
            })
            .collect();
        for opts in [tiny_plan(), PlanOptions::default()] {
            let plan = crate::plan::build_plan(&pts, &opts).unwrap();
            let specs = plan_input_specs(&opts);
            let arrays = plan.arrays();
            assert_eq!(specs.len(), arrays.len());
            for (s, a) in specs.iter().zip(&arrays) {
                assert_eq!(s.name, a.name);
                let dtype = match a.data {
                    ArrayData::I64(_) => DType::I64,
                    ArrayData::F32(_) => DType::F32,
                };
                assert_eq!(s.dtype, dtype, "{}", s.name);
                assert_eq!(s.dims.len(), a.shape.len(), "{}", s.name);
                for (d, &n) in s.dims.iter().zip(&a.shape) {
                    if let Some(d) = d {
                        assert_eq!(*d, n as u64, "{}", s.name);
                    }
                }
            }
        }
    }

    #[test]
    fn model_metadata_out_of_the_flags_ranges_is_refused_naming_the_key() {
        let (i, o, m) =
            good_model(&PairOptions { num_points: 4096, ..Default::default() }, &tiny_plan());
        let refused = |key: &str, value: &str, what: &str| {
            let mut bad = m.clone();
            bad.insert(key.into(), value.into());
            let e = check_contract(Path::new("m.onnx"), &i, &o, &bad).unwrap_err().to_string();
            assert!(e.starts_with("m.onnx: metadata") && e.contains(what), "{key} = {value}: {e}");
        };
        // The recorded settings: the ranges of --score-threshold, the caps and the threshold.
        let settings = |change: &dyn Fn(&mut InferenceSettings)| {
            let mut s = InferenceSettings::default();
            change(&mut s);
            s.to_json().to_string()
        };
        refused("vp2p.inference", &settings(&|s| s.matcher.score_threshold = f32::NAN), "f64");
        for t in [9.95, -0.95] {
            refused(
                "vp2p.inference",
                &settings(&|s| s.matcher.score_threshold = t),
                "score_threshold",
            );
        }
        refused("vp2p.inference", &settings(&|s| s.matcher.max_pixels = 0), "caps 0 pixels");
        refused("vp2p.inference", &settings(&|s| s.pnp.threshold_px = 1e30), "threshold");
        refused(
            "vp2p.inference",
            &settings(&|s| s.pnp.max_iterations = usize::MAX),
            "pnp.max_iterations",
        );
        // A ground plane below the camera's origin (D < 0), or of no height.
        refused("vp2p.ground_plane", "0,1,0,-1.65", "vp2p.ground_plane");
        refused("vp2p.ground_plane", "0,1,0,0", "height D");
    }

    #[test]
    fn a_fitting_model_passes_and_yields_its_options() {
        let pair = PairOptions { num_points: 4096, ..Default::default() };
        let (i, o, m) = good_model(&pair, &tiny_plan());
        let c = check_contract(Path::new("m.onnx"), &i, &o, &m).unwrap();
        assert_eq!(c.pair, pair);
        assert_eq!(c.plan, tiny_plan());
        assert_eq!((c.descriptor_dim, c.grid_size()), (32, (128, 40)));
        assert_eq!(c.inference, InferenceSettings::default());
        assert_eq!(c.ground_plane, None);
        // The recorded settings are read as they are; keys that older exports wrote beside
        // them (restating a part) are not read.
        let mut recorded = InferenceSettings::published(c.inference.ground.clone());
        recorded.pnp.refine = true;
        recorded.matcher.max_points = 4000;
        let mut m3 = m.clone();
        m3.insert("vp2p.inference".into(), recorded.to_json().to_string());
        m3.insert("vp2p.max_points".into(), "8500".into());
        m3.insert("vp2p.num_points".into(), "1234".into());
        let c3 = check_contract(Path::new("m.onnx"), &i, &o, &m3).unwrap();
        assert_eq!(c3.inference, recorded);
        m3.remove("vp2p.inference");
        let e = check_contract(Path::new("m.onnx"), &i, &o, &m3).unwrap_err().to_string();
        assert!(
            e.starts_with("m.onnx: metadata has no 'vp2p.inference'")
                && e.contains("vp2p-train retune"),
            "{e}"
        );
        m3.insert("vp2p.inference".into(), r#"{"matcher": {}}"#.into());
        let e = check_contract(Path::new("m.onnx"), &i, &o, &m3).unwrap_err().to_string();
        assert!(
            e.starts_with("m.onnx: metadata 'vp2p.inference': ")
                && e.contains("missing field `kind`"),
            "{e}"
        );
        // The optional training ground plane.
        let mut m2 = m.clone();
        m2.insert("vp2p.ground_plane".into(), "0.0,0.6,0.8,1.65".into());
        let c = check_contract(Path::new("m.onnx"), &i, &o, &m2).unwrap();
        assert_eq!(c.ground_plane, Some(GroundPlane { normal: [0.0, 0.6, 0.8], offset_m: 1.65 }));
        for bad in ["0,1,0", "0,2,0,1.6", "0,-1,0,1.6", "a,b,c,d"] {
            m2.insert("vp2p.ground_plane".into(), bad.into());
            let e = check_contract(Path::new("m.onnx"), &i, &o, &m2).unwrap_err().to_string();
            assert!(e.starts_with("m.onnx: ") && e.contains("vp2p.ground_plane"), "{bad}: {e}");
        }
    }

    #[test]
    fn mismatches_name_the_file_and_the_difference() {
        let pair = PairOptions::default();
        let check = |i: &[TensorInfo], o: &[TensorInfo], m: &BTreeMap<String, String>| {
            check_contract(Path::new("bad.onnx"), i, o, m).unwrap_err().to_string()
        };
        let (i, o, m) = good_model(&pair, &tiny_plan());

        let mut m2 = m.clone();
        m2.insert("vp2p.plan_version".into(), "7".into());
        let e = check(&i, &o, &m2);
        assert!(e.starts_with("bad.onnx: ") && e.contains("plan version 7"), "{e}");

        let mut i2 = i.clone();
        i2.remove(5);
        let e = check(&i2, &o, &m);
        assert!(e.contains("missing inputs v0_neighbors"), "{e}");

        let mut i3 = i.clone();
        i3[0].shape[3] = Dim::Fixed(320);
        i3[1].dtype = DType::Other("float64".into());
        let e = check(&i3, &o, &m);
        assert!(
            e.contains("input 'image' has shape [1 x 3 x 160 x 320], expected [1 x 3 x 160 x 512]"),
            "{e}"
        );
        assert!(e.contains("input 'point_features' is float64, expected float32"), "{e}");

        // The plan options say 3 levels; a model with the default plan's inputs does not fit.
        let (i4, _, _) = good_model(&pair, &PlanOptions::default());
        let e = check(&i4, &o, &m);
        assert!(e.contains("unexpected inputs v3_point_index"), "{e}");

        let mut m5 = m.clone();
        m5.remove("vp2p.descriptor_dim");
        assert!(check(&i, &o, &m5).contains("no 'vp2p.descriptor_dim'"));

        let mut o2 = o.clone();
        o2[0].shape[1] = Dim::Fixed(64);
        o2.swap(2, 3);
        let e = check(&i, &o2, &m);
        assert!(
            e.contains("output 'pixel_descriptors' has shape [5120 x 64], expected [5120 x 32]")
                && e.contains("outputs are out of order"),
            "{e}"
        );

        let mut m6 = m.clone();
        m6.insert("vp2p.pair_options".into(), r#"{"crop_widht": 3}"#.into());
        assert!(check(&i, &o, &m6).contains("unknown pair option 'crop_widht'"));
        assert!(check(&i, &o, &BTreeMap::new()).contains("not a vp2p model"));
    }
}
