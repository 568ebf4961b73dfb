//! The network module through ONNX Runtime: models that break the contract are refused with an
//! error naming the file; the default model loads, runs with the documented shapes and gives
//! the same outputs twice. Needs ONNX Runtime (`make ort`): without it these tests say so and
//! pass, unless `VP2P_REQUIRE_ORT=1` (set by `make test`). The default model is
//! `models/vp2p-small.onnx` (or `VP2P_TEST_MODEL`); tests that need it skip when it is absent.

use std::path::{Path, PathBuf};

use vp2p_core::network::contract::plan_input_specs;
use vp2p_core::network::onnx_writer::identity_model;
use vp2p_core::network::{DType, Dim, Model, ModelOptions};
use vp2p_core::options::pair_options_to_json;
use vp2p_core::pairs::PairOptions;
use vp2p_core::plan::{build_plan, PlanOptions, PLAN_VERSION};

#[path = "../../../tests/common/runtime.rs"]
mod runtime_check;
use runtime_check::have_runtime;

fn default_model() -> Option<PathBuf> {
    runtime_check::test_model(env!("CARGO_MANIFEST_DIR"))
}

fn metadata(pair: &PairOptions, plan: &PlanOptions, version: u32) -> Vec<(String, String)> {
    vec![
        ("vp2p.plan_version".into(), version.to_string()),
        ("vp2p.pair_options".into(), pair_options_to_json(pair).to_string()),
        ("vp2p.plan_options".into(), serde_json::to_string(plan).unwrap()),
        ("vp2p.descriptor_dim".into(), "16".into()),
        ("vp2p.inference".into(), {
            let mut s = vp2p_core::settings::InferenceSettings::default();
            (s.matcher.score_threshold, s.matcher.max_pixels, s.matcher.max_points) =
                (0.9, 100, 100);
            s.to_json().to_string()
        }),
    ]
}

#[test]
fn models_that_break_the_contract_are_refused_naming_the_file() {
    if !have_runtime() {
        return;
    }
    let name = Path::new("models/wrong.onnx");
    let md = metadata(&PairOptions::default(), &PlanOptions::default(), PLAN_VERSION);
    let md: Vec<(&str, &str)> = md.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    // A valid ONNX graph with other inputs and outputs.
    let x = identity_model(&[("x", DType::F32, vec![Dim::Fixed(1)])], &[("y", 0)], &md);
    let e = Model::from_bytes(&x, name).unwrap_err().to_string();
    assert!(e.starts_with("models/wrong.onnx: does not fit"), "{e}");
    assert!(
        e.contains("missing inputs image, point_features, v0_point_index")
            && e.contains("unexpected inputs x"),
        "{e}"
    );
    assert!(e.contains("missing outputs pixel_descriptors") && !e.contains('\n'), "{e}");

    // The right inputs (an f64 image), no metadata.
    let opts = PlanOptions::default();
    let mut inputs = vec![
        ("image", DType::Other("double".into()), [1, 3, 160, 512].map(Dim::Fixed).to_vec()),
        ("point_features", DType::F32, vec![Dim::Symbolic("n".into()), Dim::Fixed(7)]),
    ];
    let specs = plan_input_specs(&opts);
    for s in &specs {
        inputs.push((
            s.name.as_str(),
            s.dtype.clone(),
            s.dims.iter().map(|d| d.map_or(Dim::Symbolic("n".into()), Dim::Fixed)).collect(),
        ));
    }
    let outs = [
        ("pixel_descriptors", 1),
        ("pixel_scores", 2),
        ("point_descriptors", 1),
        ("point_scores", 2),
    ];
    let e = Model::from_bytes(&identity_model(&inputs, &outs, &[]), name).unwrap_err().to_string();
    assert!(e.contains("metadata has no 'vp2p.plan_version'"), "{e}");
    let old = metadata(&PairOptions::default(), &opts, PLAN_VERSION + 1);
    let old: Vec<(&str, &str)> = old.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    let e = Model::from_bytes(&identity_model(&inputs, &outs, &old), name).unwrap_err().to_string();
    assert!(e.contains(&format!("plan version {}", PLAN_VERSION + 1)), "{e}");
    let e = Model::from_bytes(&identity_model(&inputs, &outs, &md), name).unwrap_err().to_string();
    assert!(e.contains("input 'image' is f64, expected float32"), "{e}");
    assert!(
        e.contains("output 'pixel_descriptors' has shape [n x 7], expected [5120 x 16]"),
        "{e}"
    );

    // Not an ONNX file at all, a truncated one, a missing one.
    let e = Model::from_bytes(b"not a model", name).unwrap_err().to_string();
    assert!(e.starts_with("models/wrong.onnx: ONNX Runtime cannot load it"), "{e}");
    let e = Model::from_bytes(&x[..x.len() / 2], name).unwrap_err().to_string();
    assert!(e.starts_with("models/wrong.onnx: "), "{e}");
    let e = Model::load(Path::new("/nonexistent/m.onnx")).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/m.onnx: cannot read"), "{e}");
}

