//! Runs a model through ort on a fixed, generated input and writes every input and output as
//! raw little-endian arrays with a manifest, so another runtime can be compared on the very
//! same inputs (`crates/vp2p-train-export/tests/test_ort_parity.py` runs Python's ONNX Runtime).
//!
//! `cargo run --example network_dump -- MODEL.onnx OUT_DIR` writes `OUT_DIR/manifest.json`
//! (`[{name, dtype, shape, file, role}]`) and one `.bin` per array. One intra-op thread.

use std::path::{Path, PathBuf};

use serde_json::json;
use vp2p_core::network::image_tensor;
use vp2p_core::plan::{build_plan, ArrayData};
use vp2p_core::rng::Rng;
use vp2p_core::{Model, ModelOptions};

fn write(dir: &Path, name: &str, bytes: Vec<u8>) -> std::io::Result<String> {
    let file = format!("{name}.bin");
    std::fs::write(dir.join(&file), bytes)?;
    Ok(file)
}

fn f32s(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let [model_path, out] = args.as_slice() else {
        eprintln!(
            "usage: cargo run --release --example network_dump -- MODEL.onnx OUT_DIR
  writes OUT_DIR/manifest.json and one .bin per input and output of MODEL on a generated input"
        );
        std::process::exit(2);
    };
    std::fs::create_dir_all(out)?;
    let model = Model::load_with(model_path, &ModelOptions { threads: Some(1) })?;
    let c = model.contract().clone();

    // A street-like cloud (ground, walls, posts) in camera axes, and a textured image.
    let mut rng = Rng::new(42);
    let n = c.pair.num_points.min(8192);
    let pts: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let (x, z) = (rng.uniform_in(-15.0, 15.0) as f32, rng.uniform_in(-40.0, 40.0) as f32);
            match i % 4 {
                0 | 1 => [x, 1.7, z],
                2 => [if x < 0.0 { -7.0 } else { 7.0 }, rng.uniform_in(-3.0, 1.7) as f32, z],
                _ => [
                    (i % 9) as f32 * 2.0 - 9.0,
                    rng.uniform_in(-2.5, 1.7) as f32,
                    (i % 6) as f32 * 4.0 + 4.0,
                ],
            }
        })
        .collect();
    let feats: Vec<f32> = pts
        .iter()
        .enumerate()
        .flat_map(|(i, p)| [p[0], p[1], p[2], (i % 10) as f32 / 10.0, 0.0, -1.0, 0.0])
        .collect();
    let image = image::RgbImage::from_fn(c.pair.crop_width, c.pair.crop_height, |x, y| {
        image::Rgb([
            ((x * 7 + y * 3) % 256) as u8,
            ((y * 5) % 256) as u8,
            (((x / 8 + y / 8) % 2) * 200) as u8,
        ])
    });
    let plan = build_plan(&pts, &c.plan)?;
    let result = model.run(&image, &feats, &plan)?;

    let mut manifest = Vec::new();
    let (w, h) = (c.pair.crop_width as usize, c.pair.crop_height as usize);
    manifest.push(json!({"name": "image", "dtype": "float32", "shape": [1, 3, h, w], "role": "input", "file": write(out, "image", f32s(&image_tensor(&image)))?}));
    manifest.push(json!({"name": "point_features", "dtype": "float32", "shape": [n, 7], "role": "input", "file": write(out, "point_features", f32s(&feats))?}));
    for a in plan.arrays() {
        let (dtype, bytes) = match &a.data {
            ArrayData::I64(d) => ("int64", d.iter().flat_map(|x| x.to_le_bytes()).collect()),
            ArrayData::F32(d) => ("float32", f32s(d)),
        };
        manifest.push(json!({"name": a.name, "dtype": dtype, "shape": a.shape, "role": "input", "file": write(out, &a.name, bytes)?}));
    }
    let (t, d) = (result.pixel_scores.len(), result.descriptor_dim);
    for (name, shape, data) in [
        ("pixel_descriptors", vec![t, d], &result.pixel_descriptors),
        ("pixel_scores", vec![t], &result.pixel_scores),
        ("point_descriptors", vec![n, d], &result.point_descriptors),
        ("point_scores", vec![n], &result.point_scores),
    ] {
        manifest.push(json!({"name": name, "dtype": "float32", "shape": shape, "role": "output", "file": write(out, name, f32s(data))?}));
    }
    std::fs::write(out.join("manifest.json"), serde_json::to_string_pretty(&manifest)?)?;
    println!("wrote {} arrays to {}", manifest.len(), out.display());
    Ok(())
}
