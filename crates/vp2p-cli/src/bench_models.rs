//! The models of `vp2p bench --models A,B`: each entry is an ONNX model file, `default` (the
//! shipped model), or `oracle` (ground-truth matches into PnP-RANSAC: a check of the harness
//! and the bound of PnP on the feature grid).

use std::path::Path;
use std::sync::Arc;

use anyhow::{bail, Result};
use vp2p_core::benchmark::oracle::OracleRegistrar;
use vp2p_core::benchmark::BenchModel;
use vp2p_core::pairs::PairOptions;

/// Resolves the `--models` entries, labelling each by its file stem (`oracle`, `default`);
/// labels that repeat get `#2`, `#3`...
pub fn resolve(entries: &[String], threads: Option<usize>) -> Result<Vec<BenchModel>> {
    let mut models: Vec<BenchModel> = Vec::new();
    for entry in entries {
        let entry = entry.trim();
        let mut model = match entry {
            "" => bail!("--models: an empty entry"),
            "oracle" => BenchModel { label: "oracle".into(), pair_options: PairOptions::default(), registrar: Arc::new(OracleRegistrar::default()) },
            _ => onnx_model(entry, threads)?,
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

fn onnx_model(entry: &str, _threads: Option<usize>) -> Result<BenchModel> {
    let path = Path::new(entry);
    if entry != "default" && !path.is_file() {
        bail!("{}: no such model file (--models takes ONNX files, 'default' or 'oracle')", path.display());
    }
    bail!("{entry}: registration with an ONNX model is not available in this build yet; use --models oracle")
}

/// The pair options of a model, as the text `run.json` records.
pub fn options_text(o: &PairOptions) -> String {
    format!("{o:?}")
}