/// A street-like scene in the camera frame: a ground plane, two walls and posts.
fn scene(n: usize) -> Vec<[f32; 3]> {
    let mut rng = vp2p_core::rng::Rng::new(9);
    (0..n)
        .map(|i| {
            let (x, z) = (rng.uniform_in(-12.0, 12.0) as f32, rng.uniform_in(-30.0, 30.0) as f32);
            match i % 4 {
                0 | 1 => [x, 1.7, z],
                2 => [if x < 0.0 { -8.0 } else { 8.0 }, rng.uniform_in(-3.0, 1.7) as f32, z],
                _ => [
                    (i % 7) as f32 * 3.0 - 9.0,
                    rng.uniform_in(-2.0, 1.7) as f32,
                    (i % 5) as f32 * 5.0 + 3.0,
                ],
            }
        })
        .collect()
}

#[test]
fn the_default_model_runs_with_the_contract_shapes_deterministically() {
    if !have_runtime() {
        return;
    }
    let Some(path) = default_model() else { return };
    let model = Model::load_with(&path, &ModelOptions { threads: Some(2) }).unwrap();
    let c = model.contract().clone();
    assert_eq!(c.plan_version, PLAN_VERSION);
    assert!(model.info().runtime_library.to_string_lossy().contains("libonnxruntime.so"));
    let n = 3000;
    let pts = scene(n);
    let feats: Vec<f32> =
        pts.iter().flat_map(|p| [p[0], p[1], p[2], 0.3, 0.0, -1.0, 0.0]).collect();
    let plan = build_plan(&pts, &c.plan).unwrap();
    let img = image::RgbImage::from_fn(c.pair.crop_width, c.pair.crop_height, |x, y| {
        image::Rgb([(x % 256) as u8, (y * 3 % 256) as u8, 90])
    });
    let out = model.run(&img, &feats, &plan).unwrap();
    let (gw, gh) = c.grid_size();
    let d = c.descriptor_dim;
    assert_eq!(out.pixel_descriptors.len(), (gw * gh) as usize * d);
    assert_eq!((out.point_descriptors.len(), out.point_scores.len()), (n * d, n));
    assert!(out.point_scores.iter().chain(&out.pixel_scores).all(|s| (0.0..=1.0).contains(s)));
    // Descriptors are L2-normalised.
    let norm: f32 = out.point_descriptors[..d].iter().map(|v| v * v).sum::<f32>().sqrt();
    assert!((norm - 1.0).abs() < 1e-3, "{norm}");
    assert_eq!(model.run(&img, &feats, &plan).unwrap(), out);
    // Wrong sizes are input errors, not crashes.
    assert!(model.run(&image::RgbImage::new(64, 64), &feats, &plan).is_err());
    assert!(model.run(&img, &feats[..700], &plan).is_err());
}
