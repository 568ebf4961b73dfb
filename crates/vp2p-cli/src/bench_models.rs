//! The models of `vp2p bench --models A,B`: each entry is an ONNX model file, `default` (the
//! shipped model), or `oracle` (ground-truth matches into PnP-RANSAC: a check of the harness
//! and the bound of PnP on the feature grid).

use std::path::Path;
use std::sync::Arc;

use anyhow::{bail, Result};
use vp2p_core::benchmark::oracle::OracleRegistrar;
use vp2p_core::benchmark::{BenchModel, Estimate, PairRegistrar};
use vp2p_core::pairs::{Pair, PairOptions};
use vp2p_core::pose::{MinimalSolver, PnpRansacOptions};
use vp2p_core::register::{RegisterOptions, RegisterOutcome, Registrar};

/// Resolves the `--models` entries, labelling each by its file stem (`oracle`, `default`);
/// labels that repeat get `#2`, `#3`...
pub fn resolve(entries: &[String], threads: Option<usize>, seed: u64, solver: MinimalSolver) -> Result<Vec<BenchModel>> {
    let mut models: Vec<BenchModel> = Vec::new();
    for entry in entries {
        let entry = entry.trim();
        let mut model = match entry {
            "" => bail!("--models: an empty entry"),
            "oracle" => {
                let oracle = OracleRegistrar { pnp: PnpRansacOptions { solver, ..PnpRansacOptions::default() }, ..OracleRegistrar::default() };
                BenchModel { label: "oracle".into(), pair_options: PairOptions::default(), registrar: Arc::new(oracle) }
            }
            _ => onnx_model(entry, threads, seed, solver)?,
        };
        let base = model.label.clone();
        let mut k = 1;
        while models.iter().any(|m| m.label == model.label) {
            k += 1;
            model.label = format!("{base}#{k}");
        }
        models.push(model);
    }
    Ok(models)
}

fn onnx_model(entry: &str, threads: Option<usize>, seed: u64, solver: MinimalSolver) -> Result<BenchModel> {
    // `default`: the model built into the binary (or `default` as a file name, if one exists).
    let path = (entry != "default" || Path::new(entry).is_file()).then(|| Path::new(entry));
    if let Some(p) = path {
        if !p.is_file() {
            bail!("{}: no such model file (--models takes ONNX files, 'default' or 'oracle')", p.display());
        }
    }
    let model = crate::model_source::load_model(path, threads)?;
    let pair_options = model.contract().pair.clone();
    let label = path.and_then(|p| p.file_stem()).and_then(|s| s.to_str()).unwrap_or("default").to_string();
    let registrar = Registrar::new(model, RegisterOptions { seed, solver, ..Default::default() });
    Ok(BenchModel { label, pair_options, registrar: Arc::new(OnnxRegistrar(registrar)) })
}

/// The registration pipeline from stage 2 on (the benchmark prepares the pair itself, so its
/// preprocess time is the pair protocol's, charged by the benchmark).
struct OnnxRegistrar(Registrar);

impl PairRegistrar for OnnxRegistrar {
    fn register(&self, pair: &Pair) -> vp2p_core::Result<Estimate> {
        Ok(match self.0.register_pair(pair)? {
            RegisterOutcome::Registered(reg) => Estimate {
                cam_from_perturbed: Some(reg.cam_from_lidar),
                inliers: reg.num_inliers,
                correspondences: reg.correspondences.len(),
                times: reg.times,
                message: String::new(),
            },
            // Too few matches or inliers: a failed pair, not an error of the run; the stages
            // that ran keep their times.
            RegisterOutcome::NoPose { reason, times } => {
                Estimate { cam_from_perturbed: None, inliers: 0, correspondences: 0, times, message: format!("no pose found: {reason}") }
            }
        })
    }
}

/// The pair options of a model, as the text `run.json` records.
pub fn options_text(o: &PairOptions) -> String {
    format!("{o:?}")
}
